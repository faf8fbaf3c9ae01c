"""Incremental merging: a merge given the last MergeState equals a merge without it."""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import merging.anchoring
import merging.grid_overlay
import merging.merge
from merging import MergeResult, merge_maps
from merging.merge import MatchCache
from schemas import MergedMap, OccupancyGrid, RobotMap
from topomerge.bench.synthetic_buildings import Building, cut_view, irregular_building

TOLERANCE_M = 0.0
"""How far an incremental result may be from the full one, metres and radians: not at all.
Reused parts are the ones the full merge computes from the same inputs (content-keyed),
and the rest is computed by the same code, so the two merged maps serialise to the same
JSON and their grids have the same cells."""


def _chain_starts(building: Building, rng: np.random.Generator, count: int) -> list[int]:
    chain = [int(rng.integers(building.size))]
    while len(chain) < count:
        nxt = [n for n in building.graph.neighbors(chain[-1]) if n not in chain]
        chain.append(min(nxt) if nxt else int(rng.integers(building.size)))
    return chain


GridOf = Callable[[RobotMap], OccupancyGrid]


def _with_grid(robot_map: RobotMap, grid_of: GridOf) -> RobotMap:
    return robot_map.model_copy(update={"grid": grid_of(robot_map)})


def _fleet(grid_of: GridOf, seed: int = 3) -> dict[str, RobotMap]:
    """Two buildings: robots a0-a2 explore one, b0-b2 the other (two groups), every map
    with a grid drawn along its links."""
    rng = np.random.default_rng(seed)
    out: dict[str, RobotMap] = {}
    for prefix in ("a", "b"):
        building = irregular_building(rng)
        for i, start in enumerate(_chain_starts(building, rng, 3)):
            view = cut_view(building, f"{prefix}{i}", start, 22, rng, compass=False)
            first = view.robot_map.model_copy(update={"seq": 1})
            out[first.robot_id] = _with_grid(first, grid_of)
    return out


def _posted_again(robot_map: RobotMap, seq: int) -> RobotMap:
    """The same landmarks seen once more (detections and visits up), as a robot reposts."""
    nodes = [n.model_copy(update={"detections": n.detections + 1}) for n in robot_map.nodes]
    return robot_map.model_copy(update={"seq": seq, "nodes": nodes})


def _moved(robot_map: RobotMap, seq: int, shift: float, grid_of: GridOf) -> RobotMap:
    """The robot's map changed a lot: every landmark moved, its far half by ``shift`` m."""
    xs = np.array([n.x for n in robot_map.nodes])
    cut = float(np.median(xs))
    nodes = [
        n.model_copy(update={"x": n.x + (shift if n.x > cut else 0.05), "y": n.y - 0.03})
        for n in robot_map.nodes
    ]
    return _with_grid(robot_map.model_copy(update={"seq": seq, "nodes": nodes}), grid_of)


def _merge_both(
    maps: dict[str, RobotMap], previous: MergeResult, cache: MatchCache, version: int
) -> tuple[MergeResult, MergeResult]:
    """(incremental, full): the same maps, previous merged map and pairwise cache, with
    and without the last state."""
    full_cache = copy.deepcopy(dict(cache))
    ordered = list(maps.values())
    incremental = merge_maps(
        ordered, previous=previous.merged, cache=cache, version=version, state=previous.state
    )
    full = merge_maps(ordered, previous=previous.merged, cache=full_cache, version=version)
    return incremental, full


def _assert_same(incremental: MergeResult, full: MergeResult) -> None:
    assert incremental.merged.model_dump_json() == full.merged.model_dump_json()
    assert incremental.poses == full.poses
    if full.grid is None:
        assert incremental.grid is None
    else:
        assert incremental.grid is not None
        assert incremental.grid.model_dump_json() == full.grid.model_dump_json()


def _anchored(merged: MergedMap) -> set[str]:
    return {r.robot_id for r in merged.robots if r.anchored_to is not None}


Fleet = tuple[dict[str, RobotMap], MergeResult, dict[Any, Any]]
"""The fleet's maps, their first merge, and the pairwise cache it filled."""


@pytest.fixture(scope="module")
def merged_fleet(grid_of: GridOf) -> Fleet:
    maps = _fleet(grid_of)
    cache: dict[Any, Any] = {}
    first = merge_maps(list(maps.values()), cache=cache, version=1)
    return maps, first, cache


def _record_calls(monkeypatch: pytest.MonkeyPatch, module: Any, name: str) -> list[Any]:
    """Replace ``module.name`` by a wrapper that appends each call's first argument."""
    calls: list[Any] = []
    original: Callable[..., Any] = getattr(module, name)

    def recorded(*args: Any, **kwargs: Any) -> Any:
        calls.append(args[0])
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, recorded)
    return calls


def test_the_fleet_has_two_groups_of_anchored_robots(
    merged_fleet: Fleet,
) -> None:
    # the fixture is what the other tests need: robots joined in two separate groups
    _, first, _ = merged_fleet
    sizes = sorted(len(c.robot_ids) for c in first.merged.components)
    assert sizes[-2:] == [3, 3]
    assert len(_anchored(first.merged)) == 4
    assert first.grid is not None
    assert first.state.anchoring
    assert first.state.layers


