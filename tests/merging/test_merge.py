"""merge_maps end to end: components, poses against ground truth, grids, caching, steadiness."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from scipy import ndimage

from merging import MergingError, merge_maps, with_derived_topology
from merging.config import MergeConfig
from merging.merge import CachedMatch
from merging.pairwise import PairMatch, match_pair
from schemas import (
    MAX_ROBOTS_PER_SPACE,
    REFUSAL_CODES,
    MergedMap,
    OccupancyGrid,
    Pose2D,
    ReasonCode,
    RobotMap,
)
from schemas.geometry import Pose
from topomerge.bench.synthetic_buildings import (
    Building,
    RobotView,
    cut_view,
    irregular_building,
    oracle_alignment,
    true_correspondences,
)

ViewPair = tuple[Building, RobotView, RobotView]
"""A building and two robots' views of it (see conftest.py)."""


def _pose(p: Pose2D) -> Pose:
    return (p.x, p.y, p.theta)


def _four_chained_views(seed: int) -> list[RobotView]:
    """Robots r0..r3 starting at four consecutive landmarks of one building."""
    rng = np.random.default_rng(seed)
    building = irregular_building(rng)
    chain = [int(rng.integers(building.size))]
    while len(chain) < 4:
        chain.append(min(n for n in building.graph.neighbors(chain[-1]) if n not in chain))
    return [
        cut_view(building, f"r{i}", start, 22, rng, compass=False) for i, start in enumerate(chain)
    ]


def _plus_grid() -> OccupancyGrid:
    """A hand-made grid of a plus-shaped corridor crossing (1.7 m wide arms, 10 m across)."""
    n, centre, half = 120, 60, 8
    rows, cols = np.mgrid[0:n, 0:n]
    free = ((np.abs(rows - centre) <= half) & (cols >= 10) & (cols < n - 10)) | (
        (np.abs(cols - centre) <= half) & (rows >= 10) & (rows < n - 10)
    )
    cells = np.full((n, n), -1, dtype=np.int8)
    cells[ndimage.binary_dilation(free, iterations=2)] = 100
    cells[free] = 0
    return OccupancyGrid.from_array(cells, 0.1, Pose2D(x=-6.0, y=-6.0))


def test_merge_maps_joins_two_overlapping_views_near_the_oracle_pose(
    overlapping_views: Callable[..., ViewPair],
    pose_error_of: Callable[..., tuple[float, float]],
) -> None:
    _, a, b = overlapping_views(1, False)
    result = merge_maps([b.robot_map, a.robot_map], version=7, stamp=12.5)
    merged = result.merged
    assert merged.version == 7
    assert merged.stamp == 12.5
    assert len(merged.components) == 1
    assert merged.components[0].root_robot_id == "a"
    assert merged.components[0].robot_ids == ["a", "b"]
    status_b = merged.robot("b")
    assert status_b is not None
    assert status_b.anchored
    assert status_b.anchored_to == "a"
    assert len(status_b.anchors) >= 3
    assert 0.0 < status_b.confidence <= 1.0
    oracle = oracle_alignment(a, b)
    assert oracle is not None
    b_xy = np.array([(n.x, n.y) for n in b.robot_map.nodes])
    shift, turn = pose_error_of(_pose(result.poses["b"]), oracle, b_xy)
    assert shift < 0.5
    assert turn < 3.0
    # the shared landmarks were fused: fewer merged nodes than the two maps have
    total = len(a.robot_map.nodes) + len(b.robot_map.nodes)
    shared = len(true_correspondences(a, b))
    assert len(merged.nodes) <= total - shared + 3
    assert sum(n.anchor for n in merged.nodes) >= shared - 3
    assert result.grid is None  # nobody sent a grid


def test_merge_maps_returns_the_overlay_when_the_maps_carry_grids(
    overlapping_views: Callable[..., ViewPair],
    grid_of: Callable[[RobotMap], OccupancyGrid],
) -> None:
    _, a, b = overlapping_views(3, True)
    ma = a.robot_map.model_copy(update={"grid": grid_of(a.robot_map)})
    mb = b.robot_map.model_copy(update={"grid": grid_of(b.robot_map)})
    result = merge_maps([ma, mb])
    match = result.matches["a", "b"]
    assert match.accepted, match.reason
    assert match.acceptance is not None
    assert match.acceptance >= MergeConfig().decision.min_acceptance
    grid = result.grid
    assert grid is not None
    assert ma.grid is not None
    assert mb.grid is not None
    known = int(np.sum(grid.to_array() >= 0))
    known_a = int(np.sum(ma.grid.to_array() >= 0))
    known_b = int(np.sum(mb.grid.to_array() >= 0))
    # the overlay holds both robots' cells, the overlap counted once
    assert max(known_a, known_b) < known < known_a + known_b


