"""Property-based fuzzing of the OpenAPI spec (schemathesis + hypothesis): no 5xx, and
every response matches the status codes, content types and schemas its operation documents.

Both valid (positive) and invalid (negative) requests are generated, a bounded number per
operation so the suite stays fast. The event stream never ends: schemathesis reads it for
STREAM_SECONDS and validates each event it got against the documented event schema
(MergeNotice in `data`).
(schemathesis' own pytest plugin does not run under this pytest, so the strategies are
driven with hypothesis directly.)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import httpx
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode
from schemathesis.specs.openapi.checks import positive_data_acceptance

MAX_EXAMPLES = 8
"""Examples per operation and mode (15 operations x 2 modes: about 10 s here)."""

SKIPPED: set[str] = set()
STREAM_SECONDS = 1.0
STREAMS = {"stream_space_events"}

# A schema-valid RobotMap can still be refused with 422 by rules JSON Schema cannot state:
# the body's robot_id must equal the path's, links must name existing nodes, a grid's data
# must decode to width x height cells. So "every schema-valid body is accepted" does not
# hold for this one operation; every other check (no 5xx, documented status codes,
# response schemas, content types, auth) still runs on it. Likewise a well-formed 'x,y'
# for GET /map/path is refused with 422 when it lies outside the merged grid or in a wall.
NOT_CHECKED = {
    "post_robot_map": [positive_data_acceptance],
    "get_merged_path": [positive_data_acceptance],
}


def _fuzz(
    operation: Any,
    mode: Any,
    base: str,
    auth: dict[str, str],
    excluded: list[Any],
    timeout: float | None = None,
) -> None:
    """Run one operation's generated cases against the server; raises on a failed check."""

    @given(case=operation.as_strategy(generation_mode=mode))
    @settings(
        max_examples=MAX_EXAMPLES,
        deadline=None,
        suppress_health_check=list(HealthCheck),
        derandomize=True,
        database=None,
    )
    def check(case: Any) -> None:
        body, path = case.body, case.path_parameters or {}
        if isinstance(body, dict) and isinstance(body.get("robot_id"), str):
            # mostly keep body and path in agreement, so that maps get stored too
            body["robot_id"] = path.get("robot_id", body["robot_id"])
        extra = {"timeout": timeout} if timeout is not None else {}
        case.call_and_validate(base_url=base, headers=auth, excluded_checks=excluded, **extra)

    check()


def test_every_operation_conforms_to_the_spec(
    serve_in_thread: Callable[..., str], make_map: Any, tokens: dict[str, str]
) -> None:
    # tokens on and reads protected, so that the spec's bearer security is checked too
    # (schemathesis also sends invalid tokens and expects 401)
    base = serve_in_thread(
        max_body_bytes=256 * 1024,
        admin_tokens=[tokens["admin"]],
        require_read_token=True,
    )
    auth = {"Authorization": f"Bearer {tokens['admin']}"}
    # a space and robots that exist, so the path examples ('lab', 'r1') reach real data
    for robot in ("r1", "r2"):
        answer = httpx.post(
            f"{base}/v1/spaces/lab/robots/{robot}/maps", json=make_map(robot), headers=auth
        )
        assert answer.status_code == 202
    api = schemathesis.openapi.from_url(f"{base}/openapi.json")
    failures: list[str] = []
    tried: list[str] = []
    for result in api.get_all_operations():
        operation = result.ok()
        operation_id = operation.definition.raw.get("operationId")
        if operation_id in SKIPPED:
            continue
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            tried.append(f"{operation.label} {mode.value}")
            try:
                _fuzz(
                    operation,
                    mode,
                    base,
                    auth,
                    NOT_CHECKED.get(operation_id, []),
                    STREAM_SECONDS if operation_id in STREAMS else None,
                )
            except Unsatisfiable:
                continue  # nothing to make invalid (e.g. /livez in negative mode)
            except (Exception, BaseExceptionGroup) as exc:  # report every operation
                failures.append(f"{operation.label} ({mode.value}): {exc}")
    assert len(tried) >= 30
    assert any(t.startswith("GET /v1/spaces/{space}/events") for t in tried)
    assert not failures, "\n\n".join(failures)
