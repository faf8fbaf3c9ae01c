"""Occupancy-grid quality against an ideal map: map score, correlation, path errors (ConForM)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from merging.errors import MergingError

__all__ = [
    "PathErrors",
    "QualityError",
    "correlation",
    "map_score",
    "mean_squared_error",
    "path_errors",
    "probability_from_cells",
    "resample_grid",
]

FloatGrid = NDArray[np.float64]
BoolGrid = NDArray[np.bool_]


class QualityError(MergingError):
    """Grids given to a quality measure do not fit together (the message says how)."""


def probability_from_cells(cells: NDArray[np.integer]) -> FloatGrid:
    """nav_msgs cells (-1 unknown, 0..100 percent) to probabilities, NaN where unknown.

    Parameters
    ----------
    cells : ndarray of shape (H, W), integer

    Returns
    -------
    ndarray of shape (H, W), float64
    """
    arr = np.asarray(cells)
    if arr.ndim != 2:
        raise QualityError(f"cells must be 2-D, got shape {arr.shape}")
    p = arr.astype(np.float64) / 100.0
    p[arr < 0] = np.nan
    return p


def _check(estimated: FloatGrid, truth: BoolGrid, mask: BoolGrid | None) -> BoolGrid:
    if estimated.ndim != 2 or estimated.shape != truth.shape:
        raise QualityError(
            f"estimated grid {estimated.shape} and true grid {truth.shape} must be 2-D and "
            "of equal shape (resample first)"
        )
    if mask is None:
        return np.ones(truth.shape, dtype=bool)
    if mask.shape != truth.shape:
        raise QualityError(f"mask {mask.shape} does not match the grids {truth.shape}")
    return np.asarray(mask, dtype=bool)


def map_score(
    estimated: FloatGrid,
    truth: BoolGrid,
    *,
    mask: BoolGrid | None = None,
    occupied_only: bool = False,
    floor: float = 0.005,
) -> float:
    """Map score after Martin and Moravec (1996): the mean log2 match with the ideal map.

    Each cell contributes ``1 + log2(p * i + (1 - p) * (1 - i))``, where p is the map's
    occupancy probability and i the ideal map's (1 occupied, 0 free): the match score of
    evidence grids Martin and Moravec use to compare a map with an ideal one. A cell that
    is right with certainty scores 1, an unknown cell (p = 0.5) scores 0, and a confident
    error scores far below 0. The ConForM report §5.1 names the measure ("Map Score") and, on the
    truly occupied cells only, "Map Score of Occupied Cells", without giving a formula.

    Parameters
    ----------
    estimated : ndarray of shape (H, W), float
        Occupancy probability per cell, NaN unknown (counted as 0.5).
    truth : ndarray of shape (H, W), bool
        True where the world is occupied.
    mask : ndarray of shape (H, W), bool, optional
        Cells to evaluate (all when omitted).
    occupied_only : bool
        Evaluate only cells that are truly occupied (the ConForM report's second map score).
    floor : float
        Probabilities are clipped to [floor, 1 - floor] so that a single cell cannot
        score minus infinity (0.005: half of the 1 % step of nav_msgs cells).

    Returns
    -------
    float
        At most 1, higher is better; NaN if no cell is evaluated.
    """
    sel = _check(estimated, truth, mask)
    if occupied_only:
        sel = sel & truth
    if not sel.any():
        return math.nan
    if not 0.0 < floor < 0.5:
        raise QualityError(f"floor must be in (0, 0.5), got {floor}")
    p = np.clip(np.where(np.isnan(estimated[sel]), 0.5, estimated[sel]), floor, 1.0 - floor)
    ideal = truth[sel]
    agree = np.where(ideal, p, 1.0 - p)
    return float(np.mean(1.0 + np.log2(agree)))


def mean_squared_error(
    estimated: FloatGrid, truth: BoolGrid, *, mask: BoolGrid | None = None
) -> float:
    """Mean squared difference between cell probabilities and the ideal map (0 is perfect).

    The squared-difference form of a map-to-ideal-map comparison; unknown cells count as
    0.5 (an error of 0.25).

    Parameters
    ----------
    estimated : ndarray of shape (H, W), float
    truth : ndarray of shape (H, W), bool
    mask : ndarray of shape (H, W), bool, optional

    Returns
    -------
    float
        In [0, 1]; NaN if no cell is evaluated.
    """
    sel = _check(estimated, truth, mask)
    if not sel.any():
        return math.nan
    p = np.where(np.isnan(estimated[sel]), 0.5, estimated[sel])
    return float(np.mean((p - truth[sel].astype(np.float64)) ** 2))


def correlation(estimated: FloatGrid, truth: BoolGrid, *, mask: BoolGrid | None = None) -> float:
    """Baron's (1981) cross-correlation coefficient between a map and the ideal map.

    The ConForM report §5.1 benchmark 1: the normalised cross-correlation (Pearson coefficient) of
    cell values, ``sum((p - mean p)(i - mean i)) / sqrt(sum (p - mean p)^2 sum (i - mean i)^2)``
    over the evaluated cells, unknown cells counting as 0.5.

    Parameters
    ----------
    estimated : ndarray of shape (H, W), float
        Occupancy probability per cell, NaN unknown.
    truth : ndarray of shape (H, W), bool
    mask : ndarray of shape (H, W), bool, optional

    Returns
    -------
    float
        In [-1, 1]; NaN when either map is constant over the evaluated cells.
    """
    sel = _check(estimated, truth, mask)
    p = np.where(np.isnan(estimated[sel]), 0.5, estimated[sel])
    ideal = truth[sel].astype(np.float64)
    if p.size < 2:
        return math.nan
    dp = p - p.mean()
    di = ideal - ideal.mean()
    denom = math.sqrt(float(np.sum(dp * dp)) * float(np.sum(di * di)))
    if denom == 0.0:
        return math.nan
    return float(np.sum(dp * di) / denom)


@dataclass(frozen=True)
class PathErrors:
    """Result of :func:`path_errors`.

    Attributes
    ----------
    false_positive_rate : float
        Share of the paths planned on the estimated map that cross a truly blocked cell
        ("paths created in the generated map would cause the robot to collide", the ConForM report).
        NaN when no path could be planned.
    false_negative_rate : float
        Share of the truly possible paths that cannot be planned on the estimated map
        ("the robot should be able to plan a path ... but cannot", the ConForM report). NaN when no
        true path was sampled.
    planned : int
        Paths planned on the estimated map.
    possible : int
        Pairs that the true map connects.
    """

    false_positive_rate: float
    false_negative_rate: float
    planned: int
    possible: int


def _dilate(mask: BoolGrid, radius: int) -> BoolGrid:
    """Binary dilation by a (2r+1)-square, numpy only."""
    out = mask.copy()
    for _ in range(radius):
        grown = out.copy()
        grown[1:, :] |= out[:-1, :]
        grown[:-1, :] |= out[1:, :]
        grown[:, 1:] |= out[:, :-1]
        grown[:, :-1] |= out[:, 1:]
        out = grown
    return out


def _bfs(passable: BoolGrid, source: tuple[int, int]) -> NDArray[np.int32]:
    """4-connected breadth-first distances from source over passable cells; -1 unreachable.

    Vectorised as a wavefront: every step dilates the frontier by one cell.
    """
    dist = np.full(passable.shape, -1, dtype=np.int32)
    if not passable[source]:
        return dist
    frontier = np.zeros(passable.shape, dtype=bool)
    frontier[source] = True
    dist[source] = 0
    step = 0
    while frontier.any():
        step += 1
        grown = np.zeros_like(frontier)
        grown[1:, :] |= frontier[:-1, :]
        grown[:-1, :] |= frontier[1:, :]
        grown[:, 1:] |= frontier[:, :-1]
        grown[:, :-1] |= frontier[:, 1:]
        frontier = grown & passable & (dist < 0)
        dist[frontier] = step
    return dist


def _path_hits(dist: NDArray[np.int32], target: tuple[int, int], blocked: BoolGrid) -> bool:
    """Walk back from target down the distance field; True if the path touches blocked."""
    h, w = dist.shape
    r, c = target
    if blocked[r, c]:
        return True
    while dist[r, c] > 0:
        d = dist[r, c]
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            rr, cc = r + dr, c + dc
            if 0 <= rr < h and 0 <= cc < w and dist[rr, cc] == d - 1:
                r, c = rr, cc
                break
        if blocked[r, c]:
            return True
    return False


def path_errors(
    estimated: FloatGrid,
    truth: BoolGrid,
    *,
    rng: np.random.Generator | int | None = None,
    sources: int = 8,
    targets: int = 8,
    free_threshold: float = 0.35,
    clearance: int = 0,
    mask: BoolGrid | None = None,
) -> PathErrors:
    """Path-based false positives and negatives of a map (the ConForM report §5.1, benchmark 4).

    Pairs of cells are drawn from the truly free cells (inside ``mask``). For each pair a
    shortest 4-connected path is planned on the estimated map, where a cell is passable
    when it is known and its probability is below ``free_threshold``. A planned path that
    crosses a truly occupied cell is a false positive; a pair that the true map connects
    but the estimated map does not is a false negative.

    Parameters
    ----------
    estimated : ndarray of shape (H, W), float
        Occupancy probability per cell, NaN unknown (never passable).
    truth : ndarray of shape (H, W), bool
        True where the world is occupied.
    rng : numpy Generator, int or None
        Draws the pairs.
    sources, targets : int
        Number of start cells, and of goal cells per start (paths = sources x targets).
    free_threshold : float
        Cells of the estimated map below this probability are passable.
    clearance : int
        Occupied cells of both maps are grown by this many cells first (robot radius).
    mask : ndarray of shape (H, W), bool, optional
        Where start and goal cells may be drawn (e.g. the area the robot explored).

    Returns
    -------
    PathErrors
    """
    sel = _check(estimated, truth, mask)
    gen = np.random.default_rng(rng)
    blocked_true = _dilate(np.asarray(truth, dtype=bool), clearance)
    est_free = ~np.isnan(estimated) & (np.nan_to_num(estimated, nan=1.0) < free_threshold)
    est_blocked = _dilate(~est_free, clearance)
    passable_est = ~est_blocked
    candidates = np.argwhere(sel & ~blocked_true)
    if candidates.shape[0] < 2:
        return PathErrors(math.nan, math.nan, 0, 0)
    planned = false_pos = possible = false_neg = 0
    for _ in range(sources):
        src = tuple(int(v) for v in candidates[gen.integers(candidates.shape[0])])
        source = (src[0], src[1])
        dist_true = _bfs(~blocked_true, source)
        dist_est = _bfs(passable_est, source)
        for _ in range(targets):
            tgt = candidates[gen.integers(candidates.shape[0])]
            target = (int(tgt[0]), int(tgt[1]))
            if target == source:
                continue
            if dist_true[target] >= 0:
                possible += 1
                if dist_est[target] < 0:
                    false_neg += 1
            if dist_est[target] >= 0:
                planned += 1
                if _path_hits(dist_est, target, blocked_true):
                    false_pos += 1
    fp = false_pos / planned if planned else math.nan
    fn = false_neg / possible if possible else math.nan
    return PathErrors(fp, fn, planned, possible)


def resample_grid(
    values: FloatGrid,
    resolution: float,
    origin: tuple[float, float, float],
    shape: tuple[int, int],
    target_resolution: float,
    target_origin: tuple[float, float],
) -> FloatGrid:
    """Nearest-neighbour resampling of a grid into another frame's grid.

    Parameters
    ----------
    values : ndarray of shape (h, w), float
        Source cells (NaN unknown); row r is y, column c is x of the source grid.
    resolution : float
        Source cell edge, metres.
    origin : tuple of float
        (x, y, theta): pose of the source cell (0, 0)'s corner in the target frame.
    shape : tuple of int
        (H, W) of the target grid.
    target_resolution : float
        Target cell edge, metres.
    target_origin : tuple of float
        (x, y) of the target cell (0, 0)'s corner in the target frame (axis-aligned).

    Returns
    -------
    ndarray of shape (H, W), float64
        Source value at each target cell centre, NaN outside the source grid.
    """
    src = np.asarray(values, dtype=np.float64)
    if src.ndim != 2:
        raise QualityError(f"values must be 2-D, got shape {src.shape}")
    if resolution <= 0 or target_resolution <= 0:
        raise QualityError("resolutions must be positive")
    h, w = shape
    rows, cols = np.mgrid[0:h, 0:w]
    x = target_origin[0] + (cols + 0.5) * target_resolution
    y = target_origin[1] + (rows + 0.5) * target_resolution
    ox, oy, th = origin
    c, s = math.cos(th), math.sin(th)
    dx, dy = x - ox, y - oy
    u = (c * dx + s * dy) / resolution
    v = (-s * dx + c * dy) / resolution
    j = np.floor(u).astype(np.int64)
    i = np.floor(v).astype(np.int64)
    inside = (i >= 0) & (i < src.shape[0]) & (j >= 0) & (j < src.shape[1])
    out = np.full((h, w), np.nan)
    out[inside] = src[i[inside], j[inside]]
    return out
