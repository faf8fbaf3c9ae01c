"""Simulated robots: frames, determinism, walls, several robots, coverage, measurements."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from robots.behaviours import Command
from robots.errors import RobotsError
from robots.simulation import (
    RobotConfig,
    SimulatedRobot,
    measure_odometry_drift,
    measure_simulator_speed,
    run_robots,
)
from robots.types import SensorFrame
from robots.world import World
from robots.world_json import load_world

ROOT = Path(__file__).resolve().parents[2]


class _Straight:
    """A controller that drives straight ahead and records what it was shown."""

    def __init__(self, v: float = 0.5, omega: float = 0.0) -> None:
        self.v, self.omega = v, omega
        self.seen: list[SensorFrame] = []

    def command(self, frame: SensorFrame) -> Command:
        self.seen.append(frame)
        return Command(self.v, self.omega)


def _box() -> World:
    return World(
        [[0, 0, 10, 0], [10, 0, 10, 4], [10, 4, 0, 4], [0, 4, 0, 0]],
        start_poses={"c": (2.0, 2.0, 0.0)},
        name="box",
    )


def test_step_produces_a_frame_at_ten_hertz() -> None:
    robot = SimulatedRobot(_box(), "c", sonar="pioneer16", rng=0)
    frames = list(robot.run(1.0))
    assert len(frames) == 10
    assert [f.t for f in frames] == pytest.approx([0.1 * i for i in range(10)])
    first = frames[0]
    assert first.ranges.shape == (16,)
    assert first.sonar.count == 16
    np.testing.assert_array_equal(first.odom_pose, [0.0, 0.0, 0.0])
    assert first.true_pose is not None
    np.testing.assert_allclose(first.true_pose, [2.0, 2.0, 0.0])
    assert first.compass is not None
    assert math.degrees(first.compass) / 2.0 == pytest.approx(
        round(math.degrees(first.compass) / 2)
    )


def test_controllers_never_see_the_true_pose() -> None:
    spy = _Straight(0.2)
    robot = SimulatedRobot(_box(), "c", rng=0, controller=spy)
    out = list(robot.run(2.0))
    assert all(f.true_pose is None for f in spy.seen)
    assert all(f.true_pose is not None for f in out)


def test_runs_are_reproducible_with_a_seed() -> None:
    a = SimulatedRobot("office_loop", "east", rng=21)
    b = SimulatedRobot("office_loop", "east", rng=21)
    for fa, fb in zip(a.run(20.0), b.run(20.0), strict=True):
        np.testing.assert_array_equal(fa.ranges, fb.ranges)
        np.testing.assert_array_equal(fa.odom_pose, fb.odom_pose)
    c = SimulatedRobot("office_loop", "east", rng=22)
    assert not np.array_equal(list(c.run(20.0))[-1].ranges, fa.ranges)


def test_the_body_never_enters_a_wall() -> None:
    robot = SimulatedRobot(_box(), "c", rng=0, controller=_Straight(0.5))
    for _ in robot.run(30.0):
        assert robot.world.clearance(robot.true_pose[None, :2])[0] >= robot.config.radius
    assert robot.true_pose[0] == pytest.approx(10.0 - robot.config.radius, abs=0.06)
    assert robot.contacts > 0


def test_distance_and_trajectory_match_the_motion() -> None:
    robot = SimulatedRobot(
        _box(), "c", config=RobotConfig.noiseless(), rng=0, controller=_Straight(0.4, 0.1)
    )
    for _ in robot.run(10.0):
        pass
    traj = robot.true_trajectory
    assert traj.shape == (101, 4)
    path = float(np.sum(np.hypot(np.diff(traj[:, 1]), np.diff(traj[:, 2]))))
    assert robot.distance_travelled == pytest.approx(path, rel=1e-3)
    # perfect odometry: dead reckoning is the truth
    np.testing.assert_allclose(robot.odometry_in_world(), robot.true_pose, atol=1e-9)
    assert robot.odometry_error() == pytest.approx(0.0, abs=1e-9)


def test_noisy_odometry_drifts_from_the_truth() -> None:
    robot = SimulatedRobot(_box(), "c", rng=5, controller=_Straight(0.4, 0.3))
    for _ in robot.run(60.0):
        pass
    assert robot.odometry_error() > 0.05


def test_several_robots_step_together_with_independent_noise() -> None:
    world = load_world("hospital")
    robots = [
        SimulatedRobot(world, "west", rng=1),
        SimulatedRobot(world, "east", rng=2),
    ]
    steps = list(run_robots(robots, 5.0))
    assert len(steps) == 50
    assert all(len(frames) == 2 for frames in steps)
    assert steps[-1][0].true_pose is not None
    assert steps[-1][0].true_pose[0] < 0 < steps[-1][1].true_pose[0]  # type: ignore[index]


def test_a_start_inside_a_wall_is_refused() -> None:
    with pytest.raises(RobotsError, match=r"within 0\.25 m of a wall"):
        SimulatedRobot(_box(), [0.1, 2.0, 0.0], rng=0)
    with pytest.raises(RobotsError, match="no start pose"):
        SimulatedRobot("hospital", "roof", rng=0)


def test_the_explorer_covers_most_of_office_loop_in_fifteen_minutes() -> None:
    spec = importlib.util.spec_from_file_location("bw", ROOT / "scripts" / "build_worlds.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    plan = module.office_loop_plan()
    samples = []
    for a, b in plan.corridors:  # points every metre along every corridor's centre line
        (xa, ya), (xb, yb) = plan.nodes[a], plan.nodes[b]
        n = round(math.hypot(xb - xa, yb - ya))
        samples += [(xa + t * (xb - xa), ya + t * (yb - ya)) for t in np.linspace(0, 1, n + 1)]
    robot = SimulatedRobot("office_loop", "west_stub", rng=5)
    for _ in robot.run(15 * 60.0):
        pass
    dist, _ = cKDTree(robot.true_trajectory[:, 1:3]).query(np.array(samples))
    assert float((dist < 1.2).mean()) > 0.85
    assert robot.contacts == 0


def test_measurement_helpers_report_what_they_ran() -> None:
    speed = measure_simulator_speed("corridor_grid", sonar="pioneer_at", seconds=2.0, seed=0)
    assert speed.steps == 20
    assert speed.simulated_seconds == pytest.approx(2.0)
    assert speed.realtime_factor > 0
    drift = measure_odometry_drift("corridor_grid", seconds=20.0, seeds=range(2))
    assert len(drift.ratios) == 2
    assert all(0 <= r < 1 for r in drift.ratios)