def test_a_repost_of_the_same_landmarks_solves_no_group_and_resamples_no_grid(
    merged_fleet: Fleet,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    maps, first, cache = merged_fleet
    maps = {**maps, "b1": _posted_again(maps["b1"], 2)}
    solved = _record_calls(monkeypatch, merging.anchoring, "_anchor_group")
    resampled = _record_calls(monkeypatch, merging.grid_overlay, "_resample_window")
    fused = _record_calls(monkeypatch, merging.merge, "fuse_graphs")
    incremental = merge_maps(
        list(maps.values()),
        previous=first.merged,
        cache=copy.deepcopy(cache),
        version=2,
        state=first.state,
    )
    assert solved == []  # the counters changed, not where any robot's frame sits
    assert resampled == []  # nor any grid or pose
    assert [sorted(maps_fused) for maps_fused in fused] == [["b0", "b1", "b2"]]  # its counters
    full = merge_maps(
        list(maps.values()), previous=first.merged, cache=copy.deepcopy(cache), version=2
    )
    _assert_same(incremental, full)
    assert incremental.merged.robot("b1").seq == 2


def test_a_robot_whose_map_changed_a_lot_re_solves_only_its_own_group(
    merged_fleet: Fleet,
    grid_of: GridOf,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    maps, first, cache = merged_fleet
    maps = {**maps, "a2": _moved(maps["a2"], 2, 2.5, grid_of)}
    cache = copy.deepcopy(cache)
    solved = _record_calls(monkeypatch, merging.anchoring, "_anchor_group")
    incremental = merge_maps(
        list(maps.values()), previous=first.merged, cache=cache, version=2, state=first.state
    )
    # only robots of a's group were solved again; b's group came from the state
    assert solved
    assert all(r.startswith("a") for members in solved for r in members)
    full = merge_maps(list(maps.values()), previous=first.merged, cache=cache, version=2)
    _assert_same(incremental, full)
    assert incremental.poses["a2"] != first.poses["a2"]


def test_a_new_robot_and_a_removed_robot_give_the_full_result(
    merged_fleet: Fleet,
    grid_of: GridOf,
) -> None:
    maps, first, cache = merged_fleet
    cache = copy.deepcopy(cache)
    rng = np.random.default_rng(11)
    building = irregular_building(rng)
    newcomer = cut_view(building, "c0", int(rng.integers(building.size)), 18, rng, compass=False)
    grown = {**maps, "c0": _with_grid(newcomer.robot_map.model_copy(update={"seq": 1}), grid_of)}
    added, full = _merge_both(grown, first, cache, 2)
    _assert_same(added, full)
    assert "c0" in {r.robot_id for r in added.merged.robots}
    # then a robot of the first group leaves
    fewer = {k: v for k, v in grown.items() if k != "a1"}
    removed, full = _merge_both(fewer, added, cache, 3)
    _assert_same(removed, full)
    assert "a1" not in {r.robot_id for r in removed.merged.robots}


def test_a_stale_state_from_an_older_merge_still_gives_the_full_result(
    merged_fleet: Fleet,
    grid_of: GridOf,
) -> None:
    # the state of version 1, two changes behind (another worker merged in between)
    maps, first, cache = merged_fleet
    cache = copy.deepcopy(cache)
    changed = {**maps, "a2": _moved(maps["a2"], 2, 2.5, grid_of)}
    second = merge_maps(list(changed.values()), previous=first.merged, cache=cache, version=2)
    changed = {**changed, "b0": _moved(changed["b0"], 2, -1.5, grid_of)}
    full_cache = copy.deepcopy(cache)
    incremental = merge_maps(
        list(changed.values()), previous=second.merged, cache=cache, version=3, state=first.state
    )
    full = merge_maps(list(changed.values()), previous=second.merged, cache=full_cache, version=3)
    _assert_same(incremental, full)


def test_merging_again_with_its_own_state_changes_nothing(
    merged_fleet: Fleet,
) -> None:
    maps, first, cache = merged_fleet
    again = merge_maps(
        list(maps.values()),
        previous=first.merged,
        cache=copy.deepcopy(cache),
        version=1,
        state=first.state,
    )
    _assert_same(again, first)
    assert TOLERANCE_M == 0.0


def test_a_merge_stopped_at_its_deadline_keeps_its_pairs_and_goes_on(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from merging import MergeDeadlineError

    rng = np.random.default_rng(5)
    building = irregular_building(rng)
    maps = [  # one building, landmarks only: 6 pairs
        cut_view(building, f"r{i}", start, 18, rng, compass=False).robot_map
        for i, start in enumerate(_chain_starts(building, rng, 4))
    ]
    full = merge_maps(maps)
    clock = [0.0]

    class _Clock:
        @staticmethod
        def monotonic() -> float:
            clock[0] += 1.0  # one tick per look at the clock: one per pair search
            return clock[0]

    monkeypatch.setattr(merging.merge, "time", _Clock)
    cache: dict = {}
    with pytest.raises(MergeDeadlineError) as stopped:
        merge_maps(maps, cache=cache, deadline=2.5)  # two searches start, the third stops
    assert stopped.value.total == 6
    assert 0 < len(cache) < 6  # what was matched before the stop is kept
    kept = dict(cache)
    attempts = 1
    while True:  # each call goes on where the last stopped
        attempts += 1
        clock[0] = 0.0
        try:
            result = merge_maps(maps, cache=cache, deadline=2.5)
            break
        except MergeDeadlineError:
            assert len(cache) > len(kept)
            kept = dict(cache)
    assert attempts <= 6
    assert result.poses == full.poses
    assert {k: m.accepted for k, m in result.matches.items()} == {
        k: m.accepted for k, m in full.matches.items()
    }
