"""Translations for each rotation by FFT cross-correlation, peaks, and Gauss-Newton refinement."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import fft

from merging.grid_registration.config import GridRegistrationConfig
from merging.grid_registration.levels import GridLevel
from schemas.geometry import Pose, compose, invert, rotation_matrix, transform_points

__all__ = [
    "ShiftCounts",
    "counts_at",
    "counts_many",
    "inside_known",
    "level_pose",
    "map_pose",
    "peaks",
    "refine",
    "shift_counts",
]


@dataclass(frozen=True)
class ShiftCounts:
    """Wall tests of every translation of one rotation of B, on the coarse level.

    Entry ``[u, v]`` is the translation ``t = (r (v - pad) - ox, r (u - pad) - oy)`` of
    the level frames (``p_A = R(theta) p_B + t``); :meth:`translation` computes it.

    Attributes
    ----------
    theta : float
        Rotation of B's level frame into A's, radians.
    agree, free, tested : ndarray of shape (U, V), float32
        Wall cells meeting a wall of the other map, landing in its free space, landing in
        its known area.
    resolution : float
    pad : int
    offset : (float, float)
    """

    theta: float
    agree: NDArray[np.float32]
    free: NDArray[np.float32]
    tested: NDArray[np.float32]
    resolution: float
    pad: int
    offset: tuple[float, float]

    def translation(self, u: NDArray[np.int64], v: NDArray[np.int64]) -> NDArray[np.float64]:
        """Translations of entries ``[u, v]``, metres, shape (n, 2)."""
        r = self.resolution
        return np.column_stack(
            [r * (v - self.pad) - self.offset[0], r * (u - self.pad) - self.offset[1]]
        ).astype(np.float64)


_COUNT_BLOCK = 32  # transforms whose wall tests counts_many counts at once


def level_pose(a: GridLevel, b: GridLevel, pose: Pose) -> Pose:
    """A map-frame transform (B into A) as a transform of the two level frames."""
    return compose(compose(invert(a.frame), pose), b.frame)


def map_pose(a: GridLevel, b: GridLevel, local: Pose) -> Pose:
    """A level-frame transform as a map-frame transform (B into A)."""
    return compose(compose(a.frame, local), invert(b.frame))


def _raster_walls(
    b: GridLevel, theta: float, side: int, offset: tuple[float, float]
) -> NDArray[np.float32]:
    """B's wall cells turned by ``theta``, counted on a ``side``-square raster.

    Output cell ``(i, j)`` sits at ``offset + r (j, i)`` in the turned frame. Every wall
    cell is counted (weighted up when the points were subsampled).
    """
    r = b.resolution
    rows, cols = np.nonzero(b.occupied)
    pts = np.column_stack([cols * r, rows * r]).astype(np.float64)
    turned = pts @ rotation_matrix(theta).T
    j = np.rint((turned[:, 0] - offset[0]) / r).astype(np.int64)
    i = np.rint((turned[:, 1] - offset[1]) / r).astype(np.int64)
    keep = (i >= 0) & (i < side) & (j >= 0) & (j < side)
    flat = np.bincount(i[keep] * side + j[keep], minlength=side * side)
    return flat.reshape(side, side).astype(np.float32)


def shift_counts(a: GridLevel, b: GridLevel, rotations: NDArray[np.float64]) -> list[ShiftCounts]:
    """Count the wall tests of every translation, for each rotation, by FFT.

    For a rotation theta and a translation t, B's walls turned and shifted are tested
    against A's layers. Each count is a cross-correlation of two rasters, e.g.
    ``agree(t) = sum_x near_A(x) W_B(x - t)``, computed for all t at once with real FFTs
    (zero-padded so nothing wraps). A's three layers are transformed once and reused for
    every rotation; each rotation costs one forward and three inverse FFTs. The list
    returned holds every rotation's three count maps (float32, the padded coarse
    translation grid), since the background pools all of them.

    Parameters
    ----------
    a, b : GridLevel
        The coarse levels of the two maps (same resolution).
    rotations : ndarray of shape (m,)

    Returns
    -------
    list of ShiftCounts
        One per rotation.
    """
    r = a.resolution
    hb, wb = b.shape
    side = math.ceil(math.hypot(hb, wb)) + 3
    ha, wa = a.shape
    shape = (
        fft.next_fast_len(ha + side - 1, real=True),
        fft.next_fast_len(wa + side - 1, real=True),
    )
    fa = [
        fft.rfft2(layer.astype(np.float32), s=shape, workers=-1)
        for layer in (a.near, a.free, a.known)
    ]
    centre_b = np.array([(wb - 1) * r / 2.0, (hb - 1) * r / 2.0])
    pad = side - 1
    out: list[ShiftCounts] = []
    for theta in rotations.tolist():
        turned_centre = rotation_matrix(theta) @ centre_b
        offset = (
            float(turned_centre[0] - (side - 1) * r / 2.0),
            float(turned_centre[1] - (side - 1) * r / 2.0),
        )
        fb = np.conj(fft.rfft2(_raster_walls(b, theta, side, offset), s=shape, workers=-1))
        counts = []
        for layer in fa:
            full = fft.irfft2(layer * fb, s=shape, workers=-1)
            counts.append(_unwrapped(full, pad, ha, wa))
        out.append(ShiftCounts(theta, counts[0], counts[1], counts[2], r, pad, offset))
    return out


def _unwrapped(full: NDArray[np.float32], pad: int, ha: int, wa: int) -> NDArray[np.float32]:
    """Shifts -pad .. ha - 1 (rows) and -pad .. wa - 1 (columns) of a circular correlation,
    clipped at zero (FFT round-off makes empty counts slightly negative).

    Index k of the circular correlation is the shift k and negative shifts wrap to the
    end, so entry ``[u, v]`` is ``full[(u - pad) % H, (v - pad) % W]``: ``np.roll(full,
    (pad, pad))[: ha + pad, : wa + pad]``, copied block by block instead of rolling the
    whole array.
    """
    h, w = full.shape
    out = np.empty((ha + pad, wa + pad), dtype=np.float32)
    for rows_out, rows_in in ((slice(0, pad), slice(h - pad, h)), (slice(pad, None), slice(0, ha))):
        for cols_out, cols_in in (
            (slice(0, pad), slice(w - pad, w)),
            (slice(pad, None), slice(0, wa)),
        ):
            np.maximum(full[rows_in, cols_in], 0.0, out=out[rows_out, cols_out])
    return out


def peaks(
    score: NDArray[np.float64], valid: NDArray[np.bool_], radius: int, count: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The ``count`` highest entries of ``score`` over ``valid`` ones, ``radius`` cells apart.

    Greedy non-maximum suppression over the best few hundred entries: each kept entry
    suppresses the others within ``radius`` cells (a square window), so two peaks
    returned lie more than ``radius`` cells apart.

    Returns
    -------
    (ndarray of shape (k,), ndarray of shape (k,)), int64
        Rows and columns, best first.
    """
    masked = np.where(valid, score, -np.inf).ravel()
    n = min(masked.size, 64 * max(count, 1))
    top = np.argpartition(-masked, n - 1)[:n] if n < masked.size else np.arange(masked.size)
    top = top[np.argsort(-masked[top], kind="stable")]
    top = top[np.isfinite(masked[top])]
    rows, cols = np.divmod(top, score.shape[1])
    # a kept entry suppresses its (2 radius + 1)-square window: an entry is kept when no
    # kept one lies within radius cells in both rows and columns
    suppressed = np.zeros(score.shape, dtype=bool)
    kept: list[int] = []
    for k, (r, c) in enumerate(zip(rows.tolist(), cols.tolist(), strict=True)):
        if suppressed[r, c]:
            continue
        kept.append(k)
        if len(kept) >= count:
            break
        suppressed[max(r - radius, 0) : r + radius + 1, max(c - radius, 0) : c + radius + 1] = True
    idx = np.asarray(kept, dtype=np.int64)
    return rows[idx].astype(np.int64), cols[idx].astype(np.int64)


