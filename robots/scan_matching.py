"""Laser scan matching against a local map: correlative search, then point-to-line ICP.

The robot's raw odometry drifts (the Intel log's by a median of about 8 m); matching each
scan against the points of its last few key scans keeps the pose estimate on the walls.
Two stages, both seeded by the odometry increment:

1. a correlative search (Olson 2009): every pose of a small window around the
   prediction is scored by the likelihood field of the local map (a Gaussian of the
   distance to the nearest map point) summed over the scan's end points, and the best
   one wins, less a small penalty for straying from the prediction;
2. point-to-line ICP (Censi 2008) from that pose: each end point is paired with its
   nearest map point (scipy's cKDTree) and the squared distances to the map points'
   tangent lines are minimised by Gauss-Newton.

No library was taken for this: the scan-matching packages on PyPI (kiss-icp, small-gicp,
open3d, probreg, simpleicp) are 3-D point-cloud registration with large binary wheels,
and none gives a planar correlative search; the two stages here are ~200 lines of numpy
and scipy, which the project already depends on.

References
----------
E. Olson, "Real-time correlative scan matching", ICRA 2009.
A. Censi, "An ICP variant using a point-to-line metric", ICRA 2008.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import distance_transform_edt
from scipy.spatial import cKDTree

from robots.errors import RobotsError
from robots.types import SonarRingSpec
from schemas import normalize_angle
from schemas.geometry import relative

__all__ = [
    "ScanMatch",
    "ScanMatcher",
    "ScanMatcherConfig",
    "ScanMatchingError",
    "icp_point_to_line",
    "scan_normals",
    "scan_points",
]


class ScanMatchingError(RobotsError):
    """Unusable input to the scan matcher (the message says why)."""


@dataclass(frozen=True)
class ScanMatcherConfig:
    """Scan matcher settings (our values, chosen for a 1-degree laser indoors).

    Attributes
    ----------
    max_range : float
        End points farther than this are not matched, metres.
    min_range : float
        Closer ones neither (the robot's own body), metres.
    search_xy : float
        Half-width of the correlative window in x and y around the prediction, metres.
    search_theta : float
        Half-width of the window in heading, radians.
    theta_step : float
        Heading step of the window, radians.
    field_resolution : float
        Cell of the likelihood field, metres; also the window's x-y step.
    field_sigma : float
        Standard deviation of the likelihood field's Gaussian, metres (Olson 2009 §III).
    field_radius : float
        The field covers this far around the prediction, metres.
    prior_xy, prior_theta : float
        Scale of the penalty for straying from the prediction: a pose ``prior_xy`` metres
        (or ``prior_theta`` radians) away loses ``prior_weight`` of the mean likelihood.
    prior_weight : float
    tie : float
        Poses of the window scoring within this of the best (mean likelihood) are ties;
        the one nearest to the prediction wins.
    icp_iterations : int
        Gauss-Newton iterations of the point-to-line ICP.
    icp_max_distance : float
        Pairs farther apart than this are ignored, metres.
    min_inliers : float
        Share of the end points that must lie within ``inlier_distance`` of the map after
        ICP for the match to be trusted; otherwise the prediction is kept.
    inlier_distance : float
        Metres.
    keyframe_distance, keyframe_angle : float
        A scan becomes a key scan of the local map once the robot moved this far or
        turned this much since the last one, metres and radians.
    keyframes : int
        Key scans kept in the local map (the newest).
    revisit_radius : float
        Older key scans taken within this of the new key scan's position join the local
        map (0 = never), metres.
    revisit_keyframes : int
        At most this many of them (the newest).
    voxel : float
        Local map points are thinned to one per square of this edge, metres.
    """

    max_range: float = 20.0
    min_range: float = 0.1
    search_xy: float = 0.5
    search_theta: float = math.radians(30.0)
    theta_step: float = math.radians(2.0)
    field_resolution: float = 0.1
    field_sigma: float = 0.12
    field_radius: float = 12.0
    prior_xy: float = 1.0
    prior_theta: float = math.radians(45.0)
    prior_weight: float = 0.03
    tie: float = 0.02
    icp_iterations: int = 12
    icp_max_distance: float = 0.3
    min_inliers: float = 0.4
    inlier_distance: float = 0.1
    keyframe_distance: float = 0.4
    keyframe_angle: float = math.radians(12.0)
    keyframes: int = 12
    revisit_radius: float = 6.0
    revisit_keyframes: int = 20
    voxel: float = 0.05


@dataclass(frozen=True)
class ScanMatch:
    """The outcome of matching one scan.

    Attributes
    ----------
    pose : ndarray of shape (3,)
        The matched pose (the prediction when ``ok`` is False), map frame.
    ok : bool
        Whether the match was trusted.
    inliers : float
        Share of the scan's end points within ``inlier_distance`` of the map after ICP.
    correction : ndarray of shape (3,)
        The matched pose in the frame of the prediction (what the match changed).
    """

    pose: NDArray[np.float64]
    ok: bool
    inliers: float
    correction: NDArray[np.float64]


def scan_points(
    ranges: NDArray[np.float64], spec: SonarRingSpec, *, min_range: float, max_range: float
) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """End points of the valid beams of a scan, in the robot frame.

    Parameters
    ----------
    ranges : ndarray of shape (n,)
        Metres; NaN, at or beyond ``spec.max_range`` (no return) or outside
        [min_range, max_range] are dropped.
    spec : SonarRingSpec
        Beam angles (radians) and sensor offsets (metres).
    min_range, max_range : float
        Metres.

    Returns
    -------
    points : ndarray of shape (k, 2)
        Metres, robot frame.
    beams : ndarray of shape (k,), int
        Index of each point's beam.
    """
    z = np.asarray(ranges, dtype=np.float64)
    if z.shape != (spec.count,):
        raise ScanMatchingError(f"a scan of {z.shape} ranges for a laser of {spec.count} beams")
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(z) & (z >= min_range) & (z <= max_range)
        valid &= z < spec.max_range - 1e-6
    beams = np.nonzero(valid)[0]
    a = spec.angles[beams]
    off = spec.offsets[beams]
    pts = np.column_stack([off[:, 0] + z[beams] * np.cos(a), off[:, 1] + z[beams] * np.sin(a)])
    return pts, beams


def scan_normals(
    points: NDArray[np.float64], beams: NDArray[np.intp], max_gap: float = 0.25
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Unit normals of a scan's end points from their neighbours along the scan.

    The tangent at point k is the direction from point k-1 to point k+1 (or to the one
    neighbour there is), neighbours being adjacent beams closer than ``max_gap`` metres.

    Returns
    -------
    normals : ndarray of shape (k, 2)
    ok : ndarray of shape (k,), bool
        False where a point has no neighbour (its normal is meaningless).
    """
    k = points.shape[0]
    normals = np.zeros((k, 2))
    ok = np.zeros(k, dtype=bool)
    if k < 2:
        return normals, ok
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    linked = (step < max_gap) & (np.diff(beams) <= 2)  # pair (k, k+1) is a neighbour pair
    prev_ok = np.concatenate([[False], linked])
    next_ok = np.concatenate([linked, [False]])
    prev = np.where(prev_ok[:, None], np.vstack([points[:1], points[:-1]]), points)
    nxt = np.where(next_ok[:, None], np.vstack([points[1:], points[-1:]]), points)
    tangent = nxt - prev
    norm = np.linalg.norm(tangent, axis=1)
    ok = norm > 1e-9
    normals[ok] = np.column_stack([-tangent[ok, 1], tangent[ok, 0]]) / norm[ok, None]
    return normals, ok


def _transform(pose: NDArray[np.float64], pts: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.column_stack(
        [pose[0] + c * pts[:, 0] - s * pts[:, 1], pose[1] + s * pts[:, 0] + c * pts[:, 1]]
    )


def icp_point_to_line(
    points: NDArray[np.float64],
    tree: cKDTree,
    map_points: NDArray[np.float64],
    map_normals: NDArray[np.float64],
    pose: NDArray[np.float64],
    *,
    iterations: int = 12,
    max_distance: float = 0.3,
) -> NDArray[np.float64]:
    """Refine a pose by point-to-line ICP (Censi 2008, linearised as Gauss-Newton).

    Minimises sum_i w_i (n_i . (R p_i + t - q_i))^2, with q_i the map point nearest to
    the transformed p_i, n_i its normal and w_i a Huber weight; pairs farther than
    ``max_distance`` are dropped.

    Parameters
    ----------
    points : ndarray of shape (k, 2)
        Scan end points, robot frame, metres.
    tree : cKDTree
        Over ``map_points``.
    map_points, map_normals : ndarray of shape (m, 2)
        Map frame, metres; unit normals.
    pose : ndarray of shape (3,)
        Starting pose.
    iterations : int
    max_distance : float
        Metres.

    Returns
    -------
    ndarray of shape (3,)
        The refined pose.
    """
    est = np.asarray(pose, dtype=np.float64).copy()
    if points.shape[0] < 3:
        return est
    huber = 0.05
    for _ in range(iterations):
        world = _transform(est, points)
        dist, idx = tree.query(world, distance_upper_bound=max_distance)
        pair = np.isfinite(dist)
        if int(pair.sum()) < 6:
            break
        p, q, n = points[pair], map_points[idx[pair]], map_normals[idx[pair]]
        wp = world[pair]
        r = np.einsum("ij,ij->i", n, wp - q)
        c, s = math.cos(est[2]), math.sin(est[2])
        dwx = -s * p[:, 0] - c * p[:, 1]
        dwy = c * p[:, 0] - s * p[:, 1]
        jac = np.column_stack([n[:, 0], n[:, 1], n[:, 0] * dwx + n[:, 1] * dwy])
        w = np.where(np.abs(r) <= huber, 1.0, huber / np.maximum(np.abs(r), 1e-12))
        h = jac.T @ (jac * w[:, None])
        g = jac.T @ (w * r)
        h += np.diag([1e-6, 1e-6, 1e-6])  # keeps a corridor's unconstrained axis still
        delta = -np.linalg.solve(h, g)
        est += delta
        est[2] = normalize_angle(float(est[2]))
        if abs(delta[0]) + abs(delta[1]) < 1e-4 and abs(delta[2]) < 1e-5:
            break
    return est


class _LocalMap:
    """The end points of the last key scans, thinned, with normals, a k-d tree and a field."""

    def __init__(self, config: ScanMatcherConfig) -> None:
        self.config = config
        self.scans: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
        self.history: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
        self.keys: list[NDArray[np.float64]] = []
        self._old: list[int] = []
        self.points = np.zeros((0, 2))
        self.normals = np.zeros((0, 2))
        self.tree: cKDTree | None = None
        self._field: NDArray[np.float32] | None = None
        self._field_origin = np.zeros(2)
        self._field_centre = np.full(2, np.inf)

    def add(
        self, points: NDArray[np.float64], normals: NDArray[np.float64], key: NDArray[np.float64]
    ) -> None:
        cfg = self.config
        self.history.append((points, normals))
        self.keys.append(key[:2].copy())
        n = len(self.history)
        chosen = list(range(max(0, n - cfg.keyframes), n))
        old: list[int] = []
        if cfg.revisit_radius > 0 and n > cfg.keyframes:
            # key scans of an earlier pass by this place: matching against them too pulls
            # the pose back onto the walls as first mapped (a loop closed within the window)
            keys = np.array(self.keys[: n - cfg.keyframes])
            near = np.nonzero(np.hypot(*(keys - key[:2]).T) <= cfg.revisit_radius)[0]
            old = near[-cfg.revisit_keyframes :].tolist()
        if old != self._old:
            self._field = None  # the selection changed: rebuild the field
        self._old = old
        self.scans = [self.history[i] for i in old + chosen]
        pts = np.vstack([s[0] for s in self.scans])
        nrm = np.vstack([s[1] for s in self.scans])
        # one point per voxel, the newest (later scans override earlier ones)
        keys = np.floor(pts / cfg.voxel).astype(np.int64)
        flat = keys[:, 0] * 1_000_003 + keys[:, 1]
        _, first = np.unique(flat[::-1], return_index=True)
        keep = pts.shape[0] - 1 - first
        self.points, self.normals = pts[keep], nrm[keep]
        self.tree = cKDTree(self.points)
        if self._field is not None:
            self._stamp(points)

    def shift(self, delta: NDArray[np.float64]) -> None:
        """Translate every point (and the field) by ``delta``, metres."""
        self.scans = [(p + delta, n) for p, n in self.scans]
        self.history = [(p + delta, n) for p, n in self.history]
        self.keys = [k + delta for k in self.keys]
        if self.points.shape[0]:
            self.points = self.points + delta
            self.tree = cKDTree(self.points)
        self._field_origin = self._field_origin + delta
        self._field_centre = self._field_centre + delta

    def _stamp(self, points: NDArray[np.float64]) -> None:
        """Raise the field around new points to the Gaussian of their distance (a 7x7 stencil)."""
        assert self._field is not None
        cfg = self.config
        res = cfg.field_resolution
        h, w = self._field.shape
        border = round(cfg.search_xy / res) + 1
        r = 3
        d = np.arange(-r, r + 1)
        di, dj = np.meshgrid(d, d, indexing="ij")
        f = (points - self._field_origin) / res - 0.5
        ci, cj = np.rint(f[:, 1]).astype(np.int64), np.rint(f[:, 0]).astype(np.int64)
        ii = ci[:, None] + di.reshape(-1)[None, :]
        jj = cj[:, None] + dj.reshape(-1)[None, :]
        # distance from each point to the stencil's cell centres
        dist = np.hypot(
            (jj + 0.5) * res + self._field_origin[0] - points[:, 0:1],
            (ii + 0.5) * res + self._field_origin[1] - points[:, 1:2],
        )
        ok = (ii >= border) & (ii < h - border) & (jj >= border) & (jj < w - border)
        val = np.exp(-0.5 * (dist[ok] / cfg.field_sigma) ** 2).astype(np.float32)
        np.maximum.at(self._field, (ii[ok], jj[ok]), val)

    def field(self, centre: NDArray[np.float64]) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
        """Likelihood field around ``centre`` (rebuilt when the robot moved 2.5 m), origin."""
        cfg = self.config
        if self._field is not None and np.hypot(*(centre - self._field_centre)) < 2.5:
            return self._field, self._field_origin
        res = cfg.field_resolution
        half = cfg.field_radius + 4.0
        origin = centre - half
        n = math.ceil(2 * half / res)
        occupied = np.zeros((n, n), dtype=bool)
        ij = np.floor((self.points - origin) / res).astype(np.int64)
        inside = (ij >= 0).all(axis=1) & (ij < n).all(axis=1)
        occupied[ij[inside, 1], ij[inside, 0]] = True
        if not occupied.any():
            field = np.zeros((n, n), dtype=np.float32)
        else:
            # Olson 2009 §III-A: the log-likelihood of an end point falls off with its
            # distance to the nearest map point (a Gaussian here)
            dist = distance_transform_edt(~occupied) * res
            field = np.exp(-0.5 * (dist / cfg.field_sigma) ** 2).astype(np.float32)
            # a zero border as wide as the search window (see _correlative)
            k = round(cfg.search_xy / res) + 1
            field[:k, :] = field[-k:, :] = field[:, :k] = field[:, -k:] = 0.0
        self._field, self._field_origin, self._field_centre = field, origin, centre.copy()
        return field, origin


class ScanMatcher:
    """Corrects a robot's pose scan by scan against a local map of its last key scans.

    Parameters
    ----------
    config : ScanMatcherConfig, optional

    Attributes
    ----------
    matched, rejected : int
        Scans whose match was trusted, and those that kept the prediction.
    """

    def __init__(self, config: ScanMatcherConfig | None = None) -> None:
        self.config = config or ScanMatcherConfig()
        self.local = _LocalMap(self.config)
        self.matched = 0
        self.rejected = 0
        self._last_key: NDArray[np.float64] | None = None

    def match(
        self, ranges: NDArray[np.float64], spec: SonarRingSpec, predicted: NDArray[np.float64]
    ) -> ScanMatch:
        """Match one scan; the result's pose is the robot's corrected pose.

        Parameters
        ----------
        ranges : ndarray of shape (n,)
            Metres (``spec.max_range`` = no return).
        spec : SonarRingSpec
            The laser.
        predicted : ndarray of shape (3,)
            The previous matched pose composed with the odometry increment, map frame.

        Returns
        -------
        ScanMatch
        """
        cfg = self.config
        pred = np.asarray(predicted, dtype=np.float64)
        pts, beams = scan_points(ranges, spec, min_range=cfg.min_range, max_range=cfg.max_range)
        normals, has_normal = scan_normals(pts, beams)
        pose, ok, inliers = pred.copy(), False, 0.0
        if self.local.tree is not None and pts.shape[0] >= 10:
            coarse = self._correlative(pts, pred)
            refined = icp_point_to_line(
                pts,
                self.local.tree,
                self.local.points,
                self.local.normals,
                coarse,
                iterations=cfg.icp_iterations,
                max_distance=cfg.icp_max_distance,
            )
            dist, _ = self.local.tree.query(_transform(refined, pts))
            inliers = float(np.mean(dist <= cfg.inlier_distance))
            jump = np.array(relative(pred, refined))
            # ICP may slide out of the window (along a corridor, into a corner's mirror):
            # a pose the window did not cover is not trusted
            plausible = (
                max(abs(jump[0]), abs(jump[1])) <= cfg.search_xy + 0.1
                and abs(jump[2]) <= cfg.search_theta + cfg.theta_step
            )
            if inliers >= cfg.min_inliers and plausible:
                pose, ok = refined, True
        if ok:
            self.matched += 1
        elif self.local.tree is not None:
            self.rejected += 1
        if self._key_due(pose) and pts.shape[0]:
            world_n = normals[has_normal]
            c, s = math.cos(pose[2]), math.sin(pose[2])
            rot = np.column_stack(
                [c * world_n[:, 0] - s * world_n[:, 1], s * world_n[:, 0] + c * world_n[:, 1]]
            )
            self.local.add(_transform(pose, pts[has_normal]), rot, pose)
            self._last_key = pose.copy()
        return ScanMatch(
            pose=pose, ok=ok, inliers=inliers, correction=np.array(relative(pred, pose))
        )

    def shift(self, delta: NDArray[np.float64]) -> None:
        """The pose estimate moved by ``delta`` (x, y metres, e.g. relocalization): move the
        local map with it, so that the next scan does not pull the pose back."""
        d = np.asarray(delta, dtype=np.float64)[:2]
        self.local.shift(d)
        if self._last_key is not None:
            self._last_key[:2] += d

    def _key_due(self, pose: NDArray[np.float64]) -> bool:
        if self._last_key is None:
            return True
        d = np.array(relative(self._last_key, pose))
        cfg = self.config
        return math.hypot(d[0], d[1]) >= cfg.keyframe_distance or abs(d[2]) >= cfg.keyframe_angle

    def _correlative(
        self, pts: NDArray[np.float64], pred: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Best pose of the search window by the likelihood field (Olson 2009, eq. 1-3)."""
        cfg = self.config
        field, origin = self.local.field(pred[:2])
        res = cfg.field_resolution
        # points inside the field (less the window), at most 120 of them: the search only
        # needs to get within ICP's reach
        near = np.hypot(pts[:, 0], pts[:, 1]) < cfg.field_radius - cfg.search_xy - 0.5
        pts = pts[near]
        if pts.shape[0] > 120:
            pts = pts[np.linspace(0, pts.shape[0] - 1, 120).astype(np.int64)]
        k = round(cfg.search_xy / res)
        m = round(cfg.search_theta / cfg.theta_step)
        thetas = pred[2] + cfg.theta_step * np.arange(-m, m + 1)
        c, s = np.cos(thetas)[:, None], np.sin(thetas)[:, None]
        wx = pred[0] + c * pts[None, :, 0] - s * pts[None, :, 1]  # (T, n)
        wy = pred[1] + s * pts[None, :, 0] + c * pts[None, :, 1]
        w = field.shape[1]
        cj = np.rint((wx - origin[0]) / res - 0.5).astype(np.int64)
        ci = np.rint((wy - origin[1]) / res - 0.5).astype(np.int64)
        shifts = np.arange(-k, k + 1)
        offsets = (shifts[:, None] * w + shifts[None, :]).reshape(-1)  # (S*S,)
        reach = k * (w + 1)
        base = np.clip(ci * w + cj, reach, field.size - 1 - reach)  # (T, n)
        # one flat gather scores every shift of the window (the field's border is zero)
        gathered = field.reshape(-1)[base[:, :, None] + offsets[None, None, :]]
        score = gathered.sum(axis=1).reshape(thetas.size, shifts.size, shifts.size)
        score /= max(1, pts.shape[0])
        dy, dx = np.meshgrid(shifts * res, shifts * res, indexing="ij")
        penalty = cfg.prior_weight * (
            ((dx**2 + dy**2) / cfg.prior_xy**2)[None, :, :]
            + (((thetas - pred[2]) / cfg.prior_theta) ** 2)[:, None, None]
        )
        total = score - penalty
        # where the scan does not fix a direction (a wall seen alone), the scores along it
        # differ only by noise: of the poses within ``tie`` of the best, the nearest wins
        near_best = total >= total.max() - cfg.tie
        t, a, b = np.unravel_index(
            int(np.argmin(np.where(near_best, penalty, np.inf))), score.shape
        )
        return np.array(
            [pred[0] + shifts[b] * res, pred[1] + shifts[a] * res, normalize_angle(thetas[t])]
        )
