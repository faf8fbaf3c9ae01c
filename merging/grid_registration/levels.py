"""One grid cropped to its known cells and pooled into the levels the registration works on."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from merging.grid_registration.config import GridRegistrationConfig
from schemas import OccupancyGrid
from schemas.geometry import Pose, compose

__all__ = ["GridLevel", "PreparedGrid", "prepare_grid"]


@dataclass(frozen=True)
class GridLevel:
    """One map on one pyramid level, in its *level frame*.

    The level frame has cell ``(i, j)``'s centre at ``(j * resolution, i * resolution)``;
    ``frame`` is that frame's pose in the robot's map frame.

    Attributes
    ----------
    resolution : float
        Metres per cell.
    frame : (x, y, theta)
        Pose of the level frame in the robot's map frame.
    occupied, free, known, near : ndarray of shape (H, W), bool
        Walls; free cells farther than the wall tolerance from any wall; cells with any
        information; cells within the wall tolerance of a wall.
    distance : ndarray of shape (H, W), float64
        Distance to the nearest wall, metres.
    gradient : (ndarray of shape (H, W), ndarray of shape (H, W))
        d distance / dy and d distance / dx (per metre), for the refinement.
    fields : ndarray of shape (H, W, 3), float64
        ``distance``, d distance / dx and d distance / dy side by side (``distance`` and
        ``gradient`` are views into it), so that the refinement reads all three at a
        point with one lookup.
    walls : ndarray of shape (n, 2), float64
        Wall cell centres in the level frame, metres (evenly subsampled).
    wall_count : int
        Wall cells before subsampling.
    """

    resolution: float
    frame: Pose
    occupied: NDArray[np.bool_]
    free: NDArray[np.bool_]
    known: NDArray[np.bool_]
    near: NDArray[np.bool_]
    distance: NDArray[np.float64]
    walls: NDArray[np.float64]
    wall_count: int
    gradient: tuple[NDArray[np.float64], NDArray[np.float64]]
    fields: NDArray[np.float64]

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` in cells."""
        return (int(self.occupied.shape[0]), int(self.occupied.shape[1]))


@dataclass(frozen=True)
class PreparedGrid:
    """A grid's coarse (search, evidence) and fine (refinement) levels."""

    coarse: GridLevel
    fine: GridLevel


def _pool_count(mask: NDArray[np.bool_], k: int) -> NDArray[np.int64]:
    """Number of true cells in each ``k x k`` block (the array is zero-padded)."""
    if k == 1:
        return mask.astype(np.int64)
    h, w = mask.shape
    ph, pw = -h % k, -w % k
    padded = np.pad(mask, ((0, ph), (0, pw)))
    blocks = padded.reshape((h + ph) // k, k, (w + pw) // k, k)
    return np.asarray(blocks.sum(axis=(1, 3), dtype=np.int64), dtype=np.int64)


def _level(
    occupied: NDArray[np.bool_],
    free: NDArray[np.bool_],
    known: NDArray[np.bool_],
    k: int,
    native: float,
    corner: Pose,
    config: GridRegistrationConfig,
) -> GridLevel:
    """Pool native masks by ``k`` (any wall makes a wall; free needs a free majority)."""
    occ_n = _pool_count(occupied, k)
    free_n = _pool_count(free, k)
    known_n = _pool_count(known, k)
    res = native * k
    occ = occ_n > 0
    distance = (
        np.asarray(ndimage.distance_transform_edt(~occ) * res, dtype=np.float64)
        if occ.any()
        else np.full(occ.shape, np.inf)
    )
    kn = known_n > 0
    near = (distance <= config.wall_tolerance + 1e-9) & kn
    fr = (free_n > 0) & (2 * free_n >= known_n) & ~near
    rows, cols = np.nonzero(occ)
    count = int(rows.size)
    if count > config.max_wall_points:
        step = math.ceil(count / config.max_wall_points)
        rows, cols = rows[::step], cols[::step]
    walls = np.column_stack([cols * res, rows * res]).astype(np.float64)
    frame = compose(corner, (res / 2.0, res / 2.0, 0.0))
    finite = np.minimum(distance, 1e3)
    gy, gx = np.gradient(finite, res)
    # one array holds the three fields; distance and gradient are views into it
    fields = np.stack([distance, gx, gy], axis=-1)
    distance, gx, gy = fields[:, :, 0], fields[:, :, 1], fields[:, :, 2]
    return GridLevel(res, frame, occ, fr, kn, near, distance, walls, count, (gy, gx), fields)


def _without_speckle(occupied: NDArray[np.bool_], min_cells: int) -> NDArray[np.bool_]:
    """Occupied cells less those in 8-connected blobs smaller than ``min_cells``.

    A wall seen by a range sensor is a chain of cells; isolated specks (a person walking
    by, a spurious return) would land in the other map's free space and count as
    contradictions.
    """
    if min_cells <= 1:
        return occupied
    labels, count = ndimage.label(occupied, structure=np.ones((3, 3), dtype=bool))
    if count == 0:
        return occupied
    sizes = np.bincount(labels.ravel())
    keep = sizes >= min_cells
    keep[0] = False
    return np.asarray(keep[labels], dtype=bool)


def prepare_grid(grid: OccupancyGrid, config: GridRegistrationConfig) -> PreparedGrid | None:
    """Crop a grid to its known cells and build the coarse and fine levels.

    Walls are the cells above ``occupied_above`` percent, less specks smaller than
    ``min_wall_cells`` (:func:`_without_speckle`).

    Parameters
    ----------
    grid : OccupancyGrid
    config : GridRegistrationConfig

    Returns
    -------
    PreparedGrid or None
        None when the grid has no wall or no free cell (nothing to register).
    """
    cells = grid.to_array()
    known = cells >= 0
    occupied = cells > config.occupied_above
    free = known & (cells < config.free_below)
    if not known.any():
        return None
    rows = np.flatnonzero(known.any(axis=1))
    cols = np.flatnonzero(known.any(axis=0))
    r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    occupied, free, known = occupied[r0:r1, c0:c1], free[r0:r1, c0:c1], known[r0:r1, c0:c1]
    # after the crop: every wall cell is known, so its blobs are the same, at the known
    # part's cost (a 2000 x 2000 ROS map is mostly unknown)
    occupied = _without_speckle(occupied, config.min_wall_cells)
    if not occupied.any() or not free.any():
        return None
    native = grid.resolution
    origin = (grid.origin.x, grid.origin.y, grid.origin.theta)
    corner = compose(origin, (c0 * native, r0 * native, 0.0))
    k_fine = max(1, round(config.fine_resolution / native))
    while known.size / (k_fine * k_fine) > config.max_cells:
        k_fine += 1
    k_coarse = max(k_fine, round(config.coarse_resolution / native))
    fine = _level(occupied, free, known, k_fine, native, corner, config)
    coarse = _level(occupied, free, known, k_coarse, native, corner, config)
    return PreparedGrid(coarse=coarse, fine=fine)
