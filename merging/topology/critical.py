"""Critical lines (Thrun and Bücken 1996 step 4; Bahrman et al.'s doors) and their raster."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from skimage.draw import line as draw_line

__all__ = ["CriticalLine", "rasterize_lines"]


@dataclass(frozen=True)
class CriticalLine:
    """A narrow passage across free space, in cell coordinates.

    Attributes
    ----------
    point : ndarray of shape (2,), float
        The critical point (row, col): a skeleton cell where the clearance is minimal.
    ends : ndarray of shape (2, 2), float
        The line's two end cells (row, col), on the obstacles at either side (Thrun and Bücken's
        (1996)
        basis points, or the ends of Bahrman et al.'s skeleton normal).
    width : float
        Free width from wall to wall, cells.
    clearance : float
        Clearance of the critical point in the space the skeleton was built on, cells.
    """

    point: NDArray[np.float64]
    ends: NDArray[np.float64]
    width: float
    clearance: float


def rasterize_lines(
    lines: Sequence[CriticalLine], free: NDArray[np.bool_]
) -> tuple[NDArray[np.bool_], list[NDArray[np.intp]]]:
    """Draw critical lines as barriers across free space.

    Each line is drawn from its critical point outwards to both ends, stopping at the
    first cell that is not free, so that it cuts free space from wall to wall and never
    leaks through a thin wall into the next room.

    Parameters
    ----------
    lines : sequence of CriticalLine
    free : ndarray of shape (H, W), bool

    Returns
    -------
    barrier : ndarray of shape (H, W), bool
        Free cells on some line.
    cells : list of ndarray of shape (m, 2), intp
        The (row, col) cells of each line, in the order of ``lines``.
    """
    height, width = free.shape
    barrier = np.zeros_like(free)
    out: list[NDArray[np.intp]] = []
    for item in lines:
        pr, pc = (round(v) for v in item.point)
        parts: list[NDArray[np.intp]] = []
        for end in item.ends:
            er = int(np.clip(round(end[0]), 0, height - 1))
            ec = int(np.clip(round(end[1]), 0, width - 1))
            rr, cc = draw_line(pr, pc, er, ec)  # type: ignore[no-untyped-call]
            inside = (rr >= 0) & (rr < height) & (cc >= 0) & (cc < width)
            rr, cc = rr[inside], cc[inside]
            blocked = np.flatnonzero(~free[rr, cc])
            stop = int(blocked[0]) if blocked.size else rr.size
            parts.append(np.column_stack((rr[:stop], cc[:stop])))
        cells = np.concatenate(parts) if parts else np.empty((0, 2), dtype=np.intp)
        if cells.size:
            barrier[cells[:, 0], cells[:, 1]] = True
        out.append(cells.astype(np.intp))
    return barrier, out
