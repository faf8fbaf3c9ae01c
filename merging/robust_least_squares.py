"""Robust nonlinear least squares on the normal equations, for sparse Jacobians.

The joint refinement of a group's poses (:mod:`merging.anchoring`) has thousands of
anchor residuals, each depending on two poses, and a few hundred pose variables. SciPy's
``least_squares`` with exact trust-region steps takes an SVD of the dense Jacobian at
every iteration (cost growing with residuals x variables^2: about 0.6 s per solve for a
50-robot group), and its sparse ``lsmr`` steps stop short of the optimum. Here the
Jacobian stays sparse and each step solves the small dense normal equations.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.linalg import LinAlgError, cho_factor, cho_solve

__all__ = ["soft_l1_least_squares"]

Vector = NDArray[np.float64]


def _square_root_soft_l1(r: Vector, f_scale: float) -> tuple[Vector, Vector]:
    """Robust residuals ``s`` with ``s^2 = 2 f^2 (sqrt(1 + (r / f)^2) - 1)``, and ``ds/dr``.

    ``sum(s^2) / 2`` is the soft-L1 cost SciPy's ``least_squares(loss="soft_l1",
    f_scale=f)`` minimises, so ordinary Gauss-Newton steps on ``s`` minimise it too (the
    square-rooted robust cost of robustified least squares; Triggs et al. 2000, "Bundle
    adjustment: a modern synthesis"). With ``q = sqrt(1 + (r / f)^2)``, ``q - 1 = (r /
    f)^2 / (q + 1)``, so ``s = r sqrt(2 / (1 + q))`` without cancellation for small ``r``,
    and ``ds/dr = r / (s q) = sqrt((1 + q) / 2) / q`` (1 at ``r = 0``).
    """
    q = np.sqrt(1.0 + (r / f_scale) ** 2)
    shrink = np.sqrt(2.0 / (1.0 + q))
    return r * shrink, 1.0 / (shrink * q)


def soft_l1_least_squares(
    residuals: Callable[[Vector], Vector],
    jacobian: Callable[[Vector], sp.csr_matrix],
    x0: Vector,
    f_scale: float,
    *,
    rtol: float = 1e-14,
    xtol: float = 1e-10,
    max_iterations: int = 200,
    damping: float = 0.1,
) -> tuple[Vector, int]:
    """Minimise ``sum f^2 (sqrt(1 + (r_i(x) / f)^2) - 1)`` by Levenberg-Marquardt.

    Each iteration solves ``(J'J + lambda diag(J'J)) dx = -J's`` for the square-rooted
    robust residuals ``s`` (:func:`_square_root_soft_l1`; Marquardt 1963's scaling of the
    damping), with a Cholesky factorisation of the ``n x n`` normal matrix built from the
    sparse Jacobian; a step that does not lower the cost is retried with ten times the
    damping.

    Parameters
    ----------
    residuals : callable, x of shape (n,) -> r of shape (m,)
    jacobian : callable, x -> sparse matrix of shape (m, n)
        ``dr/dx``.
    x0 : ndarray of shape (n,)
    f_scale : float
        Residual size where the loss turns from quadratic to linear (units of ``r``).
    rtol : float
        Stop when a step lowers the cost by less than this share of it.
    xtol : float
        Stop when a step is shorter than ``xtol (1 + |x|)``.
    max_iterations : int
    damping : float
        The first ``lambda``. A cautious start keeps the first steps short, as a trust
        region would: on a 50-robot group with one bad match (soft-L1 cost 1770 at the
        chained poses) 1e-6 and 1e-3 ran into another minimum (cost 387, robots 11 m
        away), 1e-2 to 1 found SciPy's (360.6, within 5 micrometres).

    Returns
    -------
    x : ndarray of shape (n,)
    iterations : int
    """
    x = np.asarray(x0, dtype=np.float64).copy()
    s, ds = _square_root_soft_l1(residuals(x), f_scale)
    cost = 0.5 * float(s @ s)
    for iteration in range(1, max_iterations + 1):
        jac = sp.diags(ds) @ jacobian(x)
        normal = (jac.T @ jac).toarray()
        gradient = jac.T @ s
        scale = np.maximum(np.diag(normal), 1e-12)
        while True:
            if damping > 1e10:  # no descent left: x is the optimum to machine precision
                return x, iteration
            try:
                factor = cho_factor(normal + damping * np.diag(scale))
            except LinAlgError:
                damping *= 10.0
                continue
            step = -cho_solve(factor, gradient)
            trial = x + step
            s_new, ds_new = _square_root_soft_l1(residuals(trial), f_scale)
            cost_new = 0.5 * float(s_new @ s_new)
            if cost_new <= cost:
                damping = max(damping / 10.0, 1e-15)
                break
            damping *= 10.0
        converged = (cost - cost_new) <= rtol * cost or float(np.linalg.norm(step)) <= xtol * (
            1.0 + float(np.linalg.norm(x))
        )
        x, s, ds, cost = trial, s_new, ds_new, cost_new
        if converged:
            return x, iteration
    return x, max_iterations
