"""The map client: URL, token, retry with back-off on connection errors and 5xx, no retry on 4xx."""

from __future__ import annotations

import json

import httpx
import pytest

from robots.client import (
    ClientError,
    MapClient,
    ServiceRefusedError,
    ServiceUnavailableError,
    SnapshotPoster,
)
from schemas import RobotMap


def _map(seq: int = 0) -> RobotMap:
    return RobotMap(robot_id="r1", seq=seq, heading_reference="odometry")


def _accepted(request: httpx.Request) -> httpx.Response:
    body = json.loads(request.content)
    return httpx.Response(
        200,
        json={
            "space": "lab",
            "robot_id": body["robot_id"],
            "seq": body["seq"],
            "merged_version": 1,
            "duplicate": False,
            "sha256": "0" * 64,
        },
    )


def test_posts_the_snapshot_json_with_the_token() -> None:
    seen: list[httpx.Request] = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        return _accepted(request)

    client = MapClient(
        "http://svc:8000/", "lab", token="s3cret", transport=httpx.MockTransport(handler)
    )
    result = client.post_map(_map(7))
    assert result.attempts == 1
    assert result.body["seq"] == 7
    (request,) = seen
    assert request.method == "POST"
    assert str(request.url) == "http://svc:8000/v1/spaces/lab/robots/r1/maps"
    assert request.headers["authorization"] == "Bearer s3cret"
    assert request.headers["content-type"] == "application/json"
    assert RobotMap.model_validate_json(request.content) == _map(7)


def test_connection_errors_and_5xx_are_retried_with_doubling_backoff() -> None:
    calls = {"n": 0}

    def handler(request: httpx.Request) -> httpx.Response:
        calls["n"] += 1
        if calls["n"] == 1:
            raise httpx.ConnectError("connection refused", request=request)
        if calls["n"] == 2:
            return httpx.Response(503, json={"error": "unavailable", "message": "busy"})
        if calls["n"] == 3:
            raise httpx.ReadTimeout("slow", request=request)
        return _accepted(request)

    waits: list[float] = []
    client = MapClient(
        "http://svc",
        transport=httpx.MockTransport(handler),
        backoff=0.5,
        retries=5,
        sleep=waits.append,
    )
    result = client.post_map(_map(3))
    assert result.attempts == 4
    assert waits == [0.5, 1.0, 2.0]


def test_backoff_is_capped_and_gives_up_after_the_retries() -> None:
    def handler(request: httpx.Request) -> httpx.Response:
        return httpx.Response(500, text="boom")

    waits: list[float] = []
    client = MapClient(
        "http://svc",
        transport=httpx.MockTransport(handler),
        retries=4,
        backoff=1.0,
        max_backoff=3.0,
        sleep=waits.append,
    )
    with pytest.raises(ServiceUnavailableError, match=r"after 5 attempts: 500: boom"):
        client.post_map(_map())
    assert waits == [1.0, 2.0, 3.0, 3.0]


def test_4xx_raises_at_once_with_the_service_message() -> None:
    calls = {"n": 0}

    def handler(request: httpx.Request) -> httpx.Response:
        calls["n"] += 1
        return httpx.Response(
            422,
            json={
                "error": "validation_error",
                "message": "the map is invalid",
                "fields": [
                    {"field": "body.nodes[0].x", "message": "not finite", "type": "finite_number"}
                ],
            },
        )

    client = MapClient("http://svc", transport=httpx.MockTransport(handler), sleep=lambda _s: None)
    with pytest.raises(
        ServiceRefusedError,
        match=r"422 validation_error: the map is invalid "
        r"\(body.nodes\[0\].x: not finite\)",
    ) as info:
        client.post_map(_map())
    assert info.value.status_code == 422
    assert calls["n"] == 1


def test_bad_server_url_is_refused() -> None:
    with pytest.raises(ClientError, match="http"):
        MapClient("svc:8000")


def test_poster_posts_every_period_with_increasing_seq_and_survives_failures() -> None:
    outcomes = iter(["ok", "down", "ok"])
    posted: list[int] = []

    def handler(request: httpx.Request) -> httpx.Response:
        outcome = next(outcomes)
        if outcome == "down":
            raise httpx.ConnectError("refused", request=request)
        posted.append(json.loads(request.content)["seq"])
        return _accepted(request)

    client = MapClient(
        "http://svc", transport=httpx.MockTransport(handler), retries=0, sleep=lambda _s: None
    )
    errors: list[ServiceUnavailableError] = []
    poster = SnapshotPoster(client, lambda seq, t: _map(seq), period=5.0, on_error=errors.append)
    for t in [0.0, 1.0, 4.9, 5.0, 7.0, 10.0, 12.0]:
        poster.maybe_post(t)
    assert posted == [0, 2]  # seq 1 failed; seq 2 carries the full map anyway
    assert poster.posted == 2
    assert poster.failed == 1
    assert len(errors) == 1


def test_stored_seqs_reads_the_robot_list_and_a_missing_space_is_empty() -> None:
    seen: list[str] = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request.url.path)
        if request.url.path == "/v1/spaces/new/robots":
            return httpx.Response(404, json={"error": "not_found", "message": "no space"})
        rows = [{"robot_id": "r1", "seq": 4}, {"robot_id": "r2", "seq": 0}]
        return httpx.Response(200, json={"space": "lab", "data": rows, "count": 2})

    transport = httpx.MockTransport(handler)
    assert MapClient("http://svc", "lab", transport=transport).stored_seqs() == {"r1": 4, "r2": 0}
    assert MapClient("http://svc", "lab", transport=transport).stored_seq("r3") is None
    assert MapClient("http://svc", "new", transport=transport).stored_seqs() == {}
    assert seen[0] == "/v1/spaces/lab/robots"


def test_stored_seqs_refused_for_a_token_that_may_not_read() -> None:
    transport = httpx.MockTransport(
        lambda request: httpx.Response(403, json={"error": "forbidden", "message": "no"})
    )
    with pytest.raises(ServiceRefusedError) as info:
        MapClient("http://svc", "lab", transport=transport).stored_seqs()
    assert info.value.status_code == 403
