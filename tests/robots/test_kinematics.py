"""Unicycle kinematics (the CRS report, eqs. 12-15): straight lines, circular arcs, speed limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robots.kinematics import accelerate, unicycle_arc, unicycle_step
from schemas.geometry import compose, relative


def test_euler_step_follows_eqs_12_to_14() -> None:
    pose = unicycle_step([1.0, 2.0, 0.5], v=0.4, omega=0.2, dt=0.1)
    # x + v cos(theta) dt, y + v sin(theta) dt, theta + omega dt
    assert pose == pytest.approx([1.0 + 0.04 * math.cos(0.5), 2.0 + 0.04 * math.sin(0.5), 0.52])


def test_straight_line_at_constant_speed() -> None:
    pose = np.array([0.0, 0.0, math.radians(30.0)])
    for _ in range(100):
        pose = unicycle_arc(pose, 0.5, 0.0, 0.1)
    assert pose == pytest.approx([5.0 * math.cos(math.radians(30)), 2.5, math.radians(30)])


def test_constant_turn_traces_a_circle_of_radius_v_over_omega() -> None:
    v, omega = 0.4, 0.2  # radius 2 m
    dt = 0.5 * math.pi / omega / 100  # a quarter lap in 100 steps
    pose = np.array([0.0, 0.0, 0.0])
    centre = np.array([0.0, 2.0])  # left of the start, since omega > 0
    for _ in range(100):
        pose = unicycle_arc(pose, v, omega, dt)
        assert math.hypot(*(pose[:2] - centre)) == pytest.approx(2.0, abs=1e-9)
    # a quarter lap: at (2, 2) heading north
    assert pose == pytest.approx([2.0, 2.0, 0.5 * math.pi], abs=1e-9)


def test_euler_approaches_the_exact_arc_as_dt_shrinks() -> None:
    exact = unicycle_arc([0.0, 0.0, 0.0], 0.4, 0.5, 2.0)
    errors = []
    for n in (10, 100, 1000):
        pose = np.zeros(3)
        for _ in range(n):
            pose = unicycle_step(pose, 0.4, 0.5, 2.0 / n)
        errors.append(math.hypot(*(pose[:2] - exact[:2])))
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 1e-3


def test_headings_stay_wrapped() -> None:
    pose = unicycle_arc([0.0, 0.0, 3.1], 0.0, 1.0, 0.1)
    assert -math.pi < pose[2] <= math.pi
    assert pose[2] == pytest.approx(3.2 - 2 * math.pi)


def test_accelerate_limits_the_change_of_speed_eq_15() -> None:
    assert accelerate(0.0, 1.0, max_accel=0.5, dt=0.1) == pytest.approx(0.05)
    assert accelerate(0.4, 0.42, max_accel=0.5, dt=0.1) == pytest.approx(0.42)
    assert accelerate(0.4, -0.4, max_accel=0.5, dt=0.1) == pytest.approx(0.35)


def test_compose_and_relative_are_inverse() -> None:
    a = np.array([1.0, -2.0, 0.7])
    b = np.array([0.5, 0.3, -2.0])
    assert np.array(relative(a, compose(a, b))) == pytest.approx(b)
    assert np.array(compose([0.0, 0.0, math.pi / 2], [1.0, 0.0, 0.0])) == pytest.approx(
        [0.0, 1.0, math.pi / 2]
    )
