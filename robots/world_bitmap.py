"""Bitmap worlds: a floor-plan image or occupancy grid traced into a :class:`World`."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray
from skimage.measure import approximate_polygon, find_contours

from robots.errors import RobotsError
from robots.world import World
from schemas import OccupancyGrid
from schemas.floorplan import DEFAULT_FLOORPLAN_RESOLUTION, FloorplanError, parse_floorplan

__all__ = [
    "world_from_floorplan",
    "world_from_grid",
]


def _trace_free_boundary(
    free: NDArray[np.bool_], origin: NDArray[np.float64], resolution: float, tolerance: float
) -> NDArray[np.float64]:
    """Segments along the boundary of the free cells (marching squares, then simplified)."""
    padded = np.pad(free, 1, constant_values=False).astype(np.float64)
    segments: list[NDArray[np.float64]] = []
    for contour in find_contours(padded, 0.5):  # type: ignore[no-untyped-call]
        poly = approximate_polygon(contour, tolerance=tolerance)  # type: ignore[no-untyped-call]
        if poly.shape[0] < 2:
            continue
        # contour points are (row, col) in padded pixel units; pixel centres sit at +0.5
        xy = np.column_stack(
            [
                origin[0] + (poly[:, 1] - 1 + 0.5) * resolution,
                origin[1] + (poly[:, 0] - 1 + 0.5) * resolution,
            ]
        )
        segments.append(np.hstack([xy[:-1], xy[1:]]))
    if not segments:
        return np.zeros((0, 4))
    return np.vstack(segments)


def world_from_grid(
    grid: OccupancyGrid,
    name: str = "bitmap",
    start_poses: Mapping[str, ArrayLike] | None = None,
    description: str = "",
    tolerance: float = 0.25,
) -> World:
    """A bitmap world from an occupancy grid: free cells (0) are free space, the rest solid.

    Parameters
    ----------
    grid : OccupancyGrid
        Row 0 at the bottom (ROS order), unrotated origin.
    name, description : str
        Identification.
    start_poses : mapping, optional
        Named poses; none by default (use :meth:`World.random_free_pose`).
    tolerance : float
        Simplification of the traced boundary, in pixels. Below 0.5 (the default 0.25)
        axis-aligned walls stay exactly on pixel edges; pixel staircases become
        straight diagonal walls; corners are cut by half a pixel.

    Returns
    -------
    World
        No ground-truth landmarks (bitmaps do not say where corridors meet).
    """
    if not math.isclose(grid.origin.theta, 0.0, abs_tol=1e-12):
        raise RobotsError("bitmap worlds need an unrotated grid origin (theta = 0)")
    free = grid.to_array() == 0
    if not free.any():
        raise RobotsError(f"the floor plan {name!r} has no free cells")
    origin = np.array([grid.origin.x, grid.origin.y])
    walls = _trace_free_boundary(free, origin, grid.resolution, tolerance)
    return World(
        walls,
        start_poses=start_poses,
        name=name,
        description=description or f"floor plan {name}",
        metadata={"source": "bitmap", "resolution": grid.resolution},
        grid=grid,
    )


def world_from_floorplan(
    data: bytes, resolution: float = DEFAULT_FLOORPLAN_RESOLUTION, name: str = "floorplan"
) -> World:
    """A bitmap world from PNG or PGM bytes (dark = wall; see :mod:`schemas.floorplan`).

    Parameters
    ----------
    data : bytes
        Image file contents.
    resolution : float
        Metres per pixel (0.05 for the real plans in ../shared/data/floorplans).
    name : str
        World name.
    """
    try:
        grid = parse_floorplan(data, resolution)
    except FloorplanError as exc:
        raise RobotsError(f"floor plan {name!r}: {exc}") from exc
    return world_from_grid(grid, name=name)
