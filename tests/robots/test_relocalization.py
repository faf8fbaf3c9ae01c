"""Relocalization (Dedeoglu et al. 1999 §2.3.2): revisits match, closing a loop adds no nodes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from robots.mapper import RobotMapper
from robots.relocalization import exits_agree, find_match, kind_from_exits
from robots.synthetic import frames_along, ring_spec
from robots.topo_map import TopologicalMap
from schemas.geometry import compose, relative

HALF_PI = math.pi / 2


def test_unique_match_by_position_kind_and_exits() -> None:
    topo = TopologicalMap()
    topo.add_node("corner", 0.0, 0.0, [0.0, HALF_PI])
    topo.add_node("corner", 12.0, 0.0, [math.pi, HALF_PI])
    match = find_match(topo, "corner", 0.6, 0.3, [HALF_PI, 0.05], travelled=0.0)
    assert match is not None
    assert match.node_id == "n0"
    assert match.corrects_pose
    # wrong exits, too far, or another kind: no match
    assert find_match(topo, "corner", 0.6, 0.3, [math.pi, -HALF_PI], travelled=0.0) is None
    assert find_match(topo, "corner", 4.0, 0.0, [0.0, HALF_PI], travelled=0.0) is None
    assert find_match(topo, "dead_end", 0.5, 0.0, [0.0], travelled=0.0) is None
    # the radius grows with the distance travelled since the last correction
    assert find_match(topo, "corner", 4.0, 0.0, [0.0, HALF_PI], travelled=150.0) is not None


def test_ambiguous_matches_are_refused() -> None:
    topo = TopologicalMap()
    topo.add_node("t_junction", 0.0, 0.0, [0.0, math.pi, HALF_PI])
    topo.add_node("t_junction", 3.0, 0.0, [0.0, math.pi, HALF_PI])
    assert find_match(topo, "t_junction", 1.4, 0.0, [0.0, HALF_PI], travelled=40.0) is None
    # a junction seen with one exit fewer is still a candidate (corner vs T)
    assert find_match(topo, "corner", 0.2, 0.0, [0.0, HALF_PI], travelled=0.0) is not None


def test_doors_match_only_close_by_and_never_move_the_robot() -> None:
    topo = TopologicalMap()
    topo.add_node("door", 0.0, 1.0, [HALF_PI, 0.0, math.pi])
    match = find_match(topo, "door", 0.5, 1.0, [HALF_PI, 0.0, math.pi], travelled=100.0)
    assert match is not None
    assert not match.corrects_pose
    assert find_match(topo, "door", 2.0, 1.0, [HALF_PI], travelled=100.0) is None


def test_exit_helpers() -> None:
    assert exits_agree([0.0], [0.1, HALF_PI], math.radians(30))
    assert not exits_agree([math.pi], [0.0, HALF_PI], math.radians(30))
    assert [kind_from_exits([0.0] * n) for n in (1, 2, 3, 4)] == [
        "dead_end",
        "corner",
        "t_junction",
        "x_junction",
    ]


def _loop_walls() -> list[tuple[tuple[float, float], tuple[float, float]]]:
    outer = [(-1.0, -1.0), (13.0, -1.0), (13.0, 9.0), (-1.0, 9.0)]
    inner = [(1.0, 1.0), (11.0, 1.0), (11.0, 7.0), (1.0, 7.0)]
    walls = []
    for ring in (outer, inner):
        for k in range(4):
            walls.append((ring[k], ring[(k + 1) % 4]))
    return walls


def _loop_poses(laps: int) -> NDArray[np.float64]:
    """Counter-clockwise around the ring's centre line, turning in place at the corners."""
    corners = [(12.0, 0.0), (12.0, 8.0), (0.0, 8.0), (0.0, 0.0)]
    poses = []
    x, y, th = 3.0, 0.0, 0.0
    for _ in range(laps):
        for cx, cy in corners:
            while math.hypot(cx - x, cy - y) > 0.02:
                step = min(0.04, math.hypot(cx - x, cy - y))
                x += step * math.cos(th)
                y += step * math.sin(th)
                poses.append((x, y, th))
            for k in range(1, 21):
                poses.append((x, y, th + HALF_PI * k / 20))
            th += HALF_PI
    return np.array(poses)


def _drifting(true: NDArray[np.float64], scale: float, bias: float, dt: float = 0.1):
    """Odometry with a distance scale error and a constant gyro bias (rad/s)."""
    odom = [np.zeros(3)]
    for k in range(1, true.shape[0]):
        step = np.array(relative(true[k - 1], true[k]))
        step[0] *= scale
        step[1] *= scale
        step[2] += bias * dt
        odom.append(np.array(compose(odom[-1], step)))
    start = true[0]
    return np.array([np.array(compose(start, o)) for o in odom])


def test_closing_a_loop_yields_one_node_per_corner_not_two() -> None:
    spec = ring_spec(16, cone_width=math.radians(30.0), max_range=5.0)
    true = _loop_poses(laps=2)
    odom = _drifting(true, scale=1.03, bias=math.radians(0.2))
    mapper = RobotMapper("loop")
    for frame in frames_along(true, _loop_walls(), spec, odom_poses=odom):
        mapper.process(frame)
    corners = [n for n in mapper.topo.nodes if n.kind == "corner"]
    assert len(corners) == 4
    assert all(n.detections == 2 and n.visits == 2 for n in corners)
    revisits = [d for d in mapper.truth.detections if not d.new]
    assert len(revisits) >= 3
    # each revisit was matched to the node of the same true corner
    first = mapper.truth.node_true_positions()
    for det in revisits:
        assert det.true_xy is not None
        assert math.dist(first[det.node_id], det.true_xy) < 0.5
    # the links close the loop: four corridors, each traversed twice
    links = mapper.topo.links
    assert len(links) == 4
    assert sorted(link.traversals for link in links) == [1, 2, 2, 2]


def test_without_relocalization_the_second_lap_duplicates_the_corners() -> None:
    from robots.mapper import MapperConfig

    spec = ring_spec(16, cone_width=math.radians(30.0), max_range=5.0)
    true = _loop_poses(laps=2)
    odom = _drifting(true, scale=1.03, bias=math.radians(0.2))
    mapper = RobotMapper("loop", MapperConfig(relocalize=False))
    for frame in frames_along(true, _loop_walls(), spec, odom_poses=odom):
        mapper.process(frame)
    assert len([n for n in mapper.topo.nodes if n.kind == "corner"]) == pytest.approx(8, abs=1)
