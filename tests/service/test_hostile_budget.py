"""Merges under a budget: a huge map is stopped and left out, other spaces are not held up,
grid graphs are derived once, caches are bounded in bytes, a chatty robot is rate-limited."""

from __future__ import annotations

import asyncio
import threading
import time
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

import merging
import service.merge_job
from schemas import MergedMap, OccupancyGrid, ReasonCode, RobotMap
from service.events import EventHub
from service.merge_job import JobMap, MergeJob, compress, configure_caches, run_merge, suspects
from service.merge_worker import MergePool, WorkerBudget
from service.metrics import ServiceMetrics
from service.scheduler import MergeOutcome, MergeScheduler


def _grid_only(robot_id: str, side: int) -> dict[str, Any]:
    """A grid-only map: a lattice of 1-cell corridors, slow to derive a graph from."""
    cells = np.full((side, side), 100, np.int8)
    cells[5:-5:40, 5:-5] = 0
    cells[5:-5, 5:-5:40] = 0
    grid = OccupancyGrid.from_array(cells, 0.05)
    return {
        "robot_id": robot_id,
        "seq": 1,
        "heading_reference": "odometry",
        "topology_source": "grid",
        "grid": grid.model_dump(mode="json"),
    }


def _job_map(body: dict[str, Any], sha: str) -> JobMap:
    text = RobotMap.model_validate(body, strict=False).model_dump_json().encode()
    return JobMap(body["robot_id"], body["seq"], sha, compress(text))


