"""Dedeoglu et al. (1999) §2.3.1 odometry correction: a constant gyro bias is removed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robots.mapper import MapperConfig, RobotMapper
from robots.odometry_correction import CorrectorConfig, OdometryCorrector, snap_to_axes
from robots.synthetic import frames_along, ring_spec
from schemas.geometry import compose, relative

BIAS = math.radians(0.5)  # rad/s: 0.5 deg/s, 30 deg a minute when uncorrected


def _corridor_run(correct: bool) -> tuple[RobotMapper, np.ndarray]:
    spec = ring_spec(16, cone_width=math.radians(30.0), max_range=5.0)
    walls = [((-2.0, 1.0), (40.0, 1.0)), ((-2.0, -1.0), (40.0, -1.0))]
    true = np.array([[0.04 * k, 0.0, 0.0] for k in range(900)])  # 36 m in 90 s
    odom = [np.zeros(3)]
    for k in range(1, true.shape[0]):
        step = np.array(relative(true[k - 1], true[k]))
        step[2] += BIAS * 0.1  # the gyro reads a turn that is not there
        odom.append(np.array(compose(odom[-1], step)))
    mapper = RobotMapper("r", MapperConfig(correct_odometry=correct))
    for frame in frames_along(true, walls, spec, odom_poses=np.array(odom)):
        mapper.process(frame)
    return mapper, true


def test_constant_gyro_bias_is_learned_and_removed_in_a_straight_corridor() -> None:
    mapper, _ = _corridor_run(correct=True)
    # the bias estimate converges to the true bias
    assert mapper.corrector.bias == pytest.approx(BIAS, rel=0.2)
    # heading stays aligned with the corridor, and the robot stays on its centre line
    assert abs(mapper.pose[2]) < math.radians(1.5)
    assert abs(mapper.pose[1]) < 0.3
    raw, corrected, distance = mapper.truth.position_errors()
    assert distance == pytest.approx(36.0, rel=0.01)
    assert corrected < 0.02 * distance
    assert raw > 10 * corrected


def test_without_correction_the_corridor_bends_into_a_banana() -> None:
    mapper, _ = _corridor_run(correct=False)
    # 0.5 deg/s over 90 s: the heading is off by about 45 degrees
    assert abs(mapper.pose[2]) > math.radians(40)
    assert abs(mapper.pose[1]) > 5.0


def test_corrector_reference_snapping_and_compass_bound() -> None:
    corr = OdometryCorrector(CorrectorConfig(heading_gain=0.5))
    assert corr.observe_corridor(0.3, 0.0) == 0.0  # the first corridor sets the axes
    assert corr.reference == pytest.approx(0.3)
    # a corridor along the other axis, 2 degrees off: half of it corrected
    delta = corr.observe_corridor(0.3 + math.pi / 2 + math.radians(2), 1.0)
    assert delta == pytest.approx(-math.radians(1.0))
    assert corr.observe_corridor(0.3 + math.radians(40), 2.0) == 0.0  # not a building axis
    assert snap_to_axes(0.3 + math.pi - 0.05, 0.3) == pytest.approx(0.3 + math.pi - 2 * math.pi)
    # the compass never lets the heading drift further than its bound
    step = corr.observe_compass(heading=0.0, compass=math.radians(20))
    assert math.radians(15) - 1e-9 <= step <= math.radians(20)
