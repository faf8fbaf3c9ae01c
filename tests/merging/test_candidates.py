"""Candidate correspondences: rotation-invariant layouts, ranking, and exit-aligned rotations."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from merging.candidates import (
    Candidates,
    aligned_exit_count,
    find_candidates,
    layout_descriptors,
    rotation_seeds,
)
from merging.config import MergeConfig
from merging.features import KIND_CODES, MapFeatures, map_features
from schemas import Node, NodeKind, RobotMap
from schemas.geometry import Pose, transform_points, wrap_angle
from topomerge.bench.synthetic_buildings import Building, RobotView

CONFIG = MergeConfig()
X_EXITS = [0.0, math.pi / 2, math.pi, -math.pi / 2]
CORNER_EXITS = [0.0, math.pi / 2]

ViewPair = tuple[Building, RobotView, RobotView]
"""A building and two robots' views of it (see conftest.py)."""


def _moved(robot_map: RobotMap, pose: Pose, robot_id: str = "copy") -> RobotMap:
    """The same map seen from another frame: ``pose`` applied to positions and exits."""
    xy = transform_points(pose, [(n.x, n.y) for n in robot_map.nodes])
    nodes = [
        n.model_copy(
            update={
                "x": float(p[0]),
                "y": float(p[1]),
                "exits": [float(wrap_angle(e + pose[2])) for e in n.exits],
            }
        )
        for n, p in zip(robot_map.nodes, xy, strict=True)
    ]
    return robot_map.model_copy(update={"robot_id": robot_id, "nodes": nodes})


def _one_node(kind: NodeKind, exits: list[float], compass: bool, robot_id: str) -> RobotMap:
    return RobotMap(
        robot_id=robot_id,
        seq=0,
        heading_reference="compass" if compass else "odometry",
        nodes=[Node(id="n", kind=kind, x=0.0, y=0.0, exits=exits)],
    )


def _pair(
    kind: NodeKind, exits_a: list[float], exits_b: list[float], compass: bool
) -> tuple[MapFeatures, MapFeatures, Candidates]:
    fa = map_features(_one_node(kind, exits_a, compass, "a"))
    fb = map_features(_one_node(kind, exits_b, compass, "b"))
    one = np.zeros(1, dtype=np.int64)
    return fa, fb, Candidates(one, one, np.zeros(1))


def _rotations(seeds_theta: np.ndarray) -> list[float]:
    return sorted(round(math.degrees(float(t))) for t in seeds_theta)


def test_layout_descriptors_do_not_change_when_the_map_is_rotated_and_moved(
    overlapping_views: Callable[..., ViewPair],
) -> None:
    _, view, _ = overlapping_views(1, False)
    original = map_features(view.robot_map)
    rotated = map_features(_moved(view.robot_map, (12.0, -7.0, 2.2)))
    ha = layout_descriptors(original, CONFIG.candidates.neighbour_radius)
    hb = layout_descriptors(rotated, CONFIG.candidates.neighbour_radius)
    assert ha.shape == (original.size, math.ceil(CONFIG.candidates.neighbour_radius) + 1)
    np.testing.assert_allclose(ha, hb, atol=1e-9)
    # and they describe something: nodes differ from each other
    assert ha.sum() > 0
    assert len({tuple(np.round(row, 6)) for row in ha}) > original.size // 2


def test_layout_descriptor_counts_each_neighbour_once_split_between_two_bins() -> None:
    robot_map = RobotMap(
        robot_id="r",
        seq=0,
        heading_reference="odometry",
        nodes=[
            Node(id="a", kind="corner", x=0.0, y=0.0),
            Node(id="b", kind="corner", x=2.5, y=0.0),
            Node(id="far", kind="corner", x=100.0, y=0.0),
        ],
    )
    hist = layout_descriptors(map_features(robot_map), radius=5.0)
    np.testing.assert_allclose(hist[0], [0, 0, 0.5, 0.5, 0, 0])
    np.testing.assert_allclose(hist[1], hist[0])
    np.testing.assert_allclose(hist[2], 0.0)  # nothing within 5 m


def test_find_candidates_keeps_the_true_partner_of_every_node_of_a_rotated_copy(
    overlapping_views: Callable[..., ViewPair],
) -> None:
    _, view, _ = overlapping_views(3, False)
    fa = map_features(view.robot_map)
    fb = map_features(_moved(view.robot_map, (-4.0, 9.0, -1.3)))
    cand = find_candidates(fa, fb, CONFIG)
    pairs = set(zip(cand.a.tolist(), cand.b.tolist(), strict=True))
    assert all((i, i) in pairs for i in range(fa.size))
    # ... and it is a ranking, not every pair
    assert len(pairs) < fa.size * fb.size / 2
    true_cost = cand.cost[cand.a == cand.b]
    np.testing.assert_allclose(true_cost, 0.0, atol=1e-12)


def test_find_candidates_never_pairs_incompatible_kinds(
    overlapping_views: Callable[..., ViewPair],
) -> None:
    _, a, b = overlapping_views(5, False)
    fa, fb = map_features(a.robot_map), map_features(b.robot_map)
    cand = find_candidates(fa, fb, CONFIG)
    assert cand.a.size > 0
    door, corner = KIND_CODES["door"], KIND_CODES["corner"]
    assert not np.any((fa.kinds[cand.a] == door) & (fb.kinds[cand.b] == corner))
    assert not np.any((fa.kinds[cand.a] == corner) & (fb.kinds[cand.b] == door))


