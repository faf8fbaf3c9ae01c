"""The Umeyama least-squares rigid fit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from merging.errors import MergingError
from merging.rigid_fit import fit_rigid_2d
from schemas.geometry import (
    rotation_matrix,
    transform_points,
)

IDENTITY = (0.0, 0.0, 0.0)

finite = st.floats(min_value=-100.0, max_value=100.0, allow_nan=False, allow_infinity=False)
angles = st.floats(min_value=-math.pi, max_value=math.pi, allow_nan=False)
poses = st.tuples(finite, finite, angles)


def _assert_pose_close(p: tuple[float, float, float], q: tuple[float, float, float]) -> None:
    assert p[0] == pytest.approx(q[0], abs=1e-9)
    assert p[1] == pytest.approx(q[1], abs=1e-9)
    assert abs(math.remainder(p[2] - q[2], 2 * math.pi)) < 1e-9


def test_fit_rigid_2d_recovers_a_known_transform() -> None:
    rng = np.random.default_rng(1)
    truth = (4.0, -2.0, math.radians(130))
    source = rng.uniform(-10, 10, size=(8, 2))
    target = transform_points(truth, source)
    _assert_pose_close(fit_rigid_2d(source, target), truth)


def test_fit_rigid_2d_from_exactly_two_points() -> None:
    truth = (-1.0, 0.5, -2.0)
    source = np.array([[0.0, 0.0], [3.0, 1.0]])
    _assert_pose_close(fit_rigid_2d(source, transform_points(truth, source)), truth)


def test_fit_rigid_2d_weights_follow_the_heavy_points() -> None:
    rng = np.random.default_rng(2)
    truth = (1.0, 2.0, 0.7)
    source = rng.uniform(-5, 5, size=(10, 2))
    target = transform_points(truth, source)
    target[:3] += [5.0, -3.0]  # three outliers
    unweighted = fit_rigid_2d(source, target)
    assert math.hypot(unweighted[0] - truth[0], unweighted[1] - truth[1]) > 0.5
    weights = np.ones(10)
    weights[:3] = 0.0
    _assert_pose_close(fit_rigid_2d(source, target, weights=weights), truth)


def test_fit_rigid_2d_never_returns_a_reflection() -> None:
    source = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    mirrored = source * [1.0, -1.0]  # no rotation maps a triangle onto its mirror image
    x, y, theta = fit_rigid_2d(source, mirrored)
    r = rotation_matrix(theta)
    assert np.linalg.det(r) == pytest.approx(1.0)
    assert np.all(np.isfinite([x, y, theta]))


def test_fit_rigid_2d_refuses_a_single_point() -> None:
    with pytest.raises(MergingError, match="at least two"):
        fit_rigid_2d([[0.0, 0.0]], [[1.0, 1.0]])


def test_fit_rigid_2d_refuses_mismatched_shapes() -> None:
    with pytest.raises(MergingError, match="differ in shape"):
        fit_rigid_2d(np.zeros((3, 2)), np.zeros((4, 2)))


@pytest.mark.parametrize("weights", [[1.0, -1.0, 1.0], [0.0, 0.0, 0.0], [1.0, 1.0]])
def test_fit_rigid_2d_refuses_bad_weights(weights: list[float]) -> None:
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    with pytest.raises(MergingError, match="weights"):
        fit_rigid_2d(pts, pts, weights=weights)


@settings(max_examples=60, deadline=None)
@given(poses, st.integers(min_value=0, max_value=2**32 - 1))
def test_fit_rigid_2d_recovers_random_transforms(
    pose: tuple[float, float, float], seed: int
) -> None:
    rng = np.random.default_rng(seed)
    source = rng.uniform(-20, 20, size=(6, 2))
    target = transform_points(pose, source)
    fitted = fit_rigid_2d(source, target)
    assert fitted[0] == pytest.approx(pose[0], abs=1e-6)
    assert fitted[1] == pytest.approx(pose[1], abs=1e-6)
    assert abs(math.remainder(fitted[2] - pose[2], 2 * math.pi)) < 1e-8
