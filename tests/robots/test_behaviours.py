"""Behaviours: corridor following, U-turns, exit choice by memory, safe navigation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robots.behaviours import (
    Command,
    Explorer,
    ExplorerConfig,
    PointToPoint,
    SafeNavigator,
    SonarView,
)
from robots.errors import RobotsError
from robots.sensors import pioneer_at_ring, sonar_preset
from robots.simulation import RobotConfig, SimulatedRobot
from robots.types import SonarRingSpec
from robots.world import World
from robots.world_builder import BuildingPlan, build_world

NO_RANDOM = ExplorerConfig(random_exit_probability=0.0)


def _corridor(length: float) -> World:
    return build_world(
        BuildingPlan(
            "corridor",
            "one straight corridor",
            2.0,
            {"A": (0.0, 0.0), "B": (length, 0.0)},
            [("A", "B")],
            start_poses={"a": (2.0, 0.0, 0.0)},
        )
    )


def _tee() -> World:
    """Corridor W(0,0)-E(20,0) with a stem from M(10,0) north to N(10,10)."""
    return build_world(
        BuildingPlan(
            "tee",
            "a T",
            2.0,
            {"W": (0.0, 0.0), "M": (10.0, 0.0), "E": (20.0, 0.0), "N": (10.0, 10.0)},
            [("W", "M"), ("M", "E"), ("M", "N")],
            start_poses={"stem": (10.0, 8.0, -0.5 * math.pi)},
        )
    )


def test_a_robot_in_a_straight_corridor_stays_centred_and_clear() -> None:
    world = _corridor(40.0)
    robot = SimulatedRobot(world, [3.0, 0.35, 0.15], config=RobotConfig(explorer=NO_RANDOM), rng=4)
    ys = []
    for frame in robot.run(60.0):
        assert frame.true_pose is not None
        if frame.t > 15.0:
            ys.append(frame.true_pose[1])
    assert robot.contacts == 0
    assert max(abs(y) for y in ys) < 0.25  # of a 2 m corridor's centre line
    assert robot.true_pose[0] > 20.0  # and it made progress (about 0.4 m/s)


def test_it_u_turns_at_a_dead_end() -> None:
    world = _corridor(12.0)
    robot = SimulatedRobot(world, "a", config=RobotConfig(explorer=NO_RANDOM), rng=2)
    xs = [f.true_pose[0] for f in robot.run(80.0) if f.true_pose is not None]
    turn_at = int(np.argmax(xs))
    assert xs[turn_at] > 10.3  # went to the end (the end wall is at x = 13)
    assert min(xs[turn_at:]) < 4.0  # and came back
    assert "back" in [d for _, d in robot.controller.explorer.decisions]  # type: ignore[attr-defined]
    assert robot.contacts == 0


def _first_branch(robot: SimulatedRobot, seconds: float) -> str:
    for frame in robot.run(seconds):
        assert frame.true_pose is not None
        x, y = frame.true_pose[:2]
        if y < 1.0 and x < 6.0:
            return "west"
        if y < 1.0 and x > 14.0:
            return "east"
    return "none"


def test_at_a_t_it_prefers_right_when_both_branches_are_new() -> None:
    robot = SimulatedRobot(_tee(), "stem", config=RobotConfig(explorer=NO_RANDOM), rng=1)
    # heading south down the stem, right is west
    assert _first_branch(robot, 60.0) == "west"


def test_at_a_t_it_prefers_the_unvisited_branch_over_turning_right() -> None:
    world = _tee()
    robot = SimulatedRobot(world, "stem", config=RobotConfig(explorer=NO_RANDOM), rng=1)
    explorer = robot.controller.explorer  # type: ignore[attr-defined]
    assert isinstance(explorer, Explorer)
    # the explorer's memory frame is the start position with compass-aligned axes: mark
    # the west branch as driven through twice
    start = world.start_pose("stem")
    for x in np.arange(0.5, 9.0, 0.25):
        for _ in range(20):
            key = explorer._cell(x - start[0], 0.0 - start[1])
            explorer.visits[key] = explorer.visits.get(key, 0) + 1
    assert _first_branch(robot, 60.0) == "east"


def test_the_visit_memory_counts_where_the_robot_drove() -> None:
    world = _corridor(20.0)
    robot = SimulatedRobot(world, "a", config=RobotConfig(explorer=NO_RANDOM), rng=0)
    for _ in robot.run(20.0):
        pass
    explorer = robot.controller.explorer  # type: ignore[attr-defined]
    ahead = robot.true_pose[0] - 2.0  # metres driven along +x from the start
    assert explorer.visited(0.5 * ahead, 0.0) > 0
    assert explorer.visited(0.0, 5.0) == 0


def _view(ranges: list[float], spec: SonarRingSpec | None = None) -> SonarView:
    view = SonarView(spec or pioneer_at_ring())
    view.update(np.array(ranges))
    return view


def test_safe_navigator_stops_and_turns_toward_the_open_side() -> None:
    safe = SafeNavigator()
    # obstacle 0.2 m ahead, more room on the left (angles -90 .. 90)
    cmd = safe.command(_view([0.5, 0.6, 0.25, 0.2, 0.25, 2.0, 3.0]))
    assert cmd is not None
    assert cmd.v <= 0.0
    assert cmd.omega > 0.0
    assert safe.command(_view([1.0, 2.0, 3.0, 3.0, 3.0, 2.0, 1.0])) is None


def test_safe_navigator_detects_a_stall_from_odometry() -> None:
    safe = SafeNavigator()
    view = _view([1.0, 5.0, 5.0, 5.0, 5.0, 5.0, 1.2])  # a grazing wall reads max range
    pose = np.zeros(3)
    results = []
    for _ in range(5):
        results.append(safe.command(view, pose))
        safe.note(results[-1] or Command(0.3, 0.0))  # the explorer keeps pushing
    assert results[0] is None
    assert any(r is not None for r in results)
    assert safe.stalls == 1


def test_dropouts_repeat_the_last_reading() -> None:
    view = _view([1.0, 2.0, 3.0, 4.0, 3.0, 2.0, 1.0])
    view.update(np.array([np.nan, 2.5, np.nan, 4.0, 3.0, 2.0, 1.0]))
    assert view.ranges[0] == 1.0
    assert view.ranges[1] == 2.5


def test_point_to_point_drives_to_the_goal_on_odometry() -> None:
    p2p = PointToPoint((1.0, 0.0), speed=0.3)
    pose = np.array([0.0, 0.0, 0.3])
    cmd = p2p.command(pose)
    assert cmd.omega < 0.0  # turn right toward the goal
    assert p2p.done(np.array([1.02, 0.0, 0.0]))
    assert p2p.done(np.array([1.5, 0.0, 0.0]))  # passed it
    assert not p2p.done(np.array([0.5, 0.0, 0.0]))


def test_the_explorer_refuses_a_ring_without_side_sonars() -> None:
    front_only = SonarRingSpec(
        angles=np.radians([-20.0, 0.0, 20.0]),
        offsets=np.zeros((3, 2)),
        cone_width=0.5,
        min_range=0.03,
        max_range=5.0,
    )
    with pytest.raises(RobotsError, match="each side"):
        Explorer(front_only)


def test_the_explorer_runs_with_every_sonar_preset() -> None:
    world = _corridor(30.0)
    for name in ("pioneer16", "ring24"):
        robot = SimulatedRobot(world, "a", sonar=sonar_preset(name), rng=3)
        for _ in robot.run(30.0):
            pass
        assert robot.contacts == 0
        assert robot.true_pose[0] > 8.0


def test_an_exits_visit_level_rises_by_one_per_doubling_of_its_visits() -> None:
    from robots.behaviours.explorer import _visit_level

    assert [_visit_level(n) for n in (0, 4, 5, 9, 10, 19, 20, 40)] == [0, 0, 1, 1, 2, 2, 3, 4]
