"""Grids into a common frame: resampling, log-odds fusion, and the acceptance index."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.special import expit, logit

from merging.errors import MergingError
from schemas import MAX_GRID_CELLS, MAX_GRID_SIDE, OccupancyGrid, Pose2D
from schemas.geometry import Pose, compose, invert, transform_points

__all__ = [
    "FREE_BELOW",
    "OCCUPIED_ABOVE",
    "OverlayLayer",
    "WallLayers",
    "acceptance_index",
    "fuse_grids",
    "fuse_grids_with_layers",
    "known_box",
    "log_odds",
    "overlay_layer",
    "probability_percent",
    "wall_agreement",
    "wall_layers",
]

FREE_BELOW = 35
"""Cells below this percentage count as free when grids are compared."""
OCCUPIED_ABOVE = 65
"""Cells above this percentage count as occupied when grids are compared."""

_P_CLIP = 0.02  # keep log-odds finite: one robot's 0 % never outvotes everything else
_MAX_ACCEPTANCE_SAMPLES = 200_000


def log_odds(cells: NDArray[np.int8]) -> NDArray[np.float64]:
    """Log-odds of occupancy, ``l = log(p / (1 - p))`` (Bayes' rule; Thrun and Bücken 1996).

    Parameters
    ----------
    cells : ndarray of int8
        -1 unknown or 0..100 percent.

    Returns
    -------
    ndarray of float64, same shape
        0 (p = 0.5) for unknown cells.
    """
    p = np.clip(cells.astype(np.float64) / 100.0, _P_CLIP, 1.0 - _P_CLIP)
    out: NDArray[np.float64] = logit(p)
    out[cells < 0] = 0.0
    return out


_CELL_VALUES = np.arange(-1, 101, dtype=np.int8)
_LOG_ODDS_OF_VALUE = log_odds(_CELL_VALUES)
"""``log_odds`` of every wire value -1..100 (entry ``v + 1``): a lookup gives the same
floats as computing each cell (the same element-wise operations on the same inputs)."""


def _log_odds_lookup(cells: NDArray[np.int8]) -> NDArray[np.float64]:
    """:func:`log_odds` of wire cells (-1..100) by table lookup, bit for bit."""
    out: NDArray[np.float64] = _LOG_ODDS_OF_VALUE[cells.astype(np.intp) + 1]
    return out


def known_box(cells: NDArray[np.int8]) -> tuple[int, int, int, int] | None:
    """The smallest window holding every known cell of a grid.

    Parameters
    ----------
    cells : ndarray of shape (H, W), int8
        -1 unknown or 0..100 percent.

    Returns
    -------
    (r0, r1, c0, c1) or None
        Rows ``r0:r1`` and columns ``c0:c1``, cells; None when no cell is known.
    """
    known = cells >= 0
    rows = np.flatnonzero(known.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(known.any(axis=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def probability_percent(logodds: NDArray[np.float64]) -> NDArray[np.int8]:
    """Inverse of :func:`log_odds`: ``p = 1 / (1 + exp(-l))``, as 0..100 int8."""
    p: NDArray[np.float64] = expit(logodds)
    return np.rint(100.0 * p).astype(np.int8)


def _grid_pose(grid: OccupancyGrid) -> Pose:
    return (grid.origin.x, grid.origin.y, grid.origin.theta)


def _corners(
    grid: OccupancyGrid, pose: Pose, box: tuple[int, int, int, int] | None = None
) -> NDArray[np.float64]:
    """The grid's four corners in the target frame, given the pose of its map frame.

    With ``box`` (rows r0:r1, columns c0:c1), the corners of that window of cells.
    """
    r0, r1, c0, c1 = (0, grid.height, 0, grid.width) if box is None else box
    res = grid.resolution
    x0, x1, y0, y1 = c0 * res, c1 * res, r0 * res, r1 * res
    local = np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]])
    return transform_points(compose(pose, _grid_pose(grid)), local)


def _sample(
    grid: OccupancyGrid, pose: Pose, points: NDArray[np.float64]
) -> tuple[NDArray[np.bool_], NDArray[np.int64], NDArray[np.int64]]:
    """Nearest cell of ``grid`` under each target-frame point; mask of points inside."""
    to_grid = invert(compose(pose, _grid_pose(grid)))
    local = transform_points(to_grid, points) / grid.resolution
    col = np.floor(local[:, 0]).astype(np.int64)
    row = np.floor(local[:, 1]).astype(np.int64)
    inside = (col >= 0) & (col < grid.width) & (row >= 0) & (row < grid.height)
    return inside, row, col


@dataclass(frozen=True)
class _Frame:
    resolution: float
    x0: float
    y0: float
    width: int
    height: int

    @property
    def col0(self) -> int:
        """Lattice column of the frame's first column (``x0 = col0 * resolution``)."""
        return round(self.x0 / self.resolution)

    @property
    def row0(self) -> int:
        """Lattice row of the frame's first row (``y0 = row0 * resolution``)."""
        return round(self.y0 / self.resolution)


def _resample_window(
    grid: OccupancyGrid, pose: Pose, frame: _Frame, r0: int, c0: int, shape: tuple[int, int]
) -> NDArray[np.int8]:
    """Nearest source cell under every cell of a target window (scipy affine_transform).

    Target cell (r0 + i, c0 + j) has its centre at p = (x0 + (c0 + j + 0.5) R,
    y0 + (r0 + i + 0.5) R); in the source grid's frame q = R(-theta) (p - t), and its
    source cell is floor(q / r_s). That map is affine in (i, j), so scipy evaluates it in C
    with nearest-neighbour (order 0) lookup; -1 outside the source grid.
    """
    tx, ty, theta = compose(pose, _grid_pose(grid))
    c, s = math.cos(theta), math.sin(theta)
    k = frame.resolution / grid.resolution
    ax = frame.x0 + (c0 + 0.5) * frame.resolution - tx
    ay = frame.y0 + (r0 + 0.5) * frame.resolution - ty
    matrix = np.array([[c * k, -s * k], [s * k, c * k]])
    # order 0 rounds the input coordinate; shifting by half a cell turns that into floor.
    offset = np.array(
        [(-s * ax + c * ay) / grid.resolution - 0.5, (c * ax + s * ay) / grid.resolution - 0.5]
    )
    out: NDArray[np.int8] = ndimage.affine_transform(
        grid.to_array(), matrix, offset, output_shape=shape, order=0, mode="constant", cval=-1
    )
    return out


def _target_frame(
    layers: Sequence[tuple[OccupancyGrid, Pose]], resolution: float | None, max_cells: int
) -> _Frame:
    corners = np.vstack([_corners(grid, pose) for grid, pose in layers])
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    res = min(g.resolution for g, _ in layers) if resolution is None else resolution
    if res <= 0:
        raise MergingError(f"resolution must be > 0 metres per cell, got {res}")
    cap = min(max_cells, MAX_GRID_CELLS)
    while True:
        x0 = math.floor(lo[0] / res) * res
        y0 = math.floor(lo[1] / res) * res
        width = max(1, math.ceil((hi[0] - x0) / res))
        height = max(1, math.ceil((hi[1] - y0) / res))
        if width * height <= cap and max(width, height) <= MAX_GRID_SIDE:
            break
        # Coarsen by the larger of the two excesses (plus a little for the rounding).
        over_cells = math.sqrt(width * height / cap)
        over_side = max(width, height) / MAX_GRID_SIDE
        res *= max(over_cells, over_side, 1.0) * 1.01
    return _Frame(res, x0, y0, width, height)


@dataclass(frozen=True)
class OverlayLayer:
    """One robot's grid resampled onto the overlay lattice, in log-odds.

    The lattice has cells ``resolution`` metres square with cell (i, j) covering
    ``[j R, (j + 1) R) x [i R, (i + 1) R)`` of the target frame, whatever the merged
    grid's extent: a layer depends only on its grid, its pose and the resolution, so a
    merge after one robot posted resamples that robot's grid and re-sums the others'
    (:func:`fuse_layers`), the same sum the full overlay computes.

    Attributes
    ----------
    grid : OccupancyGrid
        The source grid.
    pose : (x, y, theta)
        Pose of its map frame in the target frame.
    resolution : float
        Lattice metres per cell.
    row0, col0 : int
        Lattice row and column of the window's cell (0, 0). The window is the lattice
        cells under the grid's known cells (:func:`known_box`; the whole grid when none
        is known): outside it the layer would be unknown everywhere.
    logodds : ndarray of shape (h, w), float64
        :func:`log_odds` of the resampled cells (0 where unknown).
    known : ndarray of shape (h, w), bool
        Cells the grid observed.
    """

    grid: OccupancyGrid
    pose: Pose
    resolution: float
    row0: int
    col0: int
    logodds: NDArray[np.float64]
    known: NDArray[np.bool_]


def overlay_layer(
    grid: OccupancyGrid, pose: Pose, resolution: float, reuse: OverlayLayer | None = None
) -> OverlayLayer | None:
    """Resample one grid onto the overlay lattice (nearest cell).

    Parameters
    ----------
    grid : OccupancyGrid
    pose : (x, y, theta)
        Pose of the grid's map frame in the target frame.
    resolution : float
        Lattice metres per cell.
    reuse : OverlayLayer, optional
        The last layer of this robot: returned as it is when the grid is equal, the pose
        identical and the resolution the same (the result would be the same arrays).

    Returns
    -------
    OverlayLayer or None
        None when the grid covers no lattice cell.
    """
    if (
        reuse is not None
        and reuse.resolution == resolution
        and reuse.pose == pose
        and (reuse.grid is grid or reuse.grid == grid)
    ):
        return reuse
    # only the window of known cells is resampled: every lattice cell outside it would
    # read an unknown cell (a large ROS map is mostly unknown), which the fusion skips
    corners = _corners(grid, pose, known_box(grid.to_array()))
    c0 = math.floor(corners[:, 0].min() / resolution)
    c1 = math.ceil(corners[:, 0].max() / resolution)
    r0 = math.floor(corners[:, 1].min() / resolution)
    r1 = math.ceil(corners[:, 1].max() / resolution)
    if c1 <= c0 or r1 <= r0:
        return None
    lattice = _Frame(resolution, 0.0, 0.0, c1, r1)
    values = _resample_window(grid, pose, lattice, r0, c0, (r1 - r0, c1 - c0))
    return OverlayLayer(grid, pose, resolution, r0, c0, _log_odds_lookup(values), values >= 0)


def _clipped(
    layer: OverlayLayer, frame: _Frame
) -> tuple[tuple[slice, slice], tuple[slice, slice]] | None:
    """(frame window, layer window) slices of a layer inside the frame, or None."""
    h, w = layer.logodds.shape
    top, left = layer.row0 - frame.row0, layer.col0 - frame.col0
    r0, r1 = max(0, top), min(frame.height, top + h)
    c0, c1 = max(0, left), min(frame.width, left + w)
    if r1 <= r0 or c1 <= c0:
        return None
    return (
        (slice(r0, r1), slice(c0, c1)),
        (slice(r0 - top, r1 - top), slice(c0 - left, c1 - left)),
    )


def _fuse_layers(layers: Sequence[OverlayLayer], frame: _Frame) -> OccupancyGrid:
    """Sum resampled layers' log-odds in ``frame`` (see :func:`fuse_grids`)."""
    windows = [(layer, _clipped(layer, frame)) for layer in layers]
    placed = [(layer, w) for layer, w in windows if w is not None]
    cells = np.full((frame.height, frame.width), -1, dtype=np.int8)
    if placed:
        # the sums run over the union of the layers' windows only; every other cell is
        # unseen (-1)
        r0 = min(w[0][0].start for _, w in placed)
        r1 = max(w[0][0].stop for _, w in placed)
        c0 = min(w[0][1].start for _, w in placed)
        c1 = max(w[0][1].stop for _, w in placed)
        total = np.zeros((r1 - r0, c1 - c0))
        seen = np.zeros((r1 - r0, c1 - c0), dtype=bool)
        for layer, ((rows, cols), mine) in placed:
            out = (
                slice(rows.start - r0, rows.stop - r0),
                slice(cols.start - c0, cols.stop - c0),
            )
            total[out] += layer.logodds[mine]
            seen[out] |= layer.known[mine]
        cells[r0:r1, c0:c1][seen] = probability_percent(total[seen])
    return OccupancyGrid.from_array(
        cells, frame.resolution, Pose2D(x=frame.x0, y=frame.y0, theta=0.0)
    )


def fuse_grids(
    layers: Sequence[tuple[OccupancyGrid, Pose]],
    resolution: float | None = None,
    max_cells: int = 16_000_000,
    *,
    reuse: Sequence[OverlayLayer | None] | None = None,
) -> OccupancyGrid | None:
    """Overlay several robots' grids in one frame and fuse them in log-odds.

    Each robot's grid is resampled (nearest cell) onto a lattice of axis-aligned cells
    (:func:`overlay_layer`), inside a grid covering all of them; the log-odds of the
    robots that observed a cell are summed, which is Bayes' rule for independent
    observations with a 0.5 prior (Thrun and Bücken 1996, "Grid integration"; the CRS
    report's log-odds form). Cells no robot observed stay -1.

    Parameters
    ----------
    layers : sequence of (OccupancyGrid, (x, y, theta))
        Each grid and the pose of its map frame in the target frame.
    resolution : float, optional
        Output metres per cell; the finest input resolution when omitted.
    max_cells : int
        The resolution is coarsened until the output has at most this many cells (and
        never more than the wire limits ``MAX_GRID_CELLS`` and ``MAX_GRID_SIDE``).
    reuse : sequence of OverlayLayer or None, optional
        Per layer, the same robot's layer from the last overlay: kept when its grid, pose
        and resolution are unchanged (:func:`overlay_layer`), so the result is the one
        a full overlay gives.

    Returns
    -------
    OccupancyGrid or None
        None when there are no layers. Origin = bottom-left corner, theta 0.
    """
    grid, _ = fuse_grids_with_layers(layers, resolution, max_cells, reuse=reuse)
    return grid


def fuse_grids_with_layers(
    layers: Sequence[tuple[OccupancyGrid, Pose]],
    resolution: float | None = None,
    max_cells: int = 16_000_000,
    *,
    reuse: Sequence[OverlayLayer | None] | None = None,
) -> tuple[OccupancyGrid | None, list[OverlayLayer | None]]:
    """:func:`fuse_grids`, also returning the resampled layers (one per input, None for a
    grid that covers no cell) to pass as ``reuse`` next time."""
    if not layers:
        return None, []
    frame = _target_frame(layers, resolution, max_cells)
    previous = list(reuse) if reuse is not None else [None] * len(layers)
    if len(previous) != len(layers):
        raise MergingError(f"{len(previous)} layers to reuse for {len(layers)} grids")
    resampled = [
        overlay_layer(grid, pose, frame.resolution, old)
        for (grid, pose), old in zip(layers, previous, strict=True)
    ]
    kept = [layer for layer in resampled if layer is not None]
    return _fuse_layers(kept, frame), resampled


def acceptance_index(
    grid_a: OccupancyGrid,
    grid_b: OccupancyGrid,
    pose_b_in_a: Pose,
    resolution: float = 0.2,
    tolerance: float = 0.3,
    min_cells: int = 200,
) -> float | None:
    """Agreement of two grids under a transform (Birk and Carpin's acceptance index).

    ``agree / (agree + disagree)`` over cells known in both (Birk and Carpin, "Merging
    occupancy grid maps from multiple robots", Proc. IEEE 94(7), 2006). Here a cell of B
    taken as occupied agrees when A has an occupied cell within ``tolerance`` and
    disagrees when A is free there with no occupied cell within ``tolerance``; a free
    cell of B agrees with a free cell of A and disagrees with an occupied cell of A that
    has no free cell within ``tolerance``. The tolerance absorbs the few decimetres by
    which drifting odometry bends one map against the other.

    Parameters
    ----------
    grid_a, grid_b : OccupancyGrid
    pose_b_in_a : (x, y, theta)
        Pose of B's map frame in A's map frame.
    resolution : float
        Spacing of the samples taken from B, metres (B's cells are subsampled to it).
    tolerance : float
        Metres.
    min_cells : int
        Fewer overlapping known cells than this gives None (no evidence either way).

    Returns
    -------
    float or None
        0..1, or None when the grids barely overlap.
    """
    a = grid_a.to_array()
    b = grid_b.to_array()
    a_free = (a >= 0) & (a < FREE_BELOW)
    a_occ = a > OCCUPIED_ABOVE
    size = 2 * max(1, round(tolerance / grid_a.resolution)) + 1
    a_occ_near = ndimage.maximum_filter(a_occ, size=size)
    a_free_near = ndimage.maximum_filter(a_free, size=size)

    stride = max(1, round(resolution / grid_b.resolution))
    rows, cols = np.nonzero(b[::stride, ::stride] >= 0)
    rows, cols = rows * stride, cols * stride
    if rows.size > _MAX_ACCEPTANCE_SAMPLES:
        step = math.ceil(rows.size / _MAX_ACCEPTANCE_SAMPLES)
        rows, cols = rows[::step], cols[::step]
    values = b[rows, cols]
    local = np.column_stack([(cols + 0.5) * grid_b.resolution, (rows + 0.5) * grid_b.resolution])
    points = transform_points(compose(pose_b_in_a, _grid_pose(grid_b)), local)
    inside, ra, ca = _sample(grid_a, (0.0, 0.0, 0.0), points)
    values, ra, ca = values[inside], ra[inside], ca[inside]
    b_occ = values > OCCUPIED_ABOVE
    b_free = values < FREE_BELOW
    agree = int(np.sum(b_occ & a_occ_near[ra, ca]) + np.sum(b_free & a_free[ra, ca]))
    disagree = int(
        np.sum(b_occ & a_free[ra, ca] & ~a_occ_near[ra, ca])
        + np.sum(b_free & a_occ[ra, ca] & ~a_free_near[ra, ca])
    )
    if agree + disagree < min_cells:
        return None
    return agree / (agree + disagree)


@dataclass(frozen=True)
class WallLayers:
    """One robot's grid prepared for :func:`wall_agreement` (computed once per merge).

    Attributes
    ----------
    grid : OccupancyGrid
    free : ndarray of shape (h, w), bool
        Cells below ``FREE_BELOW`` percent, over the window of the grid's cells that
        starts at (``row0``, ``col0``).
    near_wall : ndarray of shape (h, w), bool
        Cells within the tolerance of a cell above ``OCCUPIED_ABOVE`` percent, same window.
    walls : ndarray of shape (n, 2)
        Centres of the occupied cells in the robot's map frame, metres (at most
        ``max_points``, evenly subsampled).
    row0, col0 : int
        The grid cell of the windows' cell (0, 0). The window is the grid's known cells
        widened by the tolerance: outside it no cell is free or near a wall.
    """

    grid: OccupancyGrid
    free: NDArray[np.bool_]
    near_wall: NDArray[np.bool_]
    walls: NDArray[np.float64]
    row0: int = 0
    col0: int = 0


def wall_layers(
    grid: OccupancyGrid, tolerance: float = 0.3, max_points: int = 20_000
) -> WallLayers:
    """Prepare a grid for :func:`wall_agreement`.

    Parameters
    ----------
    grid : OccupancyGrid
    tolerance : float
        Metres by which walls are widened (drifting maps bend by a few decimetres).
    max_points : int
        Most wall cells kept for testing against other grids.

    Returns
    -------
    WallLayers
    """
    size = 2 * max(1, round(tolerance / grid.resolution)) + 1
    full = grid.to_array()
    box = known_box(full)
    r0, c0 = 0, 0
    cells = full
    if box is not None:
        # the known cells widened by the filter's reach: the maximum filter sees the same
        # neighbourhoods there (beyond the known cells nothing is occupied, and its
        # reflected border lies in the widening), and outside it nothing is near a wall
        reach = size // 2
        r0, c0 = max(box[0] - reach, 0), max(box[2] - reach, 0)
        r1, c1 = min(box[1] + reach, grid.height), min(box[3] + reach, grid.width)
        cells = full[r0:r1, c0:c1]
    occupied = cells > OCCUPIED_ABOVE
    near = ndimage.maximum_filter(occupied, size=size)
    rows, cols = np.nonzero(occupied)
    rows, cols = rows + r0, cols + c0
    if rows.size > max_points:
        step = math.ceil(rows.size / max_points)
        rows, cols = rows[::step], cols[::step]
    local = np.column_stack([(cols + 0.5) * grid.resolution, (rows + 0.5) * grid.resolution])
    walls = transform_points(_grid_pose(grid), local) if local.size else np.zeros((0, 2))
    return WallLayers(grid, (cells >= 0) & (cells < FREE_BELOW), near, walls, r0, c0)


def _wall_votes(target: WallLayers, walls_in_target: NDArray[np.float64]) -> tuple[int, int]:
    inside, row, col = _sample(target.grid, (0.0, 0.0, 0.0), walls_in_target)
    row, col = row[inside] - target.row0, col[inside] - target.col0
    h, w = target.near_wall.shape
    # a grid cell outside the window is neither near a wall nor free
    window = (row >= 0) & (row < h) & (col >= 0) & (col < w)
    row, col = row[window], col[window]
    agree = target.near_wall[row, col]
    disagree = target.free[row, col] & ~agree
    return int(agree.sum()), int(disagree.sum())


def wall_agreement(
    a: WallLayers, b: WallLayers, pose_b_in_a: Pose, min_cells: int = 100
) -> float | None:
    """Share of each robot's wall cells that meet the other's walls rather than its free space.

    An acceptance index (Birk and Carpin, "Merging occupancy grid maps from multiple
    robots", Proc. IEEE 94(7), 2006: agreeing / (agreeing + disagreeing) cells) counted on
    occupied cells only: a wall cell of one grid agrees when the other grid has a wall
    within the tolerance and disagrees when it lands in the other's free space. Free
    corridors laid on free corridors agree under almost any transform of an orthogonal
    building, so counting free cells too (:func:`acceptance_index`) hardly tells a right
    transform from a shifted one; walls do: in end-to-end runs right transforms scored
    0.8-0.9 and their rivals 0.3-0.56. Both directions are pooled.

    Parameters
    ----------
    a, b : WallLayers
    pose_b_in_a : (x, y, theta)
    min_cells : int
        Fewer tested wall cells than this gives None (the grids barely overlap).

    Returns
    -------
    float or None
        0..1.
    """
    agree_ab, disagree_ab = _wall_votes(a, transform_points(pose_b_in_a, b.walls))
    agree_ba, disagree_ba = _wall_votes(b, transform_points(invert(pose_b_in_a), a.walls))
    total = agree_ab + disagree_ab + agree_ba + disagree_ba
    if total < min_cells:
        return None
    return (agree_ab + agree_ba) / total
