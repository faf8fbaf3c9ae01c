"""Rigid transforms fitted locally, for maps that odometry drift has bent.

A robot's map is not rigid: heading drift turns each part of it a little against the
next, so one rigid transform that fits the matched landmarks near the centre of an
overlap misplaces the far ones by metres. Here every query point gets its own rigid
transform, the least-squares fit of the matched landmarks weighted by their nearness to
it: the rigid case of moving least squares (Schaefer, McPhail and Warren 2006, "Image
deformation using moving least squares", ACM TOG 25(3), section 2.3), whose rotation in
2-D has Umeyama's (1991) closed form. A small floor under the weights makes the fit tend
to the one global rigid transform far from every match.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import sparse
from scipy.spatial import cKDTree

from merging.errors import MergingError

__all__ = ["LocalTransforms", "local_rigid_transforms"]


class LocalTransforms:
    """One rigid transform per query point, B into A.

    Attributes
    ----------
    theta : ndarray of shape (m,)
        Rotation, radians.
    t : ndarray of shape (m, 2)
        Translation, metres: ``p_A = R(theta) p_B + t``.
    """

    __slots__ = ("t", "theta")

    def __init__(self, theta: NDArray[np.float64], t: NDArray[np.float64]) -> None:
        self.theta = theta
        self.t = t

    def apply(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Move each query point (shape (m, 2), B frame) by its own transform into A's frame."""
        c, s = np.cos(self.theta), np.sin(self.theta)
        x, y = points[:, 0], points[:, 1]
        return np.column_stack([c * x - s * y + self.t[:, 0], s * x + c * y + self.t[:, 1]])


# Beyond this many length scales the kernel (exp(-4.5) = 0.011) is below any useful floor
# and is left out, so that only nearby matches are visited (a k-d tree query).
_CUTOFF = 3.0


def local_rigid_transforms(
    query: NDArray[np.float64],
    source: NDArray[np.float64],
    target: NDArray[np.float64],
    weights: NDArray[np.float64],
    length: float,
    floor: float,
    exclude: NDArray[np.int64] | None = None,
    query_tree: cKDTree | None = None,
) -> LocalTransforms:
    """Moving-least-squares rigid transforms at each query point.

    At query point ``v`` the weight of match ``i`` is
    ``w_i (exp(-|s_i - v|^2 / (2 L^2)) + floor)`` (the kernel cut off beyond 3 L) and the
    transform minimises ``sum_i weight_i |target_i - (R s_i + t)|^2`` (Schaefer et al.
    2006, eq. 1, with a Gaussian weight instead of the inverse power so that a distant
    match still counts a little); about the weighted centroids the rotation is
    ``atan2(sum weight (s x t), sum weight (s . t))`` (Umeyama 1991, eqs. 38-40 in 2-D)
    and ``t = mu_t - R mu_s``. The floor's share is the same sums over every match,
    computed once.

    Parameters
    ----------
    query : ndarray of shape (m, 2)
        Points of map B, metres.
    source, target : ndarray of shape (k, 2)
        The matched landmarks in B's and A's frames, k >= 2.
    weights : ndarray of shape (k,)
        Positive weight of each match (its kind weight).
    length : float
        The kernel's length scale L, metres: how far a map stays rigid.
    floor : float
        Weight every match keeps at any distance, relative to the kernel's peak, > 0: far
        from all matches the fit tends to the one global rigid fit.
    exclude : ndarray of shape (m,), int, optional
        For each query point, a match left out of its fit (its own, to test a match
        rather than fit it to itself), or -1. At least two matches must remain.
    query_tree : scipy.spatial.cKDTree, optional
        A k-d tree of ``query`` already built (a map's own), to save building it again.

    Returns
    -------
    LocalTransforms
    """
    if not floor > 0.0 or not length > 0.0:
        raise MergingError(
            f"local fits need a length and a floor above 0 (got {length!r} m, {floor!r}): "
            "without the floor a point far from every match would have no fit"
        )
    m = query.shape[0]
    sx, sy, tx, ty = source[:, 0], source[:, 1], target[:, 0], target[:, 1]
    # Per match: 1, s, t, s.t, s x t; every fit is made of weighted sums of these.
    terms = np.column_stack(
        [np.ones(len(sx)), sx, sy, tx, ty, sx * tx + sy * ty, sx * ty - sy * tx]
    )
    sums = np.tile(floor * (weights @ terms), (m, 1))  # (m, 7): the floor's share
    tree = query_tree if query_tree is not None else cKDTree(query)
    pairs = tree.sparse_distance_matrix(cKDTree(source), _CUTOFF * length, output_type="ndarray")
    i, j = pairs["i"], pairs["j"]
    kernel = weights[j] * np.exp(-(pairs["v"] ** 2) / (2.0 * length * length))
    if exclude is not None:
        kernel[exclude[i] == j] = 0.0
        rows = np.nonzero(exclude >= 0)[0]
        sums[rows] -= floor * weights[exclude[rows], None] * terms[exclude[rows]]
    sums += sparse.coo_matrix((kernel, (i, j)), shape=(m, len(sx))) @ terms
    sw = np.maximum(sums[:, 0], 1e-300)
    mu_s = sums[:, 1:3] / sw[:, None]
    mu_t = sums[:, 3:5] / sw[:, None]
    dot = sums[:, 5] - sw * (mu_s[:, 0] * mu_t[:, 0] + mu_s[:, 1] * mu_t[:, 1])
    cross = sums[:, 6] - sw * (mu_s[:, 0] * mu_t[:, 1] - mu_s[:, 1] * mu_t[:, 0])
    theta = np.arctan2(cross, dot)
    c, s = np.cos(theta), np.sin(theta)
    t = np.column_stack(
        [
            mu_t[:, 0] - (c * mu_s[:, 0] - s * mu_s[:, 1]),
            mu_t[:, 1] - (s * mu_s[:, 0] + c * mu_s[:, 1]),
        ]
    )
    return LocalTransforms(theta, t)