def test_the_merged_map_is_valid_on_the_wire(
    overlapping_views: Callable[..., ViewPair], grid_of: Callable[[RobotMap], OccupancyGrid]
) -> None:
    _, a, b = overlapping_views(3, True)
    ma = a.robot_map.model_copy(update={"grid": grid_of(a.robot_map)})
    result = merge_maps([ma, b.robot_map])
    assert MergedMap.model_validate_json(result.merged.model_dump_json()) == result.merged
    assert result.grid is not None
    assert OccupancyGrid.model_validate_json(result.grid.model_dump_json()) == result.grid


def _with_long_ids(robot_map: RobotMap, robot_id: str) -> RobotMap:
    """The same map with a long robot id and long (valid) node ids."""
    new_id = {n.id: f"{n.id}-{'x' * 40}" for n in robot_map.nodes}
    nodes = [n.model_copy(update={"id": new_id[n.id]}) for n in robot_map.nodes]
    links = [
        link.model_copy(update={"source": new_id[link.source], "target": new_id[link.target]})
        for link in robot_map.links
    ]
    raw = robot_map.model_copy(update={"robot_id": robot_id, "nodes": nodes, "links": links})
    return RobotMap.model_validate_json(raw.model_dump_json())  # valid on the wire


def test_the_merged_map_is_valid_on_the_wire_with_long_ids(
    overlapping_views: Callable[..., ViewPair],
) -> None:
    _, a, b = overlapping_views(1, False)
    maps = [_with_long_ids(a.robot_map, "a" * 40), _with_long_ids(b.robot_map, "b" * 40)]
    result = merge_maps(maps)
    status = result.merged.robot("b" * 40)
    assert status is not None
    assert status.anchored
    assert MergedMap.model_validate_json(result.merged.model_dump_json()) == result.merged


def test_merge_maps_is_deterministic(
    overlapping_views: Callable[..., ViewPair], grid_of: Callable[[RobotMap], OccupancyGrid]
) -> None:
    _, a, b = overlapping_views(4, False)
    ma = a.robot_map.model_copy(update={"grid": grid_of(a.robot_map)})
    mb = b.robot_map.model_copy(update={"grid": grid_of(b.robot_map)})
    first = merge_maps([ma, mb])
    second = merge_maps([mb, ma])
    assert first.merged == second.merged
    assert first.grid == second.grid
    assert first.poses == second.poses


def test_with_previous_and_nothing_changed_the_merged_frame_stays_put(
    overlapping_views: Callable[..., ViewPair],
) -> None:
    _, a, b = overlapping_views(1, False)
    first = merge_maps([a.robot_map, b.robot_map])
    again = merge_maps([a.robot_map, b.robot_map], previous=first.merged, version=1)
    assert again.merged.components == first.merged.components
    assert again.merged.nodes == first.merged.nodes
    for robot in ("a", "b"):
        np.testing.assert_allclose(_pose(again.poses[robot]), _pose(first.poses[robot]), atol=1e-6)


def test_a_previous_root_stays_the_root_when_a_new_robot_joins(
    three_views: Callable[..., list[RobotView]],
) -> None:
    a, b, c = three_views(0)
    before = merge_maps([b.robot_map, c.robot_map])
    assert before.merged.components[0].root_robot_id == "b"
    after = merge_maps([a.robot_map, b.robot_map, c.robot_map], previous=before.merged)
    assert len(after.merged.components) == 1
    assert after.merged.components[0].root_robot_id == "b"
    assert _pose(after.poses["b"]) == (0.0, 0.0, 0.0)
    status_a = after.merged.robot("a")
    assert status_a is not None
    assert status_a.anchored
    # c has not moved in the merged frame (the new robot only refines it a little)
    dx = after.poses["c"].x - before.poses["c"].x
    dy = after.poses["c"].y - before.poses["c"].y
    assert np.hypot(dx, dy) < 0.3
    assert abs(after.poses["c"].theta - before.poses["c"].theta) < np.radians(1.0)
    # without the previous merge the alphabetically first robot would be the root
    fresh = merge_maps([a.robot_map, b.robot_map, c.robot_map])
    assert fresh.merged.components[0].root_robot_id == "a"