def test_find_candidates_of_an_empty_map_is_empty() -> None:
    empty = map_features(RobotMap(robot_id="e", seq=0, heading_reference="odometry"))
    other = map_features(_one_node("corner", CORNER_EXITS, False, "o"))
    assert find_candidates(empty, other, CONFIG).a.size == 0
    assert find_candidates(other, empty, CONFIG).b.size == 0


def test_a_corner_gives_exactly_one_rotation() -> None:
    turn = math.radians(37)
    rotated = [float(wrap_angle(e + turn)) for e in CORNER_EXITS]
    fa, fb, cand = _pair("corner", CORNER_EXITS, rotated, compass=False)
    seeds = rotation_seeds(fa, fb, cand, CONFIG)
    assert _rotations(seeds.theta) == [-37]


def test_an_x_junction_gives_four_rotations() -> None:
    turn = math.radians(10)
    rotated = [float(wrap_angle(e + turn)) for e in X_EXITS]
    fa, fb, cand = _pair("x_junction", X_EXITS, rotated, compass=False)
    seeds = rotation_seeds(fa, fb, cand, CONFIG)
    assert _rotations(seeds.theta) == [-100, -10, 80, 170]


def test_compass_maps_keep_only_small_rotations() -> None:
    turn = math.radians(3)
    rotated = [float(wrap_angle(e + turn)) for e in X_EXITS]
    fa, fb, cand = _pair("x_junction", X_EXITS, rotated, compass=True)
    assert _rotations(rotation_seeds(fa, fb, cand, CONFIG).theta) == [-3]
    # a corner turned by 90 degrees cannot be the same corner between compass maps
    quarter = [float(wrap_angle(e + math.pi / 2)) for e in CORNER_EXITS]
    fa, fb, cand = _pair("corner", CORNER_EXITS, quarter, compass=True)
    assert rotation_seeds(fa, fb, cand, CONFIG).size == 0
    fa, fb, cand = _pair("corner", CORNER_EXITS, quarter, compass=False)
    assert _rotations(rotation_seeds(fa, fb, cand, CONFIG).theta) == [-90]


def test_exits_that_do_not_fit_give_no_rotation() -> None:
    # a corner's exits 90 degrees apart cannot lie on a door's, 180 degrees apart
    fa, fb, cand = _pair("corner", CORNER_EXITS, [0.0, math.pi], compass=False)
    assert rotation_seeds(fa, fb, cand, CONFIG).size == 0


def test_nodes_without_exits_get_rotation_zero_between_compass_maps() -> None:
    fa, fb, cand = _pair("door", [], [], compass=True)
    seeds = rotation_seeds(fa, fb, cand, CONFIG)
    assert seeds.theta.tolist() == [0.0]


def test_nodes_without_exits_borrow_rotations_from_their_neighbours() -> None:
    base = RobotMap(
        robot_id="a",
        seq=0,
        heading_reference="odometry",
        nodes=[
            Node(id="p", kind="door", x=0.0, y=0.0),
            Node(id="q", kind="door", x=4.0, y=0.0),
            Node(id="r", kind="door", x=0.0, y=9.0),
        ],
    )
    turn = 0.8
    fa = map_features(base)
    fb = map_features(_moved(base, (3.0, 1.0, turn), robot_id="b"))
    zero = np.zeros(1, dtype=np.int64)
    seeds = rotation_seeds(fa, fb, Candidates(zero, zero, np.zeros(1)), CONFIG)
    assert seeds.size >= 1
    # the neighbours at equal distances (4 m and 9 m) give the true rotation
    assert np.any(np.abs(wrap_angle(seeds.theta + turn)) < 1e-9)


def test_aligned_exit_count_counts_rotated_exits_within_tolerance() -> None:
    nan = math.nan
    exits_a = np.array([[0.0, math.pi / 2, nan], [0.0, math.pi / 2, math.pi]])
    exits_b = np.array([[0.1, math.pi / 2 + 0.1, nan], [0.0, nan, nan]])
    theta = np.array([-0.1, math.pi])
    counts = aligned_exit_count(exits_a, exits_b, theta, tolerance=math.radians(5))
    assert counts.tolist() == [2, 1]
    # no rotation: 0.1 rad is beyond a 5 degree tolerance
    counts = aligned_exit_count(exits_a, exits_b, np.zeros(2), tolerance=math.radians(5))
    assert counts.tolist() == [0, 1]


@pytest.mark.parametrize("seed", [0, 4])
def test_rotation_seeds_include_the_true_rotation_of_a_copy(
    seed: int, overlapping_views: Callable[..., ViewPair]
) -> None:
    _, view, _ = overlapping_views(seed, False)
    turn = -2.5
    fa = map_features(view.robot_map)
    fb = map_features(_moved(view.robot_map, (1.0, 2.0, turn)))
    cand = find_candidates(fa, fb, CONFIG)
    seeds = rotation_seeds(fa, fb, cand, CONFIG)
    true_pair = seeds.a == seeds.b
    hits = true_pair & (np.abs(wrap_angle(seeds.theta + turn)) < 1e-6)
    # every node with exits seeds the true rotation for its own partner
    with_exits = np.nonzero(fa.exit_count > 0)[0]
    assert set(seeds.a[hits].tolist()) >= set(with_exits.tolist())
