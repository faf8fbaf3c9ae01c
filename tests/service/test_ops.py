"""/livez, /readyz, /metrics, request ids and structured logs, the viewer page."""

from __future__ import annotations

import io
import json
import logging
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.logs import configure_logging
from service.storage.migrations import MIGRATIONS


def test_livez_and_readyz(client: TestClient) -> None:
    assert client.get("/livez").json() == {"status": "ok"}
    ready = client.get("/readyz")
    assert ready.status_code == 200
    assert ready.json() == {
        "status": "ready",
        "database": "ok",
        "schema_version": MIGRATIONS[-1].version,
        "merge_worker": "ok",
    }


def test_readyz_is_503_when_the_database_fails(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    runtime = client.app.state.runtime  # type: ignore[attr-defined]

    def broken() -> int:
        raise ConnectionError("gone")

    monkeypatch.setattr(runtime.store, "schema_version", broken)
    ready = client.get("/readyz")
    assert ready.status_code == 503
    assert ready.json()["status"] == "unavailable"
    assert "unreachable" in ready.json()["database"]


def test_metrics_expose_latency_merges_and_robots(
    client: TestClient, make_map: Any, wait_merged: Any
) -> None:
    version = client.post("/v1/spaces/lab/robots/r1/maps", json=make_map()).json()
    wait_merged(client, "lab", version["merged_version"])
    client.get("/v1/spaces/lab/map")
    # the robot gauge is refreshed by the watcher (every 0.05 s in the tests)
    for _ in range(100):
        text = client.get("/metrics").text
        if 'topomerge_robots{space="lab"} 1.0' in text:
            break
    assert client.get("/metrics").headers["content-type"].startswith("text/plain")
    assert 'topomerge_robots{space="lab"} 1.0' in text
    assert (
        'topomerge_http_request_duration_seconds_count{method="GET",route="/v1/spaces/{space}/map",status="200"}'
        in text
    )
    assert 'topomerge_merges_total{outcome="merged"}' in text
    assert "topomerge_merge_duration_seconds_count" in text
    assert 'topomerge_map_posts_total{outcome="stored"} 1.0' in text


def test_unknown_paths_are_labelled_unmatched(client: TestClient) -> None:
    client.get("/no/such/thing/12345")
    assert 'route="unmatched"' in client.get("/metrics").text
    assert "/no/such/thing/12345" not in client.get("/metrics").text


def test_every_response_has_a_request_id(client: TestClient) -> None:
    generated = client.get("/livez").headers["x-request-id"]
    assert len(generated) == 32
    assert (
        client.get("/livez", headers={"x-request-id": "trace-7"}).headers["x-request-id"]
        == "trace-7"
    )
    # an unusable id (spaces, too long) is replaced
    replaced = client.get("/livez", headers={"x-request-id": "a b" * 40}).headers["x-request-id"]
    assert replaced != "a b" * 40


@pytest.fixture
def json_log() -> Iterator[io.StringIO]:
    root = logging.getLogger()
    saved = (list(root.handlers), root.level)
    stream = io.StringIO()
    configure_logging("json", "INFO", stream=stream)
    yield stream
    for handler in list(root.handlers):
        root.removeHandler(handler)
    for handler in saved[0]:
        root.addHandler(handler)
    root.setLevel(saved[1])


def test_json_logs_carry_the_request_id(client: TestClient, json_log: io.StringIO) -> None:
    client.get("/v1/spaces/nowhere/map", headers={"x-request-id": "req-42"})
    lines = [json.loads(line) for line in json_log.getvalue().splitlines()]
    access = [line for line in lines if line["logger"] == "service.access"]
    assert access
    assert access[-1]["request_id"] == "req-42"
    assert access[-1]["status"] == 404
    assert access[-1]["route"] == "/v1/spaces/{space}/map"
    assert "duration_ms" in access[-1]


def test_an_unexpected_error_is_a_json_500_without_a_trace(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    runtime = client.app.state.runtime  # type: ignore[attr-defined]

    def explode() -> list[Any]:
        raise RuntimeError("secret internals /etc/passwd")

    monkeypatch.setattr(runtime.store, "list_spaces", explode)
    answer = client.get("/v1/spaces")
    assert answer.status_code == 500
    assert answer.json()["error"] == "internal_error"
    assert "secret" not in answer.text
    assert "Traceback" not in answer.text
    assert answer.json()["request_id"] == answer.headers["x-request-id"]


def test_the_viewer_page_and_its_script(client: TestClient) -> None:
    page = client.get("/")
    assert page.status_code == 200
    assert page.headers["content-type"].startswith("text/html")
    for element in ('id="map"', 'id="robots"', 'id="space"', 'id="status"'):
        assert element in page.text
    script = client.get("/static/viewer.js")
    assert script.status_code == 200
    assert "dataset.robotId" in script.text  # rows carry data-robot-id
    assert "/events" in script.text
    assert client.get("/static/viewer.css").status_code == 200


def test_openapi_lists_stable_operation_ids(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    ids = {op["operationId"] for path in spec["paths"].values() for op in path.values()}
    assert ids == {
        "list_spaces",
        "post_robot_map",
        "list_robots",
        "get_robot_map",
        "delete_robot",
        "get_merged_map",
        "get_merged_grid",
        "get_merged_grid_png",
        "get_merged_overlay_png",
        "get_merged_ros_map",
        "get_merged_graphml",
        "get_merged_node_link",
        "get_merged_regions_png",
        "get_merged_path",
        "stream_space_events",
        "livez",
        "readyz",
        "metrics",
    }
    body = spec["paths"]["/v1/spaces/{space}/robots/{robot_id}/maps"]["post"]["requestBody"]
    assert body["content"]["application/json"]["schema"] == {
        "$ref": "#/components/schemas/RobotMap"
    }
    assert client.get("/docs").status_code == 200


def test_an_unreachable_database_is_a_json_503(
    client: TestClient, monkeypatch: pytest.MonkeyPatch, make_map: Any
) -> None:
    from service.errors import StorageUnavailableError

    runtime = client.app.state.runtime  # type: ignore[attr-defined]

    def unavailable(*_args: Any, **_kwargs: Any) -> Any:
        raise StorageUnavailableError("the database is unavailable (OperationalError)")

    monkeypatch.setattr(runtime.store, "put_robot_map", unavailable)
    answer = client.post("/v1/spaces/lab/robots/r1/maps", json=make_map())
    assert answer.status_code == 503
    assert answer.json()["error"] == "unavailable"


def test_settings_come_from_create_app_or_an_override_of_get_settings(
    settings_factory: Any, make_map: Any
) -> None:
    from service.main import create_app
    from service.settings import get_settings

    given = create_app(settings_factory(max_body_bytes=2048))
    # no dependency override in production: FastAPI re-analyses every dependency on
    # every request while one is set
    assert given.dependency_overrides == {}
    with TestClient(given, base_url="http://127.0.0.1", client=("127.0.0.1", 1)) as client:
        assert (
            client.post("/v1/spaces/lab/robots/r1/maps", json=make_map(nodes=40)).status_code == 413
        )
    overridden = create_app()
    overridden.dependency_overrides[get_settings] = lambda: settings_factory(max_body_bytes=2048)
    with TestClient(overridden, base_url="http://127.0.0.1", client=("127.0.0.1", 1)) as client:
        assert (
            client.post("/v1/spaces/lab/robots/r1/maps", json=make_map(nodes=40)).status_code == 413
        )
