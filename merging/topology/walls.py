"""The dominant wall orientation of a grid, and snapping headings to it.

Thrun and Bücken (1996) ("Position Estimation", wall orientation) rests on walls being parallel or
orthogonal to each other in most indoor environments, and Dedeoglu et al. 1999 corrects odometry
with the same straight-and-orthogonal assumption. Headings measured on a skeleton wobble
by several degrees; where a building is rectilinear, snapping them to its wall directions
makes the exits of the same junction agree between two grids of it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi

from schemas import normalize_angle

__all__ = ["snap_to_walls", "wall_orientation"]


def wall_orientation(free: NDArray[np.bool_]) -> tuple[float, float]:
    """Dominant direction of the walls, modulo 90 degrees, and how dominant it is.

    The free-space boundary's gradient directions are averaged on the circle after
    multiplying by four, so that the four directions of a rectilinear building agree.

    Parameters
    ----------
    free : ndarray of shape (H, W), bool

    Returns
    -------
    angle : float
        In the grid's cell axes (``atan2(d_row, d_col)``), radians in (-pi/4, pi/4].
    strength : float
        Length of the mean resultant of the quadrupled angles, in [0, 1]: near 1 for a
        rectilinear building, near 0 when walls run every way.
    """
    smooth = ndi.uniform_filter(free.astype(np.float64), size=3)
    gr = ndi.sobel(smooth, axis=0)
    gc = ndi.sobel(smooth, axis=1)
    weight = np.hypot(gr, gc)
    edge = weight > 0.5 * weight.max() if weight.size and weight.max() > 0 else weight > 0
    if not edge.any():
        return 0.0, 0.0
    theta = np.arctan2(gr[edge], gc[edge])
    w = weight[edge]
    c = float((w * np.cos(4.0 * theta)).sum())
    s = float((w * np.sin(4.0 * theta)).sum())
    strength = math.hypot(c, s) / float(w.sum())
    return math.atan2(s, c) / 4.0, strength


def snap_to_walls(headings: list[float], orientation: float, tolerance: float) -> list[float]:
    """Move each heading within ``tolerance`` of a wall direction onto it.

    Parameters
    ----------
    headings : list of float
        Radians.
    orientation : float
        One wall direction, radians (the others are 90 degrees apart).
    tolerance : float
        Radians; headings farther from every wall direction stay as they are.

    Returns
    -------
    list of float
        Radians in (-pi, pi].
    """
    out = []
    for heading in headings:
        k = round((heading - orientation) / (math.pi / 2))
        target = orientation + k * math.pi / 2
        out.append(normalize_angle(target if abs(heading - target) <= tolerance else heading))
    return out
