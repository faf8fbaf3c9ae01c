"""Event streams under abuse: a per-client limit, and a Last-Event-ID from the future."""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Callable
from typing import Any

import httpx

from service.events import StreamCounter


def _first_event(lines: Any) -> dict[str, Any]:
    """The first `merged` event of ``lines`` (keep the iterator: dropping it closes the
    stream)."""
    block: dict[str, str] = {}
    for line in lines:
        if not line:
            if block.get("event") == "merged":
                return {"id": block["id"], **json.loads(block["data"])}
            block = {}
            continue
        key, _, value = line.partition(":")
        block[key] = value.strip()
    raise AssertionError("the stream ended without an event")


def _merged(client: httpx.Client, make_map: Any) -> int:
    client.post("/v1/spaces/lab/robots/r1/maps", json=make_map("r1"))
    while client.get("/v1/spaces/lab/map").status_code != 200:
        time.sleep(0.02)
    return int(client.get("/v1/spaces/lab/map").headers["x-merged-version"])


def test_a_last_event_id_above_the_current_version_gets_the_current_one(
    serve_in_thread: Callable[..., str], make_map: Any
) -> None:
    base = serve_in_thread()
    with httpx.Client(base_url=base, timeout=10.0) as client:
        version = _merged(client, make_map)
        headers = {"Last-Event-ID": "999999"}
        with client.stream("GET", "/v1/spaces/lab/events", headers=headers) as stream:
            assert stream.status_code == 200
            event = _first_event(stream.iter_lines())
    assert event["version"] == version
    assert event["id"] == str(version)


def test_a_client_may_hold_only_so_many_streams(
    serve_in_thread: Callable[..., str], make_map: Any
) -> None:
    base = serve_in_thread(max_streams_per_client=2)
    with httpx.Client(base_url=base, timeout=10.0) as client, contextlib.ExitStack() as streams:
        _merged(client, make_map)
        held = []
        for _ in range(2):
            stream = streams.enter_context(client.stream("GET", "/v1/spaces/lab/events"))
            assert stream.status_code == 200
            held.append(stream.iter_lines())
            _first_event(held[-1])
        refused = client.get("/v1/spaces/lab/events", timeout=5.0)
        assert refused.status_code == 429
        assert refused.json()["error"] == "too_many_requests"
        assert refused.headers["retry-after"]
    # closed streams are given back
    with httpx.Client(base_url=base, timeout=10.0) as client:
        deadline = time.monotonic() + 10.0
        while True:
            with client.stream("GET", "/v1/spaces/lab/events") as again:
                if again.status_code == 200 or time.monotonic() > deadline:
                    break
            time.sleep(0.1)
        assert again.status_code == 200


def test_the_stream_counter_counts_per_client() -> None:
    counter = StreamCounter(1)
    assert counter.acquire("a")
    assert not counter.acquire("a")
    assert counter.acquire("b")
    counter.release("a")
    assert counter.open("a") == 0
    assert counter.acquire("a")


def test_the_openapi_document_describes_the_event_payload(client: Any) -> None:
    spec = client.get("/openapi.json").json()
    assert "MergeNotice" in spec["components"]["schemas"]
    content = spec["paths"]["/v1/spaces/{space}/events"]["get"]["responses"]["200"]["content"]
    data = content["text/event-stream"]["schema"]["properties"]["data"]
    assert data["contentSchema"] == {"$ref": "#/components/schemas/MergeNotice"}
