"""Local rigid fits (moving least squares) for maps bent by drift."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from merging.errors import MergingError
from merging.local_fit import local_rigid_transforms
from merging.rigid_fit import fit_rigid_2d
from schemas.geometry import transform_points


def _bent(points: NDArray[np.float64], rate: float) -> NDArray[np.float64]:
    """Bend the x axis into an arc turning ``rate`` radians per metre (lengths kept along it)."""
    radius = 1.0 / rate
    angle = points[:, 0] * rate
    r = radius - points[:, 1]
    return np.column_stack([r * np.sin(angle), radius - r * np.cos(angle)])


def test_a_rigid_pair_gives_the_same_transform_everywhere() -> None:
    rng = np.random.default_rng(3)
    source = rng.uniform(-30.0, 30.0, (40, 2))
    pose = (4.0, -2.5, math.radians(37.0))
    target = transform_points(pose, source)
    query = rng.uniform(-40.0, 40.0, (25, 2))
    local = local_rigid_transforms(query, source, target, np.ones(40), 10.0, 0.02)
    np.testing.assert_allclose(local.theta, pose[2], atol=1e-9)
    np.testing.assert_allclose(local.t, np.tile(pose[:2], (25, 1)), atol=1e-8)


def test_each_fit_is_the_weighted_umeyama_fit_of_its_neighbourhood() -> None:
    rng = np.random.default_rng(5)
    source = rng.uniform(0.0, 50.0, (30, 2))
    target = _bent(source, math.radians(0.6)) + rng.normal(0.0, 0.2, source.shape)
    weights = rng.uniform(0.5, 1.0, 30)
    query = np.vstack([source[:5], rng.uniform(0.0, 50.0, (5, 2))])
    exclude = np.array([0, 1, 2, 3, 4, -1, -1, -1, -1, -1])
    length, floor = 8.0, 0.05
    local = local_rigid_transforms(query, source, target, weights, length, floor, exclude)
    for row, point in enumerate(query):
        d = np.linalg.norm(source - point, axis=1)
        kernel = np.where(d <= 3.0 * length, np.exp(-(d**2) / (2.0 * length**2)), 0.0)
        w = weights * (kernel + floor)
        if exclude[row] >= 0:
            w[exclude[row]] = 0.0
        x, y, theta = fit_rigid_2d(source, target, weights=w)
        assert math.isclose(local.theta[row], theta, abs_tol=1e-9)
        np.testing.assert_allclose(local.t[row], (x, y), atol=1e-7)


def test_local_fits_follow_a_bent_map_that_one_rigid_fit_cannot() -> None:
    x = np.linspace(0.0, 60.0, 31)
    source = np.column_stack([x, np.zeros_like(x)])
    source = np.vstack([source, source + np.array([0.0, 6.0])])  # two parallel corridors
    target = _bent(source, math.radians(0.4))  # 24 degrees from one end to the other
    rigid = transform_points(fit_rigid_2d(source, target), source)
    own = np.arange(len(source))
    local = local_rigid_transforms(source, source, target, np.ones(len(source)), 8.0, 0.02, own)
    rigid_error = np.linalg.norm(rigid - target, axis=1)
    local_error = np.linalg.norm(local.apply(source) - target, axis=1)
    # Each point placed by its neighbours alone (itself left out): off by the arc's
    # sagitta over the kernel, kappa L^2 / 2 = 0.22 m, more at the ends (one-sided fits).
    assert rigid_error.max() > 2.0
    assert np.median(rigid_error) > 0.8
    assert local_error.max() < 0.5 * rigid_error.max()
    assert np.median(local_error) < 0.4


def test_a_floor_or_length_of_zero_is_refused_with_a_reason() -> None:
    points = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    with pytest.raises(MergingError, match="floor above 0"):
        local_rigid_transforms(points, points, points, np.ones(3), 10.0, 0.0)
    with pytest.raises(MergingError, match="length and a floor"):
        local_rigid_transforms(points, points, points, np.ones(3), 0.0, 0.02)
