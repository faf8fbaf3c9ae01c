"""Candidate landmark correspondences and the rotations their exits allow."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.distance import cdist

from merging.config import MergeConfig
from merging.features import MapFeatures, kind_compatibility
from schemas.geometry import wrap_angle

__all__ = [
    "Candidates",
    "RotationSeeds",
    "aligned_exit_count",
    "find_candidates",
    "layout_descriptors",
    "rotation_seeds",
]


@dataclass(frozen=True)
class Candidates:
    """Possible correspondences between the nodes of map A and map B.

    Attributes
    ----------
    a, b : ndarray of shape (p,), int64
        Node indices in A and in B.
    cost : ndarray of shape (p,)
        Layout dissimilarity, 0 (same neighbourhood) .. 1 (nothing in common).
    """

    a: NDArray[np.int64]
    b: NDArray[np.int64]
    cost: NDArray[np.float64]


@dataclass(frozen=True)
class RotationSeeds:
    """Transform hypotheses, each from one candidate correspondence and one rotation.

    A hypothesis maps B's frame into A's: ``p_A = R(theta) p_B + t`` with
    ``t = xy_A[a] - R(theta) xy_B[b]``.

    Attributes
    ----------
    a, b : ndarray of shape (h,), int64
        The correspondence that seeds each hypothesis.
    theta : ndarray of shape (h,)
        Rotation, radians.
    """

    a: NDArray[np.int64]
    b: NDArray[np.int64]
    theta: NDArray[np.float64]

    @property
    def size(self) -> int:
        """Number of hypotheses."""
        return int(self.a.shape[0])


def layout_descriptors(
    features: MapFeatures, radius: float, bin_width: float = 1.0
) -> NDArray[np.float64]:
    """Rotation-invariant description of each node's neighbourhood.

    A soft histogram of the distances to every other node within ``radius`` (linear
    interpolation between 1 m bins), like a one-dimensional shape context: it survives
    an unknown rotation and degrades gracefully with missed and false landmarks.

    Parameters
    ----------
    features : MapFeatures
    radius : float
        Metres.
    bin_width : float
        Metres per bin (``CandidateConfig.histogram_bin``).

    Returns
    -------
    ndarray of shape (n, ceil(radius) + 1)
    """
    bins = int(np.ceil(radius / bin_width)) + 1
    hist = np.zeros((features.size, bins))
    if features.tree is None or features.size < 2:
        return hist
    pairs = features.tree.query_pairs(radius, output_type="ndarray")
    if pairs.size == 0:
        return hist
    d = np.linalg.norm(features.xy[pairs[:, 0]] - features.xy[pairs[:, 1]], axis=1) / bin_width
    lo = np.floor(d).astype(np.int64)
    frac = d - lo
    hi = np.minimum(lo + 1, bins - 1)
    for col in (0, 1):
        node = pairs[:, col]
        np.add.at(hist, (node, lo), 1.0 - frac)
        np.add.at(hist, (node, hi), frac)
    return hist


def find_candidates(
    fa: MapFeatures,
    fb: MapFeatures,
    config: MergeConfig,
    hist_a: NDArray[np.float64] | None = None,
    hist_b: NDArray[np.float64] | None = None,
    *,
    both_ways: bool = True,
) -> Candidates:
    """Rank possible partners by kind, exit count and layout; keep the best few per node.

    Parameters
    ----------
    fa, fb : MapFeatures
    config : MergeConfig
        ``candidates_per_node`` and ``neighbour_radius`` are used.
    hist_a, hist_b : ndarray, optional
        Precomputed :func:`layout_descriptors`.
    both_ways : bool
        Keep the best partners of A's nodes as well as of B's; with False only B's
        nodes get partners (enough when B is a small pattern searched for in A).

    Returns
    -------
    Candidates
        Each pair at most once; kept when it is among the ``candidates_per_node`` best
        for its A node or for its B node.
    """
    if fa.size == 0 or fb.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return Candidates(empty, empty, np.zeros(0))
    cc = config.candidates
    ha = layout_descriptors(fa, cc.neighbour_radius, cc.histogram_bin) if hist_a is None else hist_a
    hb = layout_descriptors(fb, cc.neighbour_radius, cc.histogram_bin) if hist_b is None else hist_b
    # Normalised L1 distance between histograms, 0..1 (vectorised over all pairs).
    total = ha.sum(axis=1)[:, None] + hb.sum(axis=1)[None, :]
    l1 = cdist(ha, hb, metric="cityblock")
    cost = np.where(total > 0, l1 / np.maximum(total, 1e-12), 1.0)
    allowed = kind_compatibility(fa.kinds[:, None], fb.kinds[None, :]) >= cc.min_kind_weight
    ca, cb = fa.exit_count[:, None], fb.exit_count[None, :]
    allowed &= (ca == 0) | (cb == 0) | (np.abs(ca - cb) <= 1)
    cost = np.where(allowed, cost, np.inf)
    keep = np.zeros(cost.shape, dtype=bool)
    k = cc.candidates_per_node
    for axis in (0, 1) if both_ways else (0,):
        kk = min(k, cost.shape[axis])
        best = np.argpartition(cost, kk - 1, axis=axis).take(np.arange(kk), axis=axis)
        if axis == 0:
            keep[best, np.arange(cost.shape[1])[None, :]] = True
        else:
            keep[np.arange(cost.shape[0])[:, None], best] = True
    keep &= np.isfinite(cost)
    a, b = np.nonzero(keep)
    return Candidates(a.astype(np.int64), b.astype(np.int64), cost[a, b])


def aligned_exit_count(
    exits_a: NDArray[np.float64],
    exits_b: NDArray[np.float64],
    theta: NDArray[np.float64],
    tolerance: float,
) -> NDArray[np.int64]:
    """How many of B's exits, rotated by ``theta``, lie within ``tolerance`` of an A exit.

    Parameters
    ----------
    exits_a, exits_b : ndarray of shape (p, s)
        Exit headings, radians; NaN in unused slots.
    theta : ndarray of shape (p,)
        Rotation from B's frame to A's, radians.
    tolerance : float
        Radians.

    Returns
    -------
    ndarray of shape (p,), int64
    """
    rotated = exits_b + theta[:, None]
    # |wrap(a - b)| <= tol  <=>  cos(a - b) >= cos(tol); NaN slots compare False.
    with np.errstate(invalid="ignore"):
        close = np.cos(rotated[:, :, None] - exits_a[:, None, :]) >= math.cos(tolerance)
    return np.asarray(close.any(axis=2).sum(axis=1), dtype=np.int64)


def rotation_seeds(
    fa: MapFeatures, fb: MapFeatures, candidates: Candidates, config: MergeConfig
) -> RotationSeeds:
    """Turn candidate correspondences into transform hypotheses.

    With exits on both nodes, every rotation that lays all of the smaller exit set onto
    the other is a hypothesis (one for a corner or T, up to four for an X). With both
    maps compass-referenced only rotations within ``compass_tolerance`` of zero are kept,
    and a node without exits gives the rotation zero. Between odometry maps a node
    without exits borrows rotations from its nearest neighbours: the bearing to a
    neighbour in A minus the bearing to a neighbour in B at a similar distance.

    Returns
    -------
    RotationSeeds
    """
    compass = fa.compass and fb.compass
    tol = config.candidates.exit_tolerance
    ca, cb = candidates.a, candidates.b
    ea, eb = fa.exits[ca], fb.exits[cb]
    both = (fa.exit_count[ca] > 0) & (fb.exit_count[cb] > 0)

    seeds_a: list[NDArray[np.int64]] = []
    seeds_b: list[NDArray[np.int64]] = []
    seeds_t: list[NDArray[np.float64]] = []

    # Exit-aligned rotations: anchor A's first exit on each of B's exits in turn.
    if both.any():
        pa, pb = ca[both], cb[both]
        xa, xb = ea[both], eb[both]
        need = np.minimum(fa.exit_count[pa], fb.exit_count[pb])
        for slot in range(xb.shape[1]):
            theta = wrap_angle(xa[:, 0] - xb[:, slot])
            valid = ~np.isnan(theta)
            theta = np.nan_to_num(theta)
            valid &= aligned_exit_count(xa, xb, theta, tol) >= need
            if compass:
                valid &= np.abs(theta) <= config.candidates.compass_tolerance
            seeds_a.append(pa[valid])
            seeds_b.append(pb[valid])
            seeds_t.append(theta[valid])

    rest = ~both
    if rest.any():
        pa, pb = ca[rest], cb[rest]
        if compass:
            seeds_a.append(pa)
            seeds_b.append(pb)
            seeds_t.append(np.zeros(pa.shape[0]))
        else:
            na, nb, nt = _neighbour_bearing_rotations(fa, fb, pa, pb)
            seeds_a.append(na)
            seeds_b.append(nb)
            seeds_t.append(nt)

    if not seeds_a:
        empty = np.zeros(0, dtype=np.int64)
        return RotationSeeds(empty, empty, np.zeros(0))
    return RotationSeeds(np.concatenate(seeds_a), np.concatenate(seeds_b), np.concatenate(seeds_t))


def _neighbour_bearing_rotations(
    fa: MapFeatures,
    fb: MapFeatures,
    pa: NDArray[np.int64],
    pb: NDArray[np.int64],
    neighbours: int = 3,
    length_tolerance: float = 1.0,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Rotations from pairs of neighbours at similar distances (nodes without exits)."""
    empty = np.zeros(0, dtype=np.int64)
    if fa.tree is None or fb.tree is None or fa.size < 2 or fb.size < 2:
        return empty, empty, np.zeros(0)
    k = min(neighbours + 1, fa.size, fb.size)
    _, ia = fa.tree.query(fa.xy[pa], k=k)
    _, ib = fb.tree.query(fb.xy[pb], k=k)
    ia, ib = np.atleast_2d(ia)[:, 1:], np.atleast_2d(ib)[:, 1:]
    va = fa.xy[ia] - fa.xy[pa][:, None, :]  # (p, k-1, 2)
    vb = fb.xy[ib] - fb.xy[pb][:, None, :]
    da, db = np.linalg.norm(va, axis=2), np.linalg.norm(vb, axis=2)
    ba, bb = np.arctan2(va[..., 1], va[..., 0]), np.arctan2(vb[..., 1], vb[..., 0])
    close = np.abs(da[:, :, None] - db[:, None, :]) <= length_tolerance  # (p, k-1, k-1)
    p_idx, ka, kb = np.nonzero(close)
    theta = wrap_angle(ba[p_idx, ka] - bb[p_idx, kb])
    return pa[p_idx], pb[p_idx], theta
