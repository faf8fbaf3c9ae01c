"""The memory budget of a merge: grid sizes from stored maps, the need and the ceiling, the
soft limit of a worker process, and a robot whose grid is over the ceiling left out with
a reason that names it."""

from __future__ import annotations

import resource
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

import service.merge_job
from schemas import MergedMap, OccupancyGrid, Pose2D, ReasonCode, RobotMap
from service.merge_budget import (
    MAP_BYTES_PER_CELL,
    MERGE_BYTES,
    PAIR_BYTES_PER_CELL,
    WORKER_BYTES,
    GridSize,
    grid_size,
    merge_need,
    plan_budget,
)
from service.merge_job import JobMap, MergeJob, compress
from service.merge_worker import MergeBudgetError, MergePool, WorkerBudget, _merge_limit

_MiB = 1024 * 1024


def _stored(body: dict[str, Any]) -> bytes:
    """A map as the service stores it: zlib of its canonical JSON."""
    return compress(RobotMap.model_validate(body).model_dump_json().encode())


def _job_map(body: dict[str, Any], sha: str) -> JobMap:
    return JobMap(body["robot_id"], body["seq"], sha, _stored(body))


def _grid_only(
    robot_id: str, width: int, height: int, known: tuple[slice, slice]
) -> dict[str, Any]:
    cells = np.full((height, width), -1, np.int8)
    cells[known] = 0
    cells[known[0].start, known[1]] = 100
    return {
        "robot_id": robot_id,
        "seq": 1,
        "heading_reference": "odometry",
        "topology_source": "grid",
        "grid": OccupancyGrid.from_array(cells, 0.05, Pose2D(x=1.0, y=2.0)).model_dump(mode="json"),
    }


def test_the_grid_size_of_a_stored_map_is_its_shape_and_known_window(
    make_map: Any,
) -> None:
    body = _grid_only("g", 300, 200, (slice(50, 80), slice(10, 110)))
    assert grid_size(_stored(body)) == GridSize(300, 200, 30 * 100)
    assert grid_size(_stored(make_map("r1", grid=False))) is None
    empty = _grid_only("e", 30, 20, (slice(0, 0), slice(0, 0)))
    assert grid_size(_stored(empty)) == GridSize(30, 20, 0)


def test_the_need_counts_the_two_largest_known_windows_and_every_grid() -> None:
    grids = {
        "a": GridSize(1600, 1600, 1_000_000),
        "b": GridSize(1600, 1600, 2_000_000),
        "c": GridSize(400, 400, 100_000),
        "none": None,
    }
    cells = 2 * 1600 * 1600 + 400 * 400
    expected = MERGE_BYTES + PAIR_BYTES_PER_CELL * 3_000_000 + MAP_BYTES_PER_CELL * cells
    assert merge_need(grids) == expected
    assert merge_need({"none": None}) == MERGE_BYTES  # landmarks only: the fixed part
    # one more small grid adds only its own cells
    more = merge_need({**grids, "d": GridSize(10, 10, 100)})
    assert more == expected + MAP_BYTES_PER_CELL * 100


def test_twenty_robots_with_80_m_grids_fit_the_default_ceiling() -> None:
    from service.settings import Settings

    ceiling = Settings().merge_memory_mb * _MiB
    fleet = {f"r{i:02d}": GridSize(1600, 1600, 1_600 * 1_000) for i in range(20)}
    plan = plan_budget(fleet, ceiling)
    assert plan.refused == {}
    assert plan.estimate_bytes == WORKER_BYTES + merge_need(fleet) <= ceiling


def test_a_4096_grid_is_refused_at_the_default_ceiling_with_its_size_and_the_budget() -> None:
    from service.settings import Settings

    ceiling_mib = Settings().merge_memory_mb
    grids = {
        "small": GridSize(100, 100, 1_000),
        "huge": GridSize(4096, 4096, 4096 * 4096),
        "none": None,
    }
    plan = plan_budget(grids, ceiling_mib * _MiB)
    assert list(plan.refused) == ["huge"]
    reason = plan.refused["huge"]
    assert "4096 x 4096" in reason
    assert "16,777,216 known" in reason
    assert "the next largest: robot 'small', 100 x 100" in reason
    assert f"ceiling of {ceiling_mib:,} MiB (TOPOMERGE_MERGE_MEMORY_MB)" in reason
    estimate = (WORKER_BYTES + merge_need(grids)) // _MiB
    assert f"estimated {estimate:,} MiB" in reason
    # what is left fits, and its need is what the worker is given
    assert plan.need_bytes == merge_need({"small": grids["small"], "none": None})
    assert plan.estimate_bytes <= ceiling_mib * _MiB


def test_robots_are_refused_largest_first_until_the_rest_fits() -> None:
    grids = {f"r{i}": GridSize(3000, 3000, 9_000_000 - i) for i in range(3)}
    ceiling = WORKER_BYTES + merge_need({"r2": grids["r2"]})
    plan = plan_budget(grids, ceiling)
    assert list(plan.refused) == ["r0", "r1"]
    assert "the next largest: robot 'r1'" in plan.refused["r0"]
    assert "the next largest: robot 'r2'" in plan.refused["r1"]


