"""Occupancy grid to free space: threshold, gap closing, small-blob removal, robot dilation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi

from merging.topology.config import TopologyConfig
from merging.topology.errors import TopologyError

__all__ = [
    "BinaryMaps",
    "binarize",
    "close_gaps",
    "dilate_obstacles",
    "disk",
    "remove_small_blobs",
    "threshold_free",
]

_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class BinaryMaps:
    """The stages of :func:`binarize`, all of shape (H, W), bool, True = free.

    Attributes
    ----------
    thresholded : ndarray of shape (H, W), bool
        Known cells below the occupancy threshold.
    free : ndarray of shape (H, W), bool
        After gap closing and small-blob removal: the free space that regions cover.
    cspace : ndarray of shape (H, W), bool
        ``free`` with obstacles dilated by the robot radius: where the robot's centre may
        go; skeletons and planning use it.
    clearance : ndarray of shape (H, W), float
        Distance from each cell's centre to the nearest cell of ``free``'s obstacles, cells
        (0 on obstacles; cells outside the grid count as obstacles).
    basis : ndarray of shape (2, H, W), intp
        (row, col) of that nearest obstacle cell (Thrun and Bücken's (1996) basis point; it may lie
        one
        cell outside the grid).
    """

    thresholded: NDArray[np.bool_]
    free: NDArray[np.bool_]
    cspace: NDArray[np.bool_]
    clearance: NDArray[np.float64]
    basis: NDArray[np.intp]


def disk(radius: float) -> NDArray[np.bool_]:
    """A disc of cells whose centres lie within ``radius`` cells of the middle one.

    Parameters
    ----------
    radius : float
        Cells, >= 0.

    Returns
    -------
    ndarray of shape (2k + 1, 2k + 1), bool
        With ``k = floor(radius)``.
    """
    k = int(np.floor(radius))
    r, c = np.mgrid[-k : k + 1, -k : k + 1]
    out: NDArray[np.bool_] = r * r + c * c <= radius * radius + 1e-9
    return out


def threshold_free(cells: NDArray[np.int8], free_threshold: int) -> NDArray[np.bool_]:
    """Known cells with occupancy below the threshold (Bahrman et al.: "slightly below
    uncertainty").

    Parameters
    ----------
    cells : ndarray of shape (H, W), int8
        -1 unknown, 0..100 occupancy percent (nav_msgs/OccupancyGrid).
    free_threshold : int
        Percent; a cell is free when ``0 <= cell < free_threshold``.

    Returns
    -------
    ndarray of shape (H, W), bool
    """
    if cells.ndim != 2:
        raise TopologyError(f"grid cells must be 2-D (rows, cols), got shape {cells.shape}")
    out: NDArray[np.bool_] = (cells >= 0) & (cells < free_threshold)
    return out


def close_gaps(occupied: NDArray[np.bool_], radius: float) -> NDArray[np.bool_]:
    """Close gaps in walls: dilate the occupied cells, then erode them back (Bahrman et al.).

    Parameters
    ----------
    occupied : ndarray of shape (H, W), bool
    radius : float
        Radius of the disc, cells; gaps up to about ``2 * radius`` cells wide close.

    Returns
    -------
    ndarray of shape (H, W), bool
        Occupied cells after closing; cells outside the grid count as free.
    """
    if radius < 1.0 or not occupied.any():
        return occupied.copy()
    # half a cell more, so that the digital disc is round enough to bridge a gap at its
    # widest (a radius-2 disc of centres is a diamond that leaves a 1-cell gap open)
    footprint = disk(radius + 0.5)
    pad = footprint.shape[0]
    padded = np.pad(occupied, pad, constant_values=False)
    closed = ndi.binary_closing(padded, structure=footprint)
    out: NDArray[np.bool_] = closed[pad:-pad, pad:-pad] | occupied
    return out


def remove_small_blobs(occupied: NDArray[np.bool_], min_cells: int) -> NDArray[np.bool_]:
    """Delete occupied 8-connected blobs of fewer than ``min_cells`` cells (Bahrman et al.).

    Parameters
    ----------
    occupied : ndarray of shape (H, W), bool
    min_cells : int
        Blobs with fewer cells are removed (become free).

    Returns
    -------
    ndarray of shape (H, W), bool
    """
    if min_cells <= 1:
        return occupied.copy()
    labels, count = ndi.label(occupied, structure=_EIGHT)
    if count == 0:
        return occupied.copy()
    sizes = np.bincount(labels.ravel(), minlength=count + 1)
    keep = sizes >= min_cells
    keep[0] = False
    out: NDArray[np.bool_] = keep[labels]
    return out


def dilate_obstacles(occupied: NDArray[np.bool_], radius: float) -> NDArray[np.bool_]:
    """Grow obstacles by a disc (the robot's radius, Bahrman et al.).

    Parameters
    ----------
    occupied : ndarray of shape (H, W), bool
    radius : float
        Cells.

    Returns
    -------
    ndarray of shape (H, W), bool
    """
    if radius <= 0 or not occupied.any():
        return occupied.copy()
    out: NDArray[np.bool_] = ndi.binary_dilation(occupied, structure=disk(radius))
    return out


def binarize(
    cells: NDArray[np.int8], resolution: float, config: TopologyConfig | None = None
) -> BinaryMaps:
    """Bahrman et al.'s filtering chain: threshold, close gaps, remove small blobs, dilate.

    Parameters
    ----------
    cells : ndarray of shape (H, W), int8
        -1 unknown, 0..100 occupancy percent.
    resolution : float
        Metres per cell.
    config : TopologyConfig, optional

    Returns
    -------
    BinaryMaps
    """
    cfg = config or TopologyConfig()
    if not resolution > 0:
        raise TopologyError(f"resolution must be > 0 metres per cell, got {resolution}")
    thresholded = threshold_free(cells, cfg.free_threshold)
    occupied = close_gaps(~thresholded, cfg.gap_closing_radius / resolution)
    min_cells = int(np.ceil(cfg.min_obstacle_area / (resolution * resolution)))
    occupied = remove_small_blobs(occupied, min_cells)
    free = ~occupied
    # one Euclidean distance transform gives the clearance, the basis points, and the
    # dilation by the robot radius (a cell is blocked when an obstacle cell's centre lies
    # within the radius: the same cells as dilate_obstacles with disk(radius))
    padded = np.pad(free, 1, constant_values=False)
    distance, indices = ndi.distance_transform_edt(padded, return_indices=True)
    clearance = np.ascontiguousarray(distance[1:-1, 1:-1], dtype=np.float64)
    basis = np.ascontiguousarray(indices[:, 1:-1, 1:-1], dtype=np.intp) - 1
    cspace = clearance > cfg.robot_radius / resolution + 1e-9
    return BinaryMaps(
        thresholded=thresholded, free=free, cspace=cspace, clearance=clearance, basis=basis
    )
