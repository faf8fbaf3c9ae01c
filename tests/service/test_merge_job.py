"""One merge job: stored bytes in, merged JSON out, the version and stamp enforced."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import pytest

import merging
import service.merge_job
from schemas import MergedMap, RobotMap
from service.merge_job import JobMap, MergeJob, compress, run_merge


def _job(make_map: Any, space: str = "lab", robots: tuple[str, ...] = ("r1", "r2")) -> MergeJob:
    maps = []
    for robot in robots:
        text = RobotMap.model_validate(make_map(robot), strict=False).model_dump_json().encode()
        maps.append(JobMap(robot, 1, f"{space}-{robot}", compress(text)))
    return MergeJob(space=space, version=7, stamp=123.5, maps=tuple(maps), previous=None)


def test_a_job_returns_the_merged_map_with_its_version_and_stamp(make_map: Any) -> None:
    output = run_merge(_job(make_map))
    merged = MergedMap.model_validate_json(output.merged_json)
    assert (merged.version, merged.stamp) == (7, 123.5)
    assert sorted(r.robot_id for r in merged.robots) == ["r1", "r2"]
    assert output.grid_json is not None  # the engine double returns the first robot's grid
    assert set(json.loads(output.poses_json)) == {"r1", "r2"}


def test_an_engine_that_writes_another_version_is_corrected(
    make_map: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    def sloppy(maps: Any, **_kwargs: Any) -> merging.MergeResult:
        return merging.MergeResult(merged=MergedMap(version=0, stamp=0.0))

    monkeypatch.setattr(service.merge_job, "merge_maps", sloppy)
    merged = MergedMap.model_validate_json(run_merge(_job(make_map)).merged_json)
    assert (merged.version, merged.stamp) == (7, 123.5)


def test_no_maps_give_an_empty_merged_map_without_the_engine(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def refuse(*_args: Any, **_kwargs: Any) -> Any:
        raise AssertionError("the engine is not asked about zero maps")

    monkeypatch.setattr(service.merge_job, "merge_maps", refuse)
    job = MergeJob(space="lab", version=3, stamp=1.0, maps=(), previous=None)
    merged = MergedMap.model_validate_json(run_merge(job).merged_json)
    assert merged.version == 3
    assert merged.robots == []


def test_the_engines_match_cache_is_kept_per_space(
    make_map: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: list[tuple[str, int]] = []

    def recording(maps: Any, *, cache: Any = None, **kwargs: Any) -> merging.MergeResult:
        seen.append((maps[0].robot_id, id(cache)))
        cache[("r1", 1, "r2", 1)] = "match"
        return merging.MergeResult(merged=MergedMap(version=kwargs["version"]))

    monkeypatch.setattr(service.merge_job, "merge_maps", recording)
    run_merge(_job(make_map, space="a"))
    run_merge(_job(make_map, space="a"))
    run_merge(_job(make_map, space="b"))
    assert seen[0][1] == seen[1][1]  # the same space keeps its cache
    assert seen[2][1] != seen[0][1]  # robot ids and seqs repeat across spaces


def test_the_engines_incremental_state_is_kept_per_space_and_passed_to_the_next_merge(
    make_map: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    given: list[tuple[str, Any]] = []
    made: list[merging.MergeState] = []

    def recording(maps: Any, *, state: Any = None, **kwargs: Any) -> merging.MergeResult:
        given.append((maps[0].robot_id, state))
        made.append(merging.MergeState())
        return merging.MergeResult(merged=MergedMap(version=kwargs["version"]), state=made[-1])

    monkeypatch.setattr(service.merge_job, "merge_maps", recording)
    service.merge_job.configure_caches(1 << 24, 1 << 24, 1 << 24, 1 << 24)
    run_merge(_job(make_map, space="a"))
    run_merge(_job(make_map, space="a"))
    run_merge(_job(make_map, space="b"))
    assert given[0][1] is None  # none yet: a full merge
    assert given[1][1] is made[0]  # the space's last state
    assert given[2][1] is None  # another space starts from nothing
    service.merge_job.configure_caches(1 << 24, 1 << 24, 1 << 24)  # a restarted worker
    run_merge(_job(make_map, space="a"))
    assert given[3][1] is None


def test_a_merge_with_the_kept_state_equals_one_without(make_map: Any, real_engine: None) -> None:
    job = _job(make_map, space="incremental", robots=("r1", "r2", "r3"))
    service.merge_job.configure_caches(1 << 24, 1 << 24, 1 << 24, 1 << 24)
    first = run_merge(job)
    again = run_merge(job)  # with the state the first merge left
    service.merge_job.configure_caches(1 << 24, 1 << 24, 1 << 24, 1 << 24)
    cold = run_merge(job)
    assert again.merged_json == first.merged_json == cold.merged_json
    assert again.grid_json == cold.grid_json


def test_a_job_stopped_at_its_soft_deadline_is_pending_and_the_next_goes_on(
    make_map: Any, real_engine: None
) -> None:
    service.merge_job.configure_caches(1 << 24, 1 << 24, 1 << 24)
    job = _job(make_map, space="soft", robots=("r1", "r2", "r3"))
    late = dataclasses.replace(job, stop_after_s=-1.0)  # past it before the first search
    stopped = run_merge(late)
    assert stopped.pending is not None
    assert "deadline" in stopped.pending
    assert stopped.merged_json == b""
    assert stopped.left_out == ()  # no robot is blamed for it
    done = run_merge(job)
    assert done.pending is None
    merged = MergedMap.model_validate_json(done.merged_json)
    assert sorted(r.robot_id for r in merged.robots) == ["r1", "r2", "r3"]