def test_merge_maps_does_not_search_unchanged_pairs_again_with_a_cache(
    overlapping_views: Callable[..., ViewPair], monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[tuple[str, str]] = []

    def counting(*args: Any, **kwargs: Any) -> PairMatch:
        calls.append((args[0].robot_id, args[1].robot_id))
        return match_pair(*args, **kwargs)

    monkeypatch.setattr("merging.merge.match_pair", counting)
    _, a, b = overlapping_views(1, False)
    cache: dict[tuple[str, str], CachedMatch] = {}
    first = merge_maps([a.robot_map, b.robot_map], cache=cache)
    assert calls == [("a", "b")]
    assert set(cache) == {("a", "b")}
    assert first.matches[("a", "b")].accepted
    second = merge_maps([a.robot_map, b.robot_map], cache=cache, previous=first.merged)
    assert calls == [("a", "b")]  # not matched again
    assert second.merged.nodes == first.merged.nodes
    # a new snapshot of b with the same landmarks, links and grid: the result is kept
    newer_b = b.robot_map.model_copy(update={"seq": 2})
    third = merge_maps([a.robot_map, newer_b], cache=cache, previous=second.merged)
    assert calls == [("a", "b")]
    assert third.matches[("a", "b")] is second.matches[("a", "b")]
    assert cache[("a", "b")].seq_b == 2
    # one landmark of b moved by 5 cm: verified again at the last pose only
    nodes = list(newer_b.nodes)
    nodes[0] = nodes[0].model_copy(update={"x": nodes[0].x + 0.05})
    moved_b = newer_b.model_copy(update={"seq": 3, "nodes": nodes})
    fourth = merge_maps([a.robot_map, moved_b], cache=cache, previous=third.merged)
    assert calls == [("a", "b")]
    assert fourth.matches[("a", "b")].accepted
    assert "verified again" in fourth.matches[("a", "b")].reason
    assert cache[("a", "b")].seq_b == 3


def test_a_grown_map_is_searched_again_and_a_refusal_is_kept_until_then(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    calls: list[tuple[str, str]] = []

    def counting(*args: Any, **kwargs: Any) -> PairMatch:
        calls.append((args[0].robot_id, args[1].robot_id))
        return match_pair(*args, **kwargs)

    monkeypatch.setattr("merging.merge.match_pair", counting)
    rng = np.random.default_rng(3)
    building = irregular_building(rng)
    a = cut_view(building, "a", 0, 20, rng, compass=True)
    d = cut_view(building, "d", building.size - 1, 20, rng, compass=True, forbidden=a.visited)
    cache: dict[tuple[str, str], CachedMatch] = {}
    merge_maps([a.robot_map, d.robot_map], cache=cache)
    assert calls == [("a", "d")]
    assert not cache[("a", "d")].match.accepted
    # a new seq with the same landmarks keeps the refusal without a search
    merge_maps([a.robot_map, d.robot_map.model_copy(update={"seq": 2})], cache=cache)
    assert calls == [("a", "d")]
    # a map that grew by a quarter is searched again
    bigger = cut_view(building, "d", building.size - 1, 40, rng, compass=True, forbidden=a.visited)
    merge_maps([a.robot_map, bigger.robot_map.model_copy(update={"seq": 3})], cache=cache)
    assert calls == [("a", "d"), ("a", "d")]


def test_every_anchored_robot_reports_an_accepted_match_and_its_confidence() -> None:
    # seed 15: r1-r3 is refused as ambiguous; r3 is placed by its accepted matches with r0
    # and r2 (and the chained pose through r1 agrees)
    result = merge_maps([v.robot_map for v in _four_chained_views(15)])
    assert len(result.merged.components) == 1
    for status in result.merged.robots:
        if status.anchored_to is None:
            continue
        low, high = sorted((status.robot_id, status.anchored_to))
        assert result.matches[low, high].accepted, (status.robot_id, status.reason)
        assert status.confidence > 0.0, (status.robot_id, status.reason)


def test_merge_maps_refuses_repeated_robot_ids(overlapping_views: Callable[..., ViewPair]) -> None:
    _, a, b = overlapping_views(1, False)
    clash = b.robot_map.model_copy(update={"robot_id": "a"})
    with pytest.raises(MergingError, match="repeated: a"):
        merge_maps([a.robot_map, clash])


def test_merge_maps_refuses_more_robots_than_a_space_may_hold() -> None:
    maps = [
        RobotMap(robot_id=f"r{i}", seq=0, heading_reference="odometry")
        for i in range(MAX_ROBOTS_PER_SPACE + 1)
    ]
    with pytest.raises(MergingError, match=str(MAX_ROBOTS_PER_SPACE)):
        merge_maps(maps)


def test_disjoint_robots_get_separate_components_and_a_reason(
    disjoint_views: Callable[..., ViewPair],
) -> None:
    _, a, b = disjoint_views(1, False)
    result = merge_maps([a.robot_map, b.robot_map])
    merged = result.merged
    assert len(merged.components) == 2
    status_a, status_b = merged.robot("a"), merged.robot("b")
    assert status_a is not None
    assert status_b is not None
    assert {status_a.component, status_b.component} == {0, 1}
    lone = status_b if status_b.component == 1 else status_a
    assert not lone.anchored
    assert lone.anchored_to is None
    assert lone.confidence == 0.0
    assert "not merged yet" in lone.reason
    assert lone.reason_code is not None
    assert lone.reason_code.value in REFUSAL_CODES
    placed = status_a if lone is status_b else status_b
    assert placed.reason_code is lone.reason_code  # the same refused match
    assert merged.components[1].frame_id == "merged/1"
    assert {n.component for n in merged.nodes} == {0, 1}
    assert len(merged.nodes) == len(a.robot_map.nodes) + len(b.robot_map.nodes)
    assert not any(n.anchor for n in merged.nodes)


def test_merge_maps_of_no_maps_is_empty() -> None:
    result = merge_maps([])
    assert result.merged.robots == []
    assert result.merged.components == []
    assert result.grid is None


def test_a_robot_that_sent_only_a_grid_gets_the_graph_of_its_grid() -> None:
    grid_only = RobotMap(robot_id="g", seq=1, heading_reference="odometry", grid=_plus_grid())
    derived = with_derived_topology(grid_only)
    assert derived.nodes
    kinds = sorted(n.kind for n in derived.nodes)
    assert "x_junction" in kinds
    crossing = next(n for n in derived.nodes if n.kind == "x_junction")
    assert np.hypot(crossing.x, crossing.y) < 0.5  # the crossing is at the frame's origin
    assert derived.links
    assert derived.grid == grid_only.grid
    result = merge_maps([grid_only])
    assert len(result.merged.nodes) == len(derived.nodes)
    assert result.grid is not None


def test_a_robot_whose_grid_shows_no_free_space_yet_does_not_stop_the_merge(
    overlapping_views: Callable[..., ViewPair],
) -> None:
    _, a, b = overlapping_views(1, False)
    unexplored = OccupancyGrid.from_array(np.full((50, 50), -1, dtype=np.int8), 0.05)
    newcomer = RobotMap(robot_id="c", seq=1, heading_reference="odometry", grid=unexplored)
    result = merge_maps([a.robot_map, b.robot_map, newcomer])
    status_b = result.merged.robot("b")
    assert status_b is not None
    assert status_b.anchored
    assert result.merged.robot("c") is not None


def test_with_derived_topology_leaves_a_map_with_nodes_alone(
    overlapping_views: Callable[..., ViewPair],
) -> None:
    _, a, _ = overlapping_views(1, False)
    with_grid = a.robot_map.model_copy(update={"grid": _plus_grid()})
    assert with_derived_topology(with_grid) is with_grid
    bare = RobotMap(robot_id="e", seq=0, heading_reference="odometry")
    assert with_derived_topology(bare) is bare


def test_a_robot_that_owns_its_empty_graph_is_not_given_one_from_its_grid() -> None:
    cells = np.full((60, 60), 100, dtype=np.int8)
    cells[25:35, :] = 0
    cells[:, 25:35] = 0
    grid = OccupancyGrid.from_array(cells, 0.1)
    own = RobotMap(
        robot_id="r", seq=1, heading_reference="compass", grid=grid, topology_source="robot"
    )
    assert with_derived_topology(own).nodes == []
    auto = own.model_copy(update={"topology_source": "auto"})
    assert with_derived_topology(auto).nodes


def test_statuses_carry_the_code_of_their_reason(
    overlapping_views: Callable[..., ViewPair],
) -> None:
    _, a, b = overlapping_views(1, False)
    merged = merge_maps([a.robot_map, b.robot_map]).merged
    codes = {s.robot_id: s.reason_code for s in merged.robots}
    assert codes == {"a": ReasonCode.ROOT, "b": ReasonCode.ANCHORED}
    only = merge_maps([a.robot_map]).merged.robots[0]
    assert only.reason_code is ReasonCode.ALONE
