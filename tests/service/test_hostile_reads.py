"""Heavy reads: computed once per version on a bounded executor, shared by concurrent first
callers, kept in a cache bounded in bytes; grid JSON encoded with numpy."""

from __future__ import annotations

import json
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from fastapi.testclient import TestClient

from schemas import OccupancyGrid
from service.exports import generate_nav_grid
from service.snapshots import MergedSnapshot, SnapshotCache


def _snapshot(space: str = "lab", size: int = 1000) -> MergedSnapshot:
    return MergedSnapshot(space, 1, '"v1"', 0.0, b"{" + b" " * size + b"}", None, b"{}")


def test_concurrent_first_callers_share_one_computation_off_the_request_thread() -> None:
    snapshot = _snapshot()
    started = threading.Event()
    release = threading.Event()
    threads: list[str] = []

    def make() -> bytes:
        threads.append(threading.current_thread().name)
        started.set()
        release.wait(10.0)
        return b"picture"

    with ThreadPoolExecutor(max_workers=2, thread_name_prefix="topomerge-read") as executor:
        futures = [snapshot.derived_future("png", make, executor) for _ in range(5)]
        started.wait(10.0)
        release.set()
        assert [f.result(10.0) for f in futures] == [b"picture"] * 5
        again = snapshot.derived_future("png", make, executor).result(10.0)
    assert again == b"picture"
    assert len(threads) == 1
    assert threads[0].startswith("topomerge-read")


def test_a_computation_that_failed_is_tried_again() -> None:
    snapshot = _snapshot()
    calls: list[int] = []

    def flaky() -> bytes:
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError("first time")
        return b"ok"

    with ThreadPoolExecutor(max_workers=1) as executor:
        first = snapshot.derived_future("k", flaky, executor)
        assert isinstance(first.exception(10.0), RuntimeError)
        assert snapshot.derived_future("k", flaky, executor).result(10.0) == b"ok"


def test_the_snapshot_cache_is_bounded_in_bytes() -> None:
    cache = SnapshotCache(None, max_bytes=10_000, concurrency=1)  # type: ignore[arg-type]
    try:
        for i in range(5):
            cache._keep(_snapshot(f"s{i}", 3000))
        held = [f"s{i}" for i in range(5) if cache.peek(f"s{i}") is not None]
        assert held == ["s2", "s3", "s4"]  # least recently used dropped first
        cache._keep(_snapshot("huge", 50_000))  # larger than the cache: served, not kept
        assert cache.peek("huge") is None
        # a derived form counts once done
        kept = cache.peek("s4")
        assert kept is not None
        cache.derive(kept, "big", lambda: b"x" * 6000).result(10.0)
        assert cache.peek("s4") is kept
        assert cache.peek("s2") is None
        assert cache.peek("s3") is None
    finally:
        cache.close()


def test_concurrent_grid_requests_share_one_encoding(
    client: TestClient, make_map: Any, wait_merged: Any
) -> None:
    client.post("/v1/spaces/lab/robots/r1/maps", json=make_map())
    wait_merged(client, "lab", 1)
    with ThreadPoolExecutor(max_workers=4) as pool:
        answers = list(pool.map(lambda _: client.get("/v1/spaces/lab/map/grid"), range(4)))
    assert {a.status_code for a in answers} == {200}
    assert len({a.content for a in answers}) == 1
    snapshot = client.app.state.runtime.cache.peek("lab")  # type: ignore[attr-defined]
    assert list(snapshot._derived) == ["grid"]


def test_grid_json_encoded_with_numpy_matches_the_cells() -> None:
    cells = np.random.default_rng(3).integers(-1, 101, size=(33, 47)).astype(np.int8)
    grid = OccupancyGrid.from_array(cells, 0.1)
    data = json.loads(generate_nav_grid(grid, stamp=2.0))
    assert data["data"] == cells.ravel().tolist()
    assert (data["info"]["width"], data["info"]["height"]) == (47, 33)
