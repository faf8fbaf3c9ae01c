"""The Voronoi diagram of free space, critical points and lines (Thrun and Bücken 1996).

Thrun and Bücken (1996), "Topological maps", steps 2-4: every free point has one or more nearest
obstacle points (its basis points) at a distance called its clearance; the Voronoi
diagram is the set of points with at least two basis points; critical points are points
of the diagram whose clearance is a local minimum within an epsilon-neighbourhood, and
they have exactly two basis points; critical lines join each critical point to its two
basis points. Here the diagram is the Zhang-Suen skeleton of free space and clearance
and basis points come from the Euclidean distance transform.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi
from scipy.spatial import cKDTree

from merging.topology.critical import CriticalLine
from merging.topology.skeleton import cell_classes, thin

__all__ = ["clearance_transform", "critical_lines", "critical_points", "voronoi_diagram"]


def clearance_transform(
    space: NDArray[np.bool_],
) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """Clearance and basis point of every cell (Thrun and Bücken 1996, step 2).

    Parameters
    ----------
    space : ndarray of shape (H, W), bool
        True = free. Cells outside the grid count as obstacles.

    Returns
    -------
    clearance : ndarray of shape (H, W), float
        Distance from each free cell's centre to the nearest obstacle cell's centre, cells
        (0 on obstacles).
    basis : ndarray of shape (2, H, W), intp
        (row, col) of that nearest obstacle cell (it may lie one cell outside the grid).
    """
    padded = np.pad(space, 1, constant_values=False)
    distance, indices = ndi.distance_transform_edt(padded, return_indices=True)
    clearance = np.ascontiguousarray(distance[1:-1, 1:-1], dtype=np.float64)
    basis = np.ascontiguousarray(indices[:, 1:-1, 1:-1], dtype=np.intp) - 1
    return clearance, basis


def voronoi_diagram(space: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """The Voronoi diagram of free space as its Zhang-Suen skeleton (Thrun and Bücken 1996 step 2).

    Parameters
    ----------
    space : ndarray of shape (H, W), bool

    Returns
    -------
    ndarray of shape (H, W), bool
    """
    return thin(space)


def critical_points(
    diagram: NDArray[np.bool_],
    clearance: NDArray[np.float64],
    neighbourhood: float,
    min_rise: float = 1.0,
) -> NDArray[np.intp]:
    """Points of the diagram whose clearance is a local minimum (Thrun and Bücken 1996, step 3).

    A cell of the diagram is critical when no diagram cell in its epsilon-neighbourhood
    (the square of half-side ``neighbourhood``) has a smaller clearance, when the
    neighbourhood also holds a diagram cell at least ``min_rise`` clearer (so that a
    corridor of constant width, where every point is a minimum, has none), and when it is
    a plain branch cell (not a junction or an end). Of critical cells closer than
    ``neighbourhood`` to each other only the one with the least clearance is kept.

    Parameters
    ----------
    diagram : ndarray of shape (H, W), bool
    clearance : ndarray of shape (H, W), float
        Cells.
    neighbourhood : float
        Half-side of the epsilon-neighbourhood, cells.
    min_rise : float
        Cells.

    Returns
    -------
    ndarray of shape (k, 2), intp
        (row, col) of the critical points.
    """
    size = 2 * max(1, round(neighbourhood)) + 1
    on = np.where(diagram, clearance, np.inf)
    lowest = ndi.minimum_filter(on, size=size, mode="constant", cval=np.inf)
    highest = ndi.maximum_filter(
        np.where(diagram, clearance, -np.inf), size=size, mode="constant", cval=-np.inf
    )
    junctions, ends = cell_classes(diagram)
    candidates = (
        diagram & ~junctions & ~ends & (clearance <= lowest) & (highest >= clearance + min_rise)
    )
    rows, cols = np.nonzero(candidates)
    if rows.size == 0:
        return np.empty((0, 2), dtype=np.intp)
    cells = np.column_stack((rows, cols))
    # non-minimum suppression, narrowest first; a plateau of equally narrow cells (a door
    # with a thick wall) is represented by its member nearest to the plateau's middle
    values = clearance[rows, cols]
    order = np.lexsort((cols, rows, values))
    tree = cKDTree(cells)
    blocked = np.zeros(len(cells), dtype=bool)
    chosen: list[int] = []
    for i in order:
        if blocked[i]:
            continue
        near = np.asarray(tree.query_ball_point(cells[i], neighbourhood), dtype=np.intp)
        near = near[~blocked[near]]
        plateau = near[values[near] <= values[i] + 0.5]
        middle = cells[plateau].mean(axis=0)
        d2 = ((cells[plateau] - middle) ** 2).sum(axis=1)
        chosen.append(int(plateau[np.lexsort((cols[plateau], rows[plateau], d2))[0]]))
        blocked[near] = True
    out: NDArray[np.intp] = cells[np.sort(np.array(chosen, dtype=np.intp))].astype(np.intp)
    return out


def critical_lines(
    points: NDArray[np.intp],
    clearance: NDArray[np.float64],
    basis: NDArray[np.intp],
    *,
    min_basis_angle: float,
    extension: float = 0.0,
    max_width: float = math.inf,
) -> list[CriticalLine]:
    """Join each critical point to its two basis points (Thrun and Bücken 1996, step 4).

    The first basis point comes from the distance transform; the second is the basis point
    of the cell just beyond the critical point on the far side from the first, i.e. on the
    opposite wall. Points whose two basis points are not roughly opposite (angle below
    ``min_basis_angle``) are not narrow passages and are dropped.

    Parameters
    ----------
    points : ndarray of shape (k, 2), intp
        Critical points (row, col).
    clearance : ndarray of shape (H, W), float
        Cells.
    basis : ndarray of shape (2, H, W), intp
        From :func:`clearance_transform`.
    min_basis_angle : float
        Radians.
    extension : float
        Each line is lengthened by this beyond its basis points, cells (the robot radius
        when the diagram was built on dilated obstacles, so that the line reaches the walls).
    max_width : float
        Lines wider than this (wall to wall, cells) are dropped.

    Returns
    -------
    list of CriticalLine
    """
    height, width = clearance.shape
    lines: list[CriticalLine] = []
    window = np.mgrid[-2:3, -2:3].reshape(2, -1).T
    for r, c in points:
        p = np.array([r, c], dtype=np.float64)
        # basis points of the 5x5 cells around p: on a grid the nearest obstacle cell is
        # ambiguous, and the set of them shows both walls robustly
        nb = window + np.array([r, c])
        inside = (nb[:, 0] >= 0) & (nb[:, 0] < height) & (nb[:, 1] >= 0) & (nb[:, 1] < width)
        nb = nb[inside]
        nb = nb[clearance[nb[:, 0], nb[:, 1]] > 0]
        # the direction from each of those cells to its own basis point (cells across the
        # diagram from p see the opposite wall), and how far that point is from p
        feet = basis[:, nb[:, 0], nb[:, 1]].T
        vectors = (feet - nb).astype(np.float64)
        lengths = np.hypot(vectors[:, 0], vectors[:, 1])
        reach = np.hypot(*(feet - p).T)
        ok = lengths > 0
        if not ok.any():
            continue
        vectors, lengths, reach = vectors[ok], lengths[ok], reach[ok]
        first = basis[:, r, c].astype(np.float64) - p
        if not np.hypot(*first) > 0:
            first = vectors[0]
        side = vectors @ first
        if not (side < 0).any():
            continue
        sides = []
        for group in (side > 0, side < 0):
            units = vectors[group] / lengths[group, None]
            direction = units.sum(axis=0)
            direction /= max(float(np.hypot(*direction)), 1e-12)
            sides.append((direction, float(reach[group].min())))
        (u1, d1), (u2, d2) = sides
        cos_angle = float(np.clip(u1 @ u2, -1.0, 1.0))
        if math.acos(cos_angle) < min_basis_angle:
            continue
        line_width = d1 + d2 + 2.0 * extension - 1.0
        if line_width > max_width:
            continue
        e1 = p + u1 * (d1 + extension + 1.5)
        e2 = p + u2 * (d2 + extension + 1.5)
        lines.append(CriticalLine(p, np.vstack((e1, e2)), line_width, float(clearance[r, c])))
    return lines
