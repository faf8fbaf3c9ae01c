"""The sparse Levenberg-Marquardt solver reaches SciPy's soft-L1 optimum."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.optimize import least_squares

from merging.robust_least_squares import _square_root_soft_l1, soft_l1_least_squares


def _circle_problem(
    rng: np.random.Generator, outliers: int
) -> tuple[object, object, NDArray[np.float64]]:
    """Fit a circle's centre and radius to noisy points, some of them gross outliers."""
    angle = rng.uniform(0.0, 2.0 * np.pi, 200)
    points = np.column_stack([3.0 + 2.0 * np.cos(angle), -1.0 + 2.0 * np.sin(angle)])
    points += rng.normal(0.0, 0.02, points.shape)
    points[:outliers] += rng.uniform(-4.0, 4.0, (outliers, 2))

    def residuals(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(np.hypot(*(points - x[:2]).T) - x[2], dtype=np.float64)

    def jacobian(x: NDArray[np.float64]) -> NDArray[np.float64]:
        d = points - x[:2]
        r = np.hypot(*d.T)[:, None]
        return np.column_stack([-d / r, -np.ones(len(points))])

    return residuals, jacobian, points


@pytest.mark.parametrize("outliers", [0, 30])
def test_it_reaches_the_optimum_scipy_finds(outliers: int) -> None:
    residuals, jacobian, _ = _circle_problem(np.random.default_rng(outliers), outliers)
    x0 = np.array([2.0, 0.0, 1.0])
    ref = least_squares(
        residuals, x0, jac=jacobian, loss="soft_l1", f_scale=0.1, xtol=1e-12, ftol=1e-12
    )
    x, iterations = soft_l1_least_squares(
        residuals,  # type: ignore[arg-type]
        lambda z: sp.csr_matrix(jacobian(z)),  # type: ignore[operator]
        x0,
        f_scale=0.1,
    )
    assert np.allclose(x, ref.x, atol=1e-6), (x, ref.x)
    assert iterations < 200
    # and the robust fit ignores the outliers: the true circle within noise
    assert np.allclose(x, [3.0, -1.0, 2.0], atol=0.02)


def test_the_square_rooted_residuals_give_scipys_soft_l1_cost() -> None:
    r = np.array([-3.0, -0.4, -1e-12, 0.0, 1e-9, 0.2, 5.0])
    f = 0.5
    s, ds = _square_root_soft_l1(r, f)
    rho = 2.0 * (np.sqrt(1.0 + (r / f) ** 2) - 1.0)  # scipy's soft_l1 of z = (r / f)^2
    assert np.allclose(0.5 * s**2, 0.5 * f * f * rho)
    assert np.all(np.sign(s) == np.sign(r))
    # the derivative, against finite differences, and its limit 1 at r = 0
    h = 1e-7
    numeric = (_square_root_soft_l1(r + h, f)[0] - _square_root_soft_l1(r - h, f)[0]) / (2 * h)
    assert np.allclose(ds, numeric, atol=1e-5)
    assert ds[3] == 1.0
    assert s[2] == -1e-12  # no cancellation for tiny residuals


def test_a_start_at_the_optimum_or_a_zero_jacobian_returns_at_once() -> None:
    # already at the optimum (zero residuals): the zero step is taken and it stops
    x, iterations = soft_l1_least_squares(
        lambda z: z - 1.0, lambda z: sp.identity(2, format="csr"), np.ones(2), f_scale=1.0
    )
    assert np.array_equal(x, np.ones(2))
    assert iterations == 1
    # a Jacobian of zeros (a singular normal matrix): the damping keeps it solvable
    x, iterations = soft_l1_least_squares(
        lambda z: z - 1.0, lambda z: sp.csr_matrix((2, 2)), np.zeros(2), f_scale=1.0
    )
    assert np.array_equal(x, np.zeros(2))
    assert iterations == 1


def test_it_stops_at_the_damping_bound_when_no_step_lowers_the_cost() -> None:
    # a Jacobian of the wrong sign: every step goes uphill, so the damping grows until
    # the bound and the start comes back unchanged (no endless loop)
    x, iterations = soft_l1_least_squares(
        lambda z: z - 1.0, lambda z: -sp.identity(2, format="csr"), np.zeros(2), f_scale=1.0
    )
    assert np.array_equal(x, np.zeros(2))
    assert iterations == 1


def test_a_factorisation_that_fails_raises_the_damping_and_tries_again(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import merging.robust_least_squares as module

    calls = {"n": 0}
    real = module.cho_factor

    def failing_twice(matrix: NDArray[np.float64]) -> object:
        calls["n"] += 1
        if calls["n"] <= 2:
            raise np.linalg.LinAlgError("not positive definite")
        return real(matrix)

    monkeypatch.setattr(module, "cho_factor", failing_twice)
    x, _ = soft_l1_least_squares(
        lambda z: z - 1.0, lambda z: sp.identity(2, format="csr"), np.zeros(2), f_scale=1.0
    )
    assert calls["n"] > 2
    np.testing.assert_allclose(x, np.ones(2), atol=1e-6)
