"""Scoring transform hypotheses: local layout support, then whole-map inliers and refinement."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from merging.candidates import RotationSeeds, aligned_exit_count
from merging.config import MergeConfig
from merging.features import COVERAGE_RADIUS, KIND_CODES, MapFeatures, kind_compatibility
from merging.local_fit import LocalTransforms, local_rigid_transforms
from merging.rigid_fit import fit_rigid_2d
from schemas.geometry import Pose, invert, transform_points

__all__ = [
    "Alignment",
    "evidence",
    "local_support",
    "pose_distance",
    "seed_transforms",
    "verify",
]

_N_KINDS = len(KIND_CODES)


@dataclass(frozen=True)
class Alignment:
    """A verified transform from map B's frame into map A's, with its inliers.

    Attributes
    ----------
    pose : (x, y, theta)
        ``p_A = R(theta) p_B + (x, y)``.
    a, b : ndarray of shape (k,), int64
        Inlier correspondences: node ``a[i]`` of A is node ``b[i]`` of B.
    weights : ndarray of shape (k,)
        Kind-compatibility weight of each inlier (1 for the same kind).
    residuals : ndarray of shape (k,)
        Distance between the two after alignment, metres.
    shared_links : int
        Links present between matched nodes in both maps (topological agreement).
    evidence : float
        Log-likelihood ratio of "this transform is right" against "the maps are
        unrelated", nats; see :func:`evidence`.
    """

    pose: Pose
    a: NDArray[np.int64]
    b: NDArray[np.int64]
    weights: NDArray[np.float64]
    residuals: NDArray[np.float64]
    shared_links: int
    evidence: float = 0.0

    @property
    def count(self) -> int:
        """Number of inlier correspondences."""
        return int(self.a.shape[0])

    def anchor_count(self, min_weight: float) -> int:
        """Inliers whose kind weight is at least ``min_weight``: the ones that count as anchors.

        ``DecisionConfig.anchor_kind_weight`` (0.8) counts same-kind pairs and door/opening.
        """
        return int(np.sum(self.weights >= min_weight))

    @property
    def ranking(self) -> tuple[float, int, float]:
        """Sort key, best first: most evidence, then most inliers, then least residual."""
        return (-self.evidence, -self.count, float(self.residuals.sum()))


def seed_transforms(fa: MapFeatures, fb: MapFeatures, seeds: RotationSeeds) -> NDArray[np.float64]:
    """The full transform of every hypothesis.

    Returns
    -------
    ndarray of shape (h, 3)
        (x, y, theta) per hypothesis, with ``t = xy_A[a] - R(theta) xy_B[b]``.
    """
    c, s = np.cos(seeds.theta), np.sin(seeds.theta)
    pb = fb.xy[seeds.b]
    tx = fa.xy[seeds.a, 0] - (c * pb[:, 0] - s * pb[:, 1])
    ty = fa.xy[seeds.a, 1] - (s * pb[:, 0] + c * pb[:, 1])
    return np.column_stack([tx, ty, seeds.theta])


def _sigma(config: MergeConfig, distance_from_centre: NDArray[np.float64]) -> NDArray[np.float64]:
    """Expected misalignment of a true match, growing with distance (odometry drift)."""
    vc = config.verification
    return vc.match_sigma + vc.sigma_rate * distance_from_centre


def _radius(config: MergeConfig, distance_from_centre: NDArray[np.float64]) -> NDArray[np.float64]:
    """Match radius that grows with distance from the matched area (odometry drift)."""
    vc = config.verification
    return np.minimum(vc.max_match_radius, vc.match_radius + vc.drift_rate * distance_from_centre)


def local_support(
    fa: MapFeatures,
    fb: MapFeatures,
    seeds: RotationSeeds,
    transforms: NDArray[np.float64],
    config: MergeConfig,
) -> NDArray[np.float64]:
    """How many of the seed's nearest neighbours in B land on a compatible node of A.

    Checks the ``local_neighbours`` nearest neighbours (8) within ``neighbour_radius``
    of each seed, all hypotheses
    in one vectorised k-d tree query. One-to-one assignment is not enforced here; the
    whole-map verification does that.

    Returns
    -------
    ndarray of shape (h,)
        Seed weight plus matching neighbours.
    """
    h = seeds.size
    if h == 0 or fa.tree is None or fb.tree is None:
        return np.zeros(h)
    seed_w = kind_compatibility(fa.kinds[seeds.a], fb.kinds[seeds.b])
    if fb.size < 2:
        return np.asarray(seed_w, dtype=np.float64)
    vc = config.verification
    k = min(vc.local_neighbours + 1, fb.size)
    dist, nbr = fb.tree.query(
        fb.xy[seeds.b], k=k, distance_upper_bound=config.candidates.neighbour_radius
    )
    dist, nbr = dist.reshape(h, k)[:, 1:], nbr.reshape(h, k)[:, 1:]  # drop the seed itself
    valid = np.isfinite(dist)
    nbr = np.where(valid, nbr, 0)
    th = transforms[:, 2]
    c, s = np.cos(th)[:, None], np.sin(th)[:, None]
    p = fb.xy[nbr]  # (h, k-1, 2)
    qx = c * p[..., 0] - s * p[..., 1] + transforms[:, 0:1]
    qy = s * p[..., 0] + c * p[..., 1] + transforms[:, 1:2]
    q = np.stack([qx, qy], axis=-1).reshape(-1, 2)
    near_d, near_i = fa.tree.query(q, k=1, distance_upper_bound=vc.max_match_radius)
    near_d = near_d.reshape(dist.shape)
    near_i = np.where(np.isfinite(near_d), near_i.reshape(dist.shape), 0)
    ok = valid & (near_d <= _radius(config, dist))
    ok &= kind_compatibility(fa.kinds[near_i], fb.kinds[nbr]) >= vc.min_inlier_kind_weight
    return np.asarray(seed_w + ok.sum(axis=1), dtype=np.float64)


_Matches = tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]


def _inliers(
    fa: MapFeatures,
    fb: MapFeatures,
    pose: Pose,
    centre: NDArray[np.float64],
    config: MergeConfig,
) -> _Matches:
    """One-to-one correspondences under ``pose``: greedy by distance, gated by kind/exits."""
    moved = transform_points(pose, fb.xy)
    return _placed_inliers(fa, fb, moved, np.full(fb.size, pose[2]), centre, config)


def _placed_inliers(
    fa: MapFeatures,
    fb: MapFeatures,
    moved: NDArray[np.float64],
    theta: NDArray[np.float64],
    centre: NDArray[np.float64],
    config: MergeConfig,
    candidates_per_point: int = 4,
) -> _Matches:
    """One-to-one correspondences of B's nodes placed at ``moved`` (shape (n_b, 2)) in A.

    ``theta`` (shape (n_b,), radians) is the rotation each node was moved by (for the
    exit gate); the match radius grows with each placed node's distance from ``centre``
    (odometry drift). Greedy by distance.
    """
    assert fa.tree is not None
    k = min(candidates_per_point, fa.size)
    vc = config.verification
    d, idx = fa.tree.query(moved, k=k, distance_upper_bound=vc.max_match_radius)
    d, idx = d.reshape(fb.size, k), idx.reshape(fb.size, k)
    rows = np.repeat(np.arange(fb.size), k)
    d, idx = d.ravel(), idx.ravel()
    keep = np.isfinite(d)
    rows, d, idx = rows[keep], d[keep], idx[keep]
    radius = _radius(config, np.linalg.norm(moved[rows] - centre, axis=1))
    keep = d <= radius
    rows, d, idx = rows[keep], d[keep], idx[keep]
    w = kind_compatibility(fa.kinds[idx], fb.kinds[rows])
    keep = w >= vc.min_inlier_kind_weight
    rows, d, idx, w = rows[keep], d[keep], idx[keep], w[keep]
    # Exits must agree under the rotation when both nodes have them (at least half).
    both = (fa.exit_count[idx] > 0) & (fb.exit_count[rows] > 0)
    if both.any():
        aligned = aligned_exit_count(
            fa.exits[idx[both]],
            fb.exits[rows[both]],
            theta[rows[both]],
            config.candidates.exit_tolerance,
        )
        need = np.ceil(
            0.5 * np.minimum(fa.exit_count[idx[both]], fb.exit_count[rows[both]])
        ).astype(np.int64)
        ok = np.ones(rows.shape[0], dtype=bool)
        ok[np.nonzero(both)[0]] = aligned >= np.maximum(need, 1)
        rows, d, idx, w = rows[ok], d[ok], idx[ok], w[ok]
    order = np.argsort(d, kind="stable")
    used_a = np.zeros(fa.size, dtype=bool)
    used_b = np.zeros(fb.size, dtype=bool)
    pick: list[int] = []
    for o in order.tolist():
        ia, ib = int(idx[o]), int(rows[o])
        if used_a[ia] or used_b[ib]:
            continue
        used_a[ia] = used_b[ib] = True
        pick.append(o)
    sel = np.asarray(pick, dtype=np.int64)
    return idx[sel].astype(np.int64), rows[sel].astype(np.int64), w[sel], d[sel]


def _shared_links(
    fa: MapFeatures, fb: MapFeatures, a: NDArray[np.int64], b: NDArray[np.int64]
) -> int:
    """Links joining two matched nodes in B whose partners are also linked in A."""
    if a.size < 2 or not fb.link_set:
        return 0
    partner = np.full(fb.size, -1, dtype=np.int64)
    partner[b] = a
    count = 0
    for u, v in fb.link_set:
        pu, pv = int(partner[u]), int(partner[v])
        if pu >= 0 and pv >= 0 and (min(pu, pv), max(pu, pv)) in fa.link_set:
            count += 1
    return count


def verify(
    fa: MapFeatures,
    fb: MapFeatures,
    pose: Pose,
    anchor_b: int | None,
    config: MergeConfig,
) -> Alignment:
    """Find all inliers of a hypothesis and refine it by least squares.

    Alternates one-to-one inlier search and a weighted rigid fit of the inliers
    (:func:`merging.rigid_fit.fit_rigid_2d`, Umeyama 1991), like ICP with kind and exit
    gates, until the inlier set stops changing.

    Parameters
    ----------
    fa, fb : MapFeatures
    pose : (x, y, theta)
        The hypothesis, B into A.
    anchor_b : int or None
        The B node that seeded it; the match radius grows from there until there are
        inliers to take the centroid of.
    config : MergeConfig

    Returns
    -------
    Alignment
    """
    empty = np.zeros(0, dtype=np.int64)
    if fa.tree is None or fb.size == 0:
        return Alignment(pose, empty, empty, np.zeros(0), np.zeros(0), 0, 0.0)
    if anchor_b is not None:
        centre = transform_points(pose, fb.xy[anchor_b])[0]
    else:
        centre = transform_points(pose, fb.xy.mean(axis=0, keepdims=True))[0]
    current = pose
    previous: tuple[tuple[int, ...], tuple[int, ...]] | None = None
    a, b, w, d = _inliers(fa, fb, current, centre, config)
    for _ in range(config.verification.refine_rounds):
        key = (tuple(a.tolist()), tuple(b.tolist()))
        if key == previous or a.size < 2:
            break
        previous = key
        current = fit_rigid_2d(fb.xy[b], fa.xy[a], weights=w)
        centre = transform_points(current, fb.xy[b]).mean(axis=0)
        a, b, w, d = _inliers(fa, fb, current, centre, config)
    moved: NDArray[np.float64] | None = None
    if config.verification.bend_length > 0.0 and b.size >= 3:  # one left out leaves two
        (a, b, w, d), moved = _bent_inliers(fa, fb, a, b, w, centre, config)
        current = fit_rigid_2d(fb.xy[b], fa.xy[a], weights=w)
    aligned = Alignment(current, a, b, w, d, _shared_links(fa, fb, a, b))
    score = evidence(fa, fb, aligned, centre, config, moved)
    return Alignment(current, a, b, w, d, aligned.shared_links, score)


def _locally_placed(
    fa: MapFeatures,
    fb: MapFeatures,
    a: NDArray[np.int64],
    b: NDArray[np.int64],
    w: NDArray[np.float64],
    config: MergeConfig,
) -> LocalTransforms:
    """Every B node's own rigid transform: the local fit of the matches ``(a, b)`` around it.

    A matched node is placed by the fit of the other matches (left out of its own), so
    that its residual is a test, not a fit.
    """
    vc = config.verification
    own = np.full(fb.size, -1, dtype=np.int64)
    own[b] = np.arange(b.size)
    return local_rigid_transforms(
        fb.xy, fb.xy[b], fa.xy[a], w, vc.bend_length, vc.bend_floor, own, fb.tree
    )


def _bent_inliers(
    fa: MapFeatures,
    fb: MapFeatures,
    a: NDArray[np.int64],
    b: NDArray[np.int64],
    w: NDArray[np.float64],
    centre: NDArray[np.float64],
    config: MergeConfig,
) -> tuple[_Matches, NDArray[np.float64]]:
    """Grow the inliers of a rigid fit along a map bent by drift, with local rigid fits.

    Each node of B is placed by the moving-least-squares rigid fit of the current inliers
    around it (:func:`merging.local_fit.local_rigid_transforms`, length
    ``bend_length``), then matched as in the rigid search; repeated until the inliers stop
    changing. The noise model stays the rigid one (match radius and residual spread grow
    with the distance from the overlap's centre): on the benchmarks' maps the true
    correspondences' residuals under local fits are about those under one rigid fit
    (docs/merging.md, "Maps that bend"), so there is no measured spread to replace it.

    Returns
    -------
    (a, b, weights, residuals), moved
        The inliers as :class:`Alignment`'s fields (residuals under the local fits, metres)
        and every B node's placement in A's frame, shape (n_b, 2), metres.
    """
    local = _locally_placed(fa, fb, a, b, w, config)
    moved = local.apply(fb.xy)
    for _ in range(config.verification.refine_rounds):
        a2, b2, w2, _ = _placed_inliers(fa, fb, moved, local.theta, centre, config)
        if a2.size < 3 or (np.array_equal(a2, a) and np.array_equal(b2, b)):
            break
        a, b, w = a2, b2, w2
        local = _locally_placed(fa, fb, a, b, w, config)
        moved = local.apply(fb.xy)
    return (a, b, w, np.linalg.norm(moved[b] - fa.xy[a], axis=1)), moved


def pose_distance(p: Pose, q: Pose, points: NDArray[np.float64]) -> tuple[float, float]:
    """How far apart two transforms put the same points: mean displacement (m), |dtheta| (rad)."""
    dp = transform_points(p, points) - transform_points(q, points)
    dtheta = abs(math.remainder(p[2] - q[2], 2 * math.pi))
    return float(np.linalg.norm(dp, axis=1).mean()) if points.size else 0.0, dtheta


def evidence(
    fa: MapFeatures,
    fb: MapFeatures,
    alignment: Alignment,
    centre: NDArray[np.float64],
    config: MergeConfig,
    moved: NDArray[np.float64] | None = None,
) -> float:
    """Log-likelihood ratio that the transform is right rather than a chance alignment.

    Every landmark one robot saw inside the area the other robot explored is a test.
    Under H1 (right transform) the other robot saw it too with probability ``q =
    config.verification.detect_probability`` (Dedeoglu et al. 1999: 75-81 % detected, 20-23 % false
    alarms), at
    a distance spread like a Gaussian of std ``sigma`` that grows with distance from the
    matched area. Under H0 (unrelated maps) a compatible landmark turns up there by
    chance. Landmarks lie on corridors, and in an orthogonal building a wrong transform
    easily lays corridors on corridors, so chance is modelled along the corridor only:
    the other map's landmarks of that kind per metre of corridor, ``lambda`` (its
    density per m^2 times the explored band's width). A match at distance d scores
    ``log(q w N1(d; sigma) / lambda)`` and a landmark that found no partner inside the
    other's explored area scores ``log(1 - q)``. Frequent kinds (doors along a corridor)
    are worth less than rare ones, near matches more than far ones, and landmarks the
    other robot should have seen but did not count against.

    ``moved`` (shape (n_b, 2), metres, optional) places B's nodes in A's frame one by
    one (the local fits of a bent map); without it every node is moved by the
    alignment's pose. Distances from ``centre`` set the spreads either way.

    Returns
    -------
    float
        Nats; the sum over both maps' landmarks in the shared explored area.
    """
    vc = config.verification
    q = vc.detect_probability
    miss = math.log(1.0 - q)  # the least a match can score: no better than no partner
    total = 0.0
    if alignment.count:
        b = alignment.b
        at = transform_points(alignment.pose, fb.xy[b]) if moved is None else moved[b]
        sigma = _sigma(config, np.linalg.norm(at - centre, axis=1))
        per_metre = (
            2.0
            * COVERAGE_RADIUS
            * (fa.kind_density @ _compatible(fb.kinds[b], vc.min_inlier_kind_weight))
        )
        density = np.maximum(per_metre, 1e-6)
        log_n1 = -np.log(math.sqrt(2 * math.pi) * sigma) - alignment.residuals**2 / (2 * sigma**2)
        # Exits that agree under the rotation are worth log(4 / s) more, where s is how
        # many quarter turns map the exit set onto itself: a random T-junction or corner
        # of an orthogonal building faces the right way one time in four, a door (two
        # opposite exits) one time in two, an X-junction always.
        exit_bonus = np.log(
            4.0 / _quarter_turn_symmetry(fb.exits[b], config.candidates.exit_tolerance)
        )
        has_exits = (fb.exit_count[b] > 0) & (fa.exit_count[alignment.a] > 0)
        per = math.log(q) + np.log(alignment.weights) + log_n1 - np.log(density)
        per = per + np.where(has_exits, exit_bonus, 0.0)
        total += float(np.maximum(per, miss).sum())
    matched_b = np.zeros(fb.size, dtype=bool)
    matched_b[alignment.b] = True
    matched_a = np.zeros(fa.size, dtype=bool)
    matched_a[alignment.a] = True
    # Only where a true match would still fall inside the match gate: beyond that the
    # maps' drift alone can keep a landmark from matching, so its absence is no evidence.
    reach = (vc.max_match_radius / 2.5 - vc.match_sigma) / max(vc.sigma_rate, 1e-9)
    moved_b = transform_points(alignment.pose, fb.xy) if moved is None else moved
    drift_b = np.linalg.norm(moved_b - centre, axis=1)
    drift_a = np.linalg.norm(fa.xy - centre, axis=1)
    in_a = fa.coverage.contains(moved_b) & (drift_b <= reach) & ~matched_b
    in_b = fb.coverage.contains(transform_points(invert(alignment.pose), fa.xy))
    in_b &= (drift_a <= reach) & ~matched_a
    total += _unmatched_evidence(fa, fb.kinds[in_a], drift_b[in_a], config)
    total += _unmatched_evidence(fb, fa.kinds[in_b], drift_a[in_b], config)
    # A link between two matched landmarks in both maps: under H1 likely (the corridor
    # between them was travelled by both), under H0 rare (graphs are sparse).
    return total + vc.shared_link_evidence * alignment.shared_links


def _unmatched_evidence(
    other: MapFeatures,
    kinds: NDArray[np.int64],
    distance_from_centre: NDArray[np.float64],
    config: MergeConfig,
) -> float:
    """Log-likelihood ratio of landmarks that found no partner in ``other``'s explored area.

    ``min(0, log((1 - q) / (1 - p0)))``: under H1 the partner is missing with probability
    ``1 - q``; under H0 with ``1 - p0``, where ``p0`` is the chance that a compatible
    landmark of ``other`` lies within the match gate by accident (its density per metre
    of corridor times the gate's length, at most 0.95). A missing door in a corridor lined
    with doors says little; a missing junction says more.
    """
    if kinds.size == 0:
        return 0.0
    per_metre = (
        2.0
        * COVERAGE_RADIUS
        * (other.kind_density @ _compatible(kinds, config.verification.min_inlier_kind_weight))
    )
    gate = _radius(config, distance_from_centre)
    chance = np.minimum(per_metre * 2.0 * gate, 0.95)
    # Never positive: a missing partner is no evidence for the transform.
    per = np.log((1.0 - config.verification.detect_probability) / (1.0 - chance))
    return float(np.sum(np.minimum(per, 0.0)))


def _compatible(kinds_b: NDArray[np.int64], min_weight: float) -> NDArray[np.float64]:
    """Matrix (n_kinds, k): weight with which each kind of A counts as a partner of B's."""
    codes = np.arange(_N_KINDS)
    w = kind_compatibility(codes[:, None], kinds_b[None, :])
    return np.where(w >= min_weight, w, 0.0)


def _quarter_turn_symmetry(exits: NDArray[np.float64], tolerance: float) -> NDArray[np.float64]:
    """For each exit set (rows, NaN-padded), how many of 0/90/180/270 degrees map it onto itself."""
    count = np.zeros(exits.shape[0])
    n = np.sum(~np.isnan(exits), axis=1)
    for quarter in range(4):
        theta = np.full(exits.shape[0], quarter * math.pi / 2)
        count += aligned_exit_count(exits, exits, theta, tolerance) >= np.maximum(n, 1)
    return np.maximum(count, 1.0)
