"""The one planar geometry: angles, composition, inversion, arrays of poses, pose errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas import Pose2D
from schemas.geometry import (
    IDENTITY,
    angle_diff,
    circular_mean,
    compose,
    compose_many,
    invert,
    normalize_angle,
    pose_error,
    relative,
    relative_many,
    rotation_matrix,
    transform_points,
    wrap_angle,
)

finite = st.floats(min_value=-100.0, max_value=100.0, allow_nan=False, allow_infinity=False)
angles = st.floats(min_value=-math.pi, max_value=math.pi, allow_nan=False)
poses = st.tuples(finite, finite, angles)


def _close(p: tuple[float, float, float], q: tuple[float, float, float]) -> bool:
    return math.hypot(p[0] - q[0], p[1] - q[1]) < 1e-9 and abs(angle_diff(p[2], q[2])) < 1e-9


def test_wrap_angle_maps_into_the_half_open_interval_minus_pi_to_pi() -> None:
    raw = np.linspace(-20.0, 20.0, 401)
    wrapped = wrap_angle(raw)
    assert np.all(wrapped > -math.pi)
    assert np.all(wrapped <= math.pi)
    assert np.allclose(np.cos(wrapped), np.cos(raw))
    assert np.allclose(np.sin(wrapped), np.sin(raw))


def test_wrap_angle_sends_minus_pi_to_plus_pi_and_keeps_plus_pi() -> None:
    assert float(wrap_angle(-math.pi)) == pytest.approx(math.pi)
    assert float(wrap_angle(math.pi)) == pytest.approx(math.pi)
    assert normalize_angle(-math.pi) == pytest.approx(math.pi)
    assert normalize_angle(math.pi) == pytest.approx(math.pi)


@given(st.floats(min_value=-1e4, max_value=1e4, allow_nan=False))
def test_the_scalar_and_array_wrappers_agree(angle: float) -> None:
    assert normalize_angle(angle) == pytest.approx(float(wrap_angle(angle)), abs=1e-9)


def test_angle_diff_takes_the_short_way_round() -> None:
    assert float(angle_diff(math.radians(179), math.radians(-179))) == pytest.approx(
        math.radians(-2)
    )


def test_circular_mean_averages_across_the_seam() -> None:
    assert abs(circular_mean([math.pi - 0.1, -math.pi + 0.1])) == pytest.approx(math.pi)
    assert circular_mean([]) == 0.0
    assert circular_mean([0.0, math.pi / 2], weights=[1.0, 0.0]) == pytest.approx(0.0)


def test_rotation_matrix_turns_x_into_y_counter_clockwise() -> None:
    assert np.allclose(rotation_matrix(math.pi / 2) @ [1.0, 0.0], [0.0, 1.0])


def test_transform_points_rotates_then_translates() -> None:
    moved = transform_points((1.0, 2.0, math.pi / 2), [[1.0, 0.0], [0.0, 1.0]])
    assert np.allclose(moved, [[1.0, 3.0], [0.0, 2.0]])


def test_compose_applies_the_right_transform_first() -> None:
    a, b = (1.0, 0.0, math.pi / 2), (2.0, 0.0, 0.0)
    point = [[0.5, 0.25]]
    assert np.allclose(
        transform_points(compose(a, b), point), transform_points(a, transform_points(b, point))
    )


@settings(max_examples=60)
@given(poses, poses)
def test_relative_is_the_inverse_of_compose(
    a: tuple[float, float, float], b: tuple[float, float, float]
) -> None:
    assert _close(compose(a, relative(a, b)), b)
    assert _close(compose(invert(a), a), IDENTITY)


def test_compose_many_and_relative_many_match_the_scalar_forms() -> None:
    rng = np.random.default_rng(3)
    base = (1.5, -2.0, 2.5)
    many = np.column_stack([rng.normal(size=(20, 2)) * 10, rng.uniform(-math.pi, math.pi, 20)])
    composed = compose_many(base, many)
    related = relative_many(base, many)
    for row, c, r in zip(many, composed, related, strict=True):
        pose = (float(row[0]), float(row[1]), float(row[2]))
        assert _close(tuple(c), compose(base, pose))  # type: ignore[arg-type]
        assert _close(tuple(r), relative(base, pose))  # type: ignore[arg-type]
    assert np.all(np.abs(composed[:, 2]) <= math.pi)


def test_pose_error_is_metres_and_radians_the_short_way() -> None:
    shift, turn = pose_error((3.0, 4.0, math.radians(179)), (0.0, 0.0, math.radians(-179)))
    assert shift == pytest.approx(5.0)
    assert turn == pytest.approx(math.radians(2))


def test_pose2d_converts_to_and_from_a_pose() -> None:
    wire = Pose2D.of((1.0, -2.0, 7.0))
    assert wire.theta == pytest.approx(normalize_angle(7.0))
    assert wire.as_pose() == (1.0, -2.0, wire.theta)
