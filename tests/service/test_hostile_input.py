"""Hostile input: out-of-range numbers, poison maps, malformed bodies, foreign clients."""

from __future__ import annotations

import gzip
import json
from typing import Any

import pytest
from fastapi.testclient import TestClient

import merging
import service.merge_job
from schemas import MergedMap, ReasonCode, RobotMap
from service.merge_job import JobMap, LeftOut, MergeJob, compress, run_merge
from service.middleware import loopback_host

URL = "/v1/spaces/lab/robots/r1/maps"
JSON = {"content-type": "application/json"}


def _raw(body: dict[str, Any]) -> bytes:
    return json.dumps(body).encode()


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        (("nodes", 0, "detections"), 10**400, "body.nodes[0].detections"),
        (("nodes", 0, "visits"), 10**10, "body.nodes[0].visits"),
        (("nodes", 0, "x"), 2e5, "body.nodes[0].x"),
        (("nodes", 0, "y"), -1e300, "body.nodes[0].y"),
        (
            ("nodes", 0, "position_covariance"),
            [1e11, 0.0, 1.0],
            "body.nodes[0].position_covariance[0]",
        ),
        (("nodes", 0, "exits"), [1e9], "body.nodes[0].exits[0]"),
        (("links", 0, "traversals"), 10**12, "body.links[0].traversals"),
        (("links", 0, "length"), 1e7, "body.links[0].length"),
        (("grid", "origin", "x"), 1e6, "body.grid.origin.x"),
        (("grid", "resolution"), 1e-9, "body.grid.resolution"),
        (("trajectory", 0, "t"), 1e12, "body.trajectory[0].t"),
        (("trajectory", 0, "x"), 1e6, "body.trajectory[0].x"),
        (("stamp",), 1e300, "body.stamp"),
    ],
)
def test_a_number_out_of_its_bound_is_refused_naming_the_field(
    client: TestClient, make_map: Any, path: tuple[Any, ...], value: Any, field: str
) -> None:
    body = make_map()
    target = body
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    answer = client.post(URL, content=_raw(body), headers=JSON)
    assert answer.status_code == 422, answer.text
    assert field in [f["field"] for f in answer.json()["fields"]]
    assert field in answer.json()["message"]


def test_a_huge_attribute_number_is_refused(client: TestClient, make_map: Any) -> None:
    body = make_map()
    body["nodes"][0]["attributes"] = {"width": 10**30}
    answer = client.post(URL, content=_raw(body), headers=JSON)
    assert answer.status_code == 422
    assert "width" in answer.json()["message"]


def test_the_example_map_is_within_every_bound(repo_root: Any) -> None:
    text = (repo_root / "examples" / "robot_map.json").read_text()
    assert RobotMap.model_validate_json(text).robot_id


def _job(make_map: Any, robots: tuple[str, ...], left_out: tuple[LeftOut, ...] = ()) -> MergeJob:
    maps = []
    for robot in robots:
        text = RobotMap.model_validate(make_map(robot), strict=False).model_dump_json().encode()
        maps.append(JobMap(robot, 1, f"sha-{robot}", compress(text)))
    return MergeJob("lab", 5, 1.0, tuple(maps), None, left_out)


