"""One merge job: stored bytes in, merged JSON out, the version and stamp enforced."""

from __future__ import annotations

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