def _wait(predicate: Any, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError("condition not reached")
        time.sleep(0.05)


@pytest.mark.slow
def test_a_merge_over_its_time_budget_is_stopped_and_its_robot_left_out(
    client_factory: Any, make_map: Any
) -> None:
    client = client_factory(merge_processes=1, merge_timeout_s=1.0)
    _wait(lambda: client.get("/readyz").json()["merge_worker"] == "ok")
    assert client.post("/v1/spaces/lab/robots/r1/maps", json=make_map("r1")).status_code == 202
    huge = _grid_only("huge", 2000)  # about 9 s to derive its graph here
    assert client.post("/v1/spaces/lab/robots/huge/maps", json=huge).status_code == 202

    def left_out() -> bool:
        answer = client.get("/v1/spaces/lab/map")
        if answer.status_code != 200:
            return False
        status = MergedMap.model_validate_json(answer.content).robot("huge")
        return status is not None and status.reason_code is ReasonCode.LEFT_OUT

    _wait(left_out)
    merged = MergedMap.model_validate_json(client.get("/v1/spaces/lab/map").content)
    status = merged.robot("huge")
    assert status is not None
    assert "longer than its budget of 1 s" in status.reason
    r1 = merged.robot("r1")
    assert r1 is not None
    assert r1.reason_code is not ReasonCode.LEFT_OUT
    # the pool reports the stopped merge until a merge succeeds again
    assert client.get("/readyz").status_code == 200


@pytest.mark.slow
def test_a_merge_over_its_memory_budget_leaves_its_robot_out() -> None:
    pool = MergePool(1, budget=WorkerBudget(timeout_s=120.0, memory_bytes=600 * 1024 * 1024))
    pool.start()
    try:
        big = _job_map(_grid_only("big", 4096), "sha-big")
        output = pool.run(MergeJob("lab", 1, 1.0, (big,), None), heavy=True)
    finally:
        pool.close()
    merged = MergedMap.model_validate_json(output.merged_json)
    status = merged.robot("big")
    assert status is not None
    assert "memory" in status.reason


@pytest.mark.slow
def test_a_heavy_merge_does_not_hold_up_a_light_one() -> None:
    pool = MergePool(1, budget=WorkerBudget(timeout_s=120.0))
    pool.start()
    heavy_done = threading.Event()
    try:
        heavy = MergeJob("big", 1, 1.0, (_job_map(_grid_only("h", 2000), "sha-h"),), None)

        def run_heavy() -> None:
            pool.run(heavy, heavy=True)
            heavy_done.set()

        thread = threading.Thread(target=run_heavy)
        thread.start()
        _wait(lambda: bool(pool._heavy and pool._heavy.busy_since))
        small = _job_map(_grid_only("s", 60), "sha-s")
        output = pool.run(MergeJob("small", 1, 1.0, (small,), None))
        assert MergedMap.model_validate_json(output.merged_json).version == 1
        assert not heavy_done.is_set()  # the light merge did not wait behind the heavy one
        thread.join(180.0)
    finally:
        pool.close()


def test_a_space_waits_its_turn_for_the_heavy_lane() -> None:
    from service.merge_worker import LaneBusyError, _Lane

    lane = _Lane("heavy", 0, WorkerBudget(), 1.0)
    for space in ("a", "b"):
        with pytest.raises(LaneBusyError):
            lane._take(space, wait=False)
    lane._idle.put(object())  # type: ignore[arg-type]
    with pytest.raises(LaneBusyError, match="another space first"):
        lane._take("b", wait=False)
    assert lane._take("a", wait=False) is not None


def test_the_graph_of_a_grid_is_derived_once_per_map(
    monkeypatch: pytest.MonkeyPatch, real_engine: None
) -> None:
    calls: list[str] = []
    real = merging.with_derived_topology

    def counting(robot_map: RobotMap) -> RobotMap:
        calls.append(robot_map.robot_id)
        return real(robot_map)

    monkeypatch.setattr(service.merge_job, "with_derived_topology", counting)
    configure_caches(64 << 20, 16 << 20, 16 << 20)
    grid_map = _job_map(_grid_only("g", 200), "sha-g")
    for version in (1, 2, 3):
        run_merge(MergeJob("lab", version, 1.0, (grid_map,), None))
    assert calls == ["g"]


def test_the_worker_caches_are_bounded_in_bytes(make_map: Any) -> None:
    configure_caches(200_000, 50_000, 50_000)
    maps = tuple(
        _job_map(make_map(f"r{i}", nodes=30, trajectory=False), f"sha-{i}") for i in range(40)
    )
    run_merge(MergeJob("lab", 1, 1.0, maps, None))
    assert 0 < service.merge_job._parsed.currsize <= 200_000
    assert len(service.merge_job._parsed) < 40
    configure_caches(128 << 20, 32 << 20, 32 << 20)


def test_suspects_are_the_new_maps_first_then_the_largest() -> None:
    maps = [
        JobMap("old-big", 3, "a", b"x" * 100),
        JobMap("new-small", 2, "b", b"x" * 10),
        JobMap("new-big", 1, "c", b"x" * 50),
    ]
    order = [m.robot_id for m in suspects(maps, {"old-big": 3, "new-small": 1})]
    assert order == ["new-big", "new-small", "old-big"]


def test_one_robot_posting_fast_triggers_merges_at_most_once_per_interval() -> None:
    calls: list[str] = []

    class Recording(MergeScheduler):
        def merge_once(self, space: str) -> MergeOutcome:
            calls.append(space)
            return MergeOutcome.MERGED

    async def scenario() -> tuple[int, set[str], int]:
        scheduler = Recording(
            None,  # type: ignore[arg-type]
            MergePool(0),
            EventHub(),
            ServiceMetrics(),
            debounce=0.0,
            robot_interval=3600.0,
        )
        scheduler.bind(asyncio.get_running_loop())
        scheduler.poke("lab", "r1")
        while not calls:
            await asyncio.sleep(0.01)
        for _ in range(5):
            scheduler.poke("lab", "r1")
            scheduler.poke_if_idle("lab")  # the watcher does not skip r1's interval
            await asyncio.sleep(0.02)
        first = len(calls)
        pending = set(scheduler._workers["lab"].robot_pending)
        scheduler.poke("lab", "r2")  # another robot is not held back
        while len(calls) == first:
            await asyncio.sleep(0.01)
        second = len(calls)
        await scheduler.stop()
        return first, pending, second

    first, pending, second = asyncio.run(scenario())
    assert first == 1
    assert pending == {"r1"}
    assert second == 2


def test_a_post_in_a_test_client_still_merges_with_the_interval(
    client: TestClient, make_map: Any, wait_merged: Any
) -> None:
    # the default interval (0.5 s) delays a robot's second merge, never drops it
    client.post("/v1/spaces/lab/robots/r1/maps", json=make_map("r1", 1))
    client.post("/v1/spaces/lab/robots/r1/maps", json=make_map("r1", 2))
    merged = wait_merged(client, "lab", 2).json()
    assert merged["robots"][0]["seq"] == 2