def test_a_map_that_makes_the_merge_fail_is_left_out_and_the_rest_merges(
    make_map: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = service.merge_job.merge_maps

    def fails_on_r2(maps: Any, **kwargs: Any) -> merging.MergeResult:
        if any(m.robot_id == "r2" for m in maps):
            raise OverflowError("int too large to convert to float")
        return real(maps, **kwargs)

    monkeypatch.setattr(service.merge_job, "merge_maps", fails_on_r2)
    output = run_merge(_job(make_map, ("r1", "r2", "r3")))
    merged = MergedMap.model_validate_json(output.merged_json)
    left = merged.robot("r2")
    assert left is not None
    assert not left.anchored
    assert left.reason_code is ReasonCode.LEFT_OUT
    assert left.reason.startswith("left out of the merge")
    assert "OverflowError" in left.reason
    assert [x.robot_id for x in output.left_out] == ["r2"]
    assert {r.robot_id for r in merged.robots} == {"r1", "r2", "r3"}
    assert merged.components[left.component].robot_ids == ["r2"]


def test_a_map_already_known_to_fail_is_not_merged_again(
    make_map: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: list[list[str]] = []
    real = service.merge_job.merge_maps

    def recording(maps: Any, **kwargs: Any) -> merging.MergeResult:
        seen.append(sorted(m.robot_id for m in maps))
        return real(maps, **kwargs)

    monkeypatch.setattr(service.merge_job, "merge_maps", recording)
    known = (LeftOut("r2", "sha-r2", "left out of the merge: too slow"),)
    merged = MergedMap.model_validate_json(
        run_merge(_job(make_map, ("r1", "r2"), known)).merged_json
    )
    assert seen == [["r1"]]
    status = merged.robot("r2")
    assert status is not None
    assert status.reason == "left out of the merge: too slow"


def test_a_merge_that_fails_whichever_robot_is_left_out_raises(
    make_map: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    def always(*_args: Any, **_kwargs: Any) -> Any:
        raise RuntimeError("broken engine")

    monkeypatch.setattr(service.merge_job, "merge_maps", always)
    with pytest.raises(RuntimeError, match="broken engine"):
        run_merge(_job(make_map, ("r1", "r2", "r3")))


def test_a_poison_map_in_a_space_leaves_the_others_merged_through_the_api(
    client: TestClient, make_map: Any, wait_merged: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = service.merge_job.merge_maps

    def fails_on_bad(maps: Any, **kwargs: Any) -> merging.MergeResult:
        if any(m.robot_id == "bad" for m in maps):
            raise OverflowError("cannot convert")
        return real(maps, **kwargs)

    monkeypatch.setattr(service.merge_job, "merge_maps", fails_on_bad)
    for robot in ("r1", "bad"):
        answer = client.post(f"/v1/spaces/lab/robots/{robot}/maps", json=make_map(robot))
        assert answer.status_code == 202
    merged = wait_merged(client, "lab", 2).json()
    reasons = {r["robot_id"]: r["reason"] for r in merged["robots"]}
    assert reasons["bad"].startswith("left out of the merge")
    assert not reasons["r1"].startswith("left out")
    listed = client.get("/v1/spaces/lab/robots").json()["data"]
    assert {r["robot_id"]: r["anchored"] for r in listed}["bad"] is False


# -- bodies ---------------------------------------------------------------------------------


def _gzip_headers() -> dict[str, str]:
    return {**JSON, "content-encoding": "gzip"}


def test_bytes_after_the_gzip_stream_are_refused(client: TestClient, make_map: Any) -> None:
    packed = gzip.compress(_raw(make_map(grid=False)))
    for tail in (b"\0" * 1000, gzip.compress(b'{"robot_id": "evil"}')):
        answer = client.post(URL, content=packed + tail, headers=_gzip_headers())
        assert answer.status_code == 422, answer.text
        assert "after the end of the gzip stream" in answer.json()["message"]
    assert client.post(URL, content=packed, headers=_gzip_headers()).status_code == 202


def test_trailing_bytes_sent_in_chunks_are_refused_at_once(
    client: TestClient, make_map: Any
) -> None:
    packed = gzip.compress(_raw(make_map(grid=False)))

    def chunks() -> Any:
        yield packed
        for _ in range(100):
            yield b"\0" * 65536

    answer = client.post(URL, content=chunks(), headers=_gzip_headers())
    assert answer.status_code == 422


def test_malformed_gzip_is_a_422_not_a_500(client: TestClient) -> None:
    for body in (b"\x1f\x8b\x08\x00garbage-not-deflate", b"plain text, not gzip"):
        answer = client.post(URL, content=body, headers=_gzip_headers())
        assert answer.status_code == 422, answer.text
        assert answer.json()["fields"][0]["type"] == "gzip"


def test_compressed_bytes_count_against_the_limit(client_factory: Any, make_map: Any) -> None:
    small = client_factory(max_body_bytes=4096)
    rng_bytes = bytes(range(256)) * 64  # 16 KiB that gzip cannot shrink much
    import random

    noise = random.Random(0).randbytes(20_000)
    answer = small.post(URL, content=gzip.compress(noise + rng_bytes), headers=_gzip_headers())
    assert answer.status_code == 413


def test_a_repeated_key_is_refused_naming_it(client: TestClient, make_map: Any) -> None:
    text = _raw(make_map(grid=False)).decode()
    repeated = text.replace('"seq": 1,', '"seq": 1, "seq": 2,', 1)
    answer = client.post(URL, content=repeated.encode(), headers=JSON)
    assert answer.status_code == 422, answer.text
    assert answer.json()["fields"][0]["field"] == "body.seq"
    nested = text.replace('"kind": "dead_end"', '"kind": "dead_end", "kind": "corner"', 1)
    answer = client.post(URL, content=nested.encode(), headers=JSON)
    assert answer.status_code == 422
    assert answer.json()["fields"][0]["field"] == "body.nodes[0].kind"


def test_a_post_without_content_type_is_415(client: TestClient, make_map: Any) -> None:
    # what a cross-site "simple" request could send: no preflight, no JSON type
    request = client.build_request("POST", URL, content=_raw(make_map(grid=False)))
    assert "content-type" not in request.headers
    answer = client.send(request)
    assert answer.status_code == 415
    form = client.post(URL, content=b"a=1", headers={"content-type": "text/plain"})
    assert form.status_code == 415


# -- the open API stays on this machine -----------------------------------------------------


@pytest.mark.parametrize(
    ("host", "ok"),
    [
        ("localhost", True),
        ("localhost:8000", True),
        ("127.0.0.1:8000", True),
        ("127.1.2.3", True),
        ("[::1]:8000", True),
        ("[::1]", True),
        ("evil.example", False),
        ("evil.example:8000", False),
        ("localhost.evil.example", False),
        ("10.0.0.5:8000", False),
        ("[2001:db8::1]:80", False),
    ],
)
def test_loopback_host_values(host: str, ok: bool) -> None:
    assert loopback_host(host) is ok


def test_an_open_api_refuses_a_foreign_host_header(client: TestClient) -> None:
    answer = client.get("/v1/spaces", headers={"host": "rebound.example:8000"})
    assert answer.status_code == 403
    assert answer.json()["error"] == "forbidden"
    assert answer.headers["x-request-id"]
    assert client.get("/v1/spaces", headers={"host": "localhost:8000"}).status_code == 200


def test_an_open_api_refuses_a_client_off_this_machine(
    settings_factory: Any, make_map: Any
) -> None:
    from service.main import create_app

    app = create_app(settings_factory())
    with TestClient(app, base_url="http://127.0.0.1", client=("192.0.2.7", 4000)) as remote:
        assert remote.get("/v1/spaces").status_code == 403
        assert remote.post(URL, json=make_map()).status_code == 403


def test_with_tokens_other_clients_and_hosts_are_served(
    settings_factory: Any, tokens: dict[str, str]
) -> None:
    from service.main import create_app

    app = create_app(settings_factory(admin_tokens=[tokens["admin"]]))
    with TestClient(app, base_url="http://maps.example", client=("192.0.2.7", 4000)) as remote:
        assert remote.get("/v1/spaces").status_code == 200
