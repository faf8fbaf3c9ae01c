"""The least-squares rigid fit of two point sets (Umeyama 1991); poses are schemas.geometry's."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from merging.errors import MergingError
from schemas.geometry import Pose

__all__ = ["fit_rigid_2d"]


def fit_rigid_2d(source: ArrayLike, target: ArrayLike, weights: ArrayLike | None = None) -> Pose:
    """Least-squares rigid transform taking ``source`` points onto ``target`` points.

    Minimises ``sum_i w_i |target_i - (R source_i + t)|^2`` over rotations R and
    translations t, by Umeyama (1991), "Least-squares estimation of transformation
    parameters between two point patterns", IEEE TPAMI 13(4): the cross-covariance of the
    centred point sets (eq. 38), its SVD, and the rotation ``R = U S V^T`` with ``S``
    fixing a reflection (eqs. 39-40); ``t = mu_target - R mu_source`` (eq. 41). Scale is
    fixed at 1 (robots' odometry keeps metres).

    Parameters
    ----------
    source, target : array_like of shape (n, 2)
        Corresponding points, metres; n >= 2 (n = 1 gives a pure translation only
        when combined with a known rotation, so it is refused).
    weights : array_like of shape (n,), optional
        Non-negative weights; uniform when omitted.

    Returns
    -------
    (x, y, theta)
        The transform with ``target ≈ R(theta) source + (x, y)``.
    """
    src = np.asarray(source, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(target, dtype=np.float64).reshape(-1, 2)
    if src.shape != dst.shape:
        raise MergingError(f"source {src.shape} and target {dst.shape} differ in shape")
    if src.shape[0] < 2:
        raise MergingError("a rigid fit needs at least two corresponding points")
    w = np.ones(src.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (src.shape[0],) or np.any(w < 0) or w.sum() <= 0:
        raise MergingError("weights must be non-negative, one per point, not all zero")
    w = w / w.sum()
    mu_s = w @ src
    mu_d = w @ dst
    # Cross-covariance Sigma_xy (Umeyama eq. 38), target-by-source.
    sigma = (dst - mu_d).T @ ((src - mu_s) * w[:, None])
    u, _, vt = np.linalg.svd(sigma)
    s = np.eye(2)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:  # eq. 39: avoid a reflection
        s[1, 1] = -1.0
    r = u @ s @ vt  # eq. 40
    t = mu_d - r @ mu_s  # eq. 41
    theta = math.atan2(r[1, 0], r[0, 0])
    return (float(t[0]), float(t[1]), theta)