def test_no_ceiling_refuses_nothing() -> None:
    plan = plan_budget({"huge": GridSize(8192, 8192, 8192 * 8192)}, 0)
    assert plan.refused == {}


def test_a_ceiling_below_a_merge_without_grids_refuses_nothing() -> None:
    # the estimate's fixed part alone is over 768 MiB: no grid is to blame, the merges
    # run under the ceiling as they did before the estimate
    floor = WORKER_BYTES + merge_need({})
    assert floor > 768 * _MiB
    grids = {"small": GridSize(100, 100, 1_000), "huge": GridSize(4096, 4096, 4096 * 4096)}
    assert plan_budget(grids, 768 * _MiB).refused == {}
    assert list(plan_budget(grids, floor + _MiB).refused) == ["huge"]


def test_the_soft_limit_is_what_the_worker_holds_plus_the_need_within_the_ceiling() -> None:
    assert _merge_limit(2048 * _MiB, 400 * _MiB, 500 * _MiB) == 900 * _MiB
    assert _merge_limit(2048 * _MiB, 1800 * _MiB, 500 * _MiB) == 2048 * _MiB
    assert _merge_limit(2048 * _MiB, 400 * _MiB, 0) == 2048 * _MiB  # no need given
    assert _merge_limit(2048 * _MiB, None, 500 * _MiB) == 2048 * _MiB  # holding unknown


def test_a_memory_error_names_the_budget_in_force(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(resource, "getrlimit", lambda _which: (900 * _MiB, 2048 * _MiB))
    assert "budget of 900 MiB" in service.merge_job._failure(MemoryError())


def test_a_robot_over_the_ceiling_is_left_out_before_the_merge(
    client_factory: Any, make_map: Any, wait_merged: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    small = make_map("r1")
    big = _grid_only("big", 900, 900, (slice(100, 800), slice(100, 800)))
    small_size = grid_size(_stored(small))
    big_size = grid_size(_stored(big))
    assert small_size is not None
    assert big_size is not None
    # a ceiling the small map fits and the big one does not
    ceiling = WORKER_BYTES + merge_need({"r1": small_size}) + _MiB
    assert WORKER_BYTES + merge_need({"r1": small_size, "big": big_size}) > ceiling
    monkeypatch.setattr(MergePool, "memory_ceiling", property(lambda _self: ceiling))
    merged_engine: list[list[str]] = []
    engine = service.merge_job.merge_maps

    def recording(maps: Any, **kwargs: Any) -> Any:
        merged_engine.append(sorted(m.robot_id for m in maps))
        return engine(maps, **kwargs)

    monkeypatch.setattr(service.merge_job, "merge_maps", recording)
    client: TestClient = client_factory()
    assert client.post("/v1/spaces/lab/robots/r1/maps", json=small).status_code == 202
    assert client.post("/v1/spaces/lab/robots/big/maps", json=big).status_code == 202
    merged = MergedMap.model_validate_json(wait_merged(client, "lab", 2).content)
    status = merged.robot("big")
    assert status is not None
    assert status.reason_code is ReasonCode.LEFT_OUT
    assert "900 x 900 cells (490,000 known" in status.reason
    assert f"ceiling of {ceiling // _MiB:,} MiB (TOPOMERGE_MERGE_MEMORY_MB)" in status.reason
    r1 = merged.robot("r1")
    assert r1 is not None
    assert r1.reason_code is not ReasonCode.LEFT_OUT
    assert all("big" not in robots for robots in merged_engine)  # never handed to the engine


@pytest.mark.slow
def test_a_worker_runs_each_merge_under_its_own_soft_limit(make_map: Any) -> None:
    pool = MergePool(1, budget=WorkerBudget(timeout_s=120.0, memory_bytes=1792 * _MiB))
    pool.start()
    try:
        big = _grid_only("big", 2000, 2000, (slice(10, 1990), slice(10, 1990)))
        tight = MergeJob("lab", 1, 1.0, (_job_map(big, "sha-big"),), None, memory_need=48 * _MiB)
        try:
            first = MergedMap.model_validate_json(pool.run(tight, heavy=True).merged_json)
            status = first.robot("big")  # the engine stopped by the limit: robot left out
            assert status is not None
            assert status.reason_code is ReasonCode.LEFT_OUT
            reason = status.reason
        except MergeBudgetError as exc:  # out of memory outside the engine: the worker says
            kind, reason = exc.kind, str(exc)
            if kind != "memory":
                pytest.fail(f"the first merge failed with {kind!r}, not memory: {reason}")
        # the same worker goes on: a small merge with no need given runs under the ceiling
        # (each merge gets its own soft limit; the worker survived the first one's)
        small = MergeJob("lab", 2, 1.0, (_job_map(make_map("r1"), "sha-r1"),), None)
        second = MergedMap.model_validate_json(pool.run(small, heavy=True).merged_json)
    finally:
        pool.close()
    budget = int(reason.split("budget of ")[1].split(" MiB")[0])
    assert budget < 1792  # the merge's own soft limit, not the ceiling
    r1 = second.robot("r1")
    assert r1 is not None
    assert r1.reason_code is not ReasonCode.LEFT_OUT