def _bilinear(
    level: GridLevel, points: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Cell corners and weights of bilinear interpolation at level-frame points.

    Coordinates are clamped to the grid, so points outside take the edge values (as
    ``scipy.ndimage.map_coordinates(..., order=1, mode="nearest")``, without its
    per-call overhead: the refinement samples three fields many times per candidate).
    """
    h, w = level.shape
    r = np.clip(points[:, 1] / level.resolution, 0.0, h - 1.0)
    c = np.clip(points[:, 0] / level.resolution, 0.0, w - 1.0)
    r0 = np.minimum(np.floor(r).astype(np.int64), max(h - 2, 0))
    c0 = np.minimum(np.floor(c).astype(np.int64), max(w - 2, 0))
    return r0, c0, r - r0, c - c0


def _sample_fields(
    fields: NDArray[np.float64],
    corners: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]],
) -> NDArray[np.float64]:
    """Bilinear samples of a stack of a level's fields (shape (H, W, k)) at the points
    :func:`_bilinear` located, shape (n, k): column ``j`` is what sampling
    ``fields[:, :, j]`` alone gives, bit for bit (the same operations element by element).
    """
    r0, c0, fr, fc = corners
    h, w = fields.shape[:2]
    r1 = np.minimum(r0 + 1, h - 1)
    c1 = np.minimum(c0 + 1, w - 1)
    fr, fc = fr[:, None], fc[:, None]
    top = fields[r0, c0] * (1.0 - fc) + fields[r0, c1] * fc
    bottom = fields[r1, c0] * (1.0 - fc) + fields[r1, c1] * fc
    return np.asarray(top * (1.0 - fr) + bottom * fr, dtype=np.float64)


def inside_known(level: GridLevel, points: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Whether level-frame points (shape (n, 2), metres) fall in a known cell of the level.

    Returns
    -------
    ndarray of shape (n,), bool
        False outside the level's grid.
    """
    col = np.rint(points[:, 0] / level.resolution).astype(np.int64)
    row = np.rint(points[:, 1] / level.resolution).astype(np.int64)
    h, w = level.shape
    inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
    out = np.zeros(points.shape[0], dtype=bool)
    out[inside] = level.known[row[inside], col[inside]]
    return out


def refine(
    a: GridLevel,
    b: GridLevel,
    pose: Pose,
    truncation: float,
    config: GridRegistrationConfig,
) -> Pose:
    """Refine a map-frame transform (B into A) by Gauss-Newton on A's distance field.

    Minimises ``sum_i d_A(R p_i + t)^2`` over B's wall points ``p_i`` that land in A's
    known area within ``truncation`` of a wall (a trimmed least-squares fit on the
    distance field, the smooth counterpart of the correlative matching of Olson 2009);
    the residual's Jacobian is ``grad d_A . [I, R' p_i]``. Sub-cell accurate because the
    field is interpolated bilinearly.

    Parameters
    ----------
    a, b : GridLevel
        Levels of the same resolution.
    pose : (x, y, theta)
        Starting transform in the map frames.
    truncation : float
        Metres.
    config : GridRegistrationConfig

    Returns
    -------
    (x, y, theta)
        The refined map-frame transform (the start when too few points take part).
    """
    points = b.walls
    if points.shape[0] > config.refine_points:
        points = points[:: math.ceil(points.shape[0] / config.refine_points)]
    if points.shape[0] < 3 or not np.isfinite(a.distance).any():
        return pose
    local = np.asarray(level_pose(a, b, pose), dtype=np.float64)
    for _ in range(config.refine_iterations):
        c, s = math.cos(local[2]), math.sin(local[2])
        rot = np.array([[c, -s], [s, c]])
        moved = points @ rot.T + local[:2]
        # distance, d/dx and d/dy at every point in one lookup
        sampled = _sample_fields(a.fields, _bilinear(a, moved))
        d = sampled[:, 0]
        use = (d < truncation) & inside_known(a, moved)
        if int(use.sum()) < 3:
            break
        g = sampled[use, 1:]
        p = points[use]
        dtheta = np.column_stack([-s * p[:, 0] - c * p[:, 1], c * p[:, 0] - s * p[:, 1]])
        jac = np.column_stack([g[:, 0], g[:, 1], np.sum(g * dtheta, axis=1)])
        res = d[use]
        hessian = jac.T @ jac + 1e-6 * np.eye(3)
        step = -np.linalg.solve(hessian, jac.T @ res)
        local = local + step
        if abs(step[0]) + abs(step[1]) < 1e-4 and abs(step[2]) < 1e-5:
            break
    return map_pose(a, b, (float(local[0]), float(local[1]), float(local[2])))


def counts_at(
    a: GridLevel, b: GridLevel, pose: Pose
) -> tuple[float, float, float, NDArray[np.float64]]:
    """Wall tests of one map-frame transform (B into A), the mean of both directions.

    B's walls are tested against A and A's against B; the two see the same walls, so
    they are averaged rather than added (on the scale of :func:`shift_counts`).

    Returns
    -------
    agree, free, tested : float
        Wall cells (scaled back to all cells when the points were subsampled).
    centre : ndarray of shape (2,)
        Mean of B's tested wall points in A's map frame (the centre of the overlap);
        NaN when none was tested.
    """
    local = level_pose(a, b, pose)
    totals = [0.0, 0.0, 0.0]
    centre = np.full(2, np.nan)
    for src, dst, transform in ((b, a, local), (a, b, invert(local))):
        if src.walls.shape[0] == 0:
            continue
        moved = transform_points(transform, src.walls)
        col = np.rint(moved[:, 0] / dst.resolution).astype(np.int64)
        row = np.rint(moved[:, 1] / dst.resolution).astype(np.int64)
        h, w = dst.shape
        inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        row, col = row[inside], col[inside]
        known = dst.known[row, col]
        scale = src.wall_count / src.walls.shape[0]
        totals[0] += scale * float(np.sum(dst.near[row, col]))
        totals[1] += scale * float(np.sum(dst.free[row, col]))
        totals[2] += scale * float(np.sum(known))
        if src is b and known.any():
            centre = transform_points(a.frame, moved[inside][known]).mean(axis=0)
    return totals[0] / 2.0, totals[1] / 2.0, totals[2] / 2.0, centre


def counts_many(
    a: GridLevel, b: GridLevel, poses: list[Pose]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """:func:`counts_at`'s wall tests for many transforms at once (without the centres).

    Each transform's points are moved as :func:`counts_at` moves them and the counts are
    summed in the same order, so every entry is the float :func:`counts_at` returns.

    Parameters
    ----------
    a, b : GridLevel
        Levels of the same resolution.
    poses : list of (x, y, theta)
        Map-frame transforms, B into A.

    Returns
    -------
    agree, free, tested : ndarray of shape (len(poses),), float64
    """
    totals = np.zeros((3, len(poses)))
    if not poses:
        return totals[0], totals[1], totals[2]
    local = [level_pose(a, b, pose) for pose in poses]
    for src, dst, transforms in ((b, a, local), (a, b, [invert(t) for t in local])):
        if src.walls.shape[0] == 0:
            continue
        h, w = dst.shape
        scale = src.wall_count / src.walls.shape[0]
        # _COUNT_BLOCK transforms at a time: the moved points of all of them would be
        # (transforms x points x 2) floats, 60 MB for 300 peaks of a large map
        for first in range(0, len(transforms), _COUNT_BLOCK):
            block = slice(first, first + _COUNT_BLOCK)
            moved = np.stack([transform_points(t, src.walls) for t in transforms[block]])
            col = np.rint(moved[:, :, 0] / dst.resolution).astype(np.int64)
            row = np.rint(moved[:, :, 1] / dst.resolution).astype(np.int64)
            inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
            flat = np.where(inside, row * w + col, 0)
            for k, layer in enumerate((dst.near, dst.free, dst.known)):
                hits = np.count_nonzero(layer.ravel()[flat] & inside, axis=1)
                totals[k, block] += scale * hits.astype(np.float64)
    return totals[0] / 2.0, totals[1] / 2.0, totals[2] / 2.0
