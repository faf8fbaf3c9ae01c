"""Room recall and precision of a segmentation against ground-truth rooms."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi
from scipy.sparse import coo_matrix

from merging.topology.errors import TopologyError

__all__ = ["GT_FREE_LEVEL", "GT_MIN_ROOM_CELLS", "RoomScores", "ground_truth_rooms", "room_scores"]

GT_FREE_LEVEL = 250
"""Ground-truth pixels brighter than this are room pixels (../shared/data/README.md)."""
GT_MIN_ROOM_CELLS = 101
"""Ground-truth segments of 100 pixels or fewer are ignored (../shared/data/README.md)."""

_FOUR = ndi.generate_binary_structure(2, 1)


def ground_truth_rooms(
    pixels: NDArray[np.uint8],
    free_level: int = GT_FREE_LEVEL,
    min_cells: int = GT_MIN_ROOM_CELLS,
) -> NDArray[np.int32]:
    """Label the rooms of a ground-truth segmentation image.

    Every 4-connected region of pixels brighter than ``free_level`` is one room (drawn
    lines close the rooms off; 4-connectivity keeps a one-pixel diagonal line closed);
    regions with fewer than ``min_cells`` pixels are ignored.

    Parameters
    ----------
    pixels : ndarray of shape (H, W), uint8
        Grey levels, in the same row order as the grid being scored.
    free_level : int
    min_cells : int

    Returns
    -------
    ndarray of shape (H, W), int32
        Room ids 1..n, 0 elsewhere.
    """
    labels, count = ndi.label(pixels > free_level, structure=_FOUR)
    sizes = np.bincount(labels.ravel(), minlength=count + 1)
    keep = sizes >= min_cells
    keep[0] = False
    lut = np.zeros(count + 1, dtype=np.int32)
    lut[keep] = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
    out: NDArray[np.int32] = lut[labels]
    return out


@dataclass(frozen=True)
class RoomScores:
    """How well found regions match ground-truth rooms.

    Attributes
    ----------
    recall : float
        Mean over rooms of (largest overlap with one region) / room area.
    precision : float
        Mean over regions of (largest overlap with one room) / region area.
    recall_by_area, precision_by_area : float
        The same, weighted by room / region area (the fraction of room pixels that lie in
        their best region, and of region pixels that lie in their best room).
    rooms, regions : int
        How many rooms and regions were scored.
    """

    recall: float
    precision: float
    recall_by_area: float
    precision_by_area: float
    rooms: int
    regions: int


def room_scores(found: NDArray[np.integer], truth: NDArray[np.integer]) -> RoomScores:
    """Recall and precision of found regions against ground-truth rooms.

    Per ground-truth room, recall is its largest overlap with one found region divided by
    the room's area; per found region, precision is its largest overlap with one room
    divided by the region's area; both are averaged (the definition in BENCHMARKS.md,
    "Grid topology").

    Parameters
    ----------
    found : ndarray of shape (H, W), integer
        Region ids, 0 = no region.
    truth : ndarray of shape (H, W), integer
        Room ids, 0 = no room.

    Returns
    -------
    RoomScores

    Raises
    ------
    TopologyError
        When the shapes differ or either side is empty.
    """
    if found.shape != truth.shape:
        raise TopologyError(f"found {found.shape} and truth {truth.shape} differ in shape")
    f = found.ravel().astype(np.int64)
    t = truth.ravel().astype(np.int64)
    nf, nt = int(f.max(initial=0)) + 1, int(t.max(initial=0)) + 1
    region_area = np.bincount(f, minlength=nf)[1:]
    room_area = np.bincount(t, minlength=nt)[1:]
    region_ids = np.flatnonzero(region_area > 0)
    room_ids = np.flatnonzero(room_area > 0)
    if region_ids.size == 0 or room_ids.size == 0:
        raise TopologyError("cannot score: no found region or no ground-truth room")
    both = (f > 0) & (t > 0)
    overlap = coo_matrix(
        (np.ones(int(both.sum())), (f[both] - 1, t[both] - 1)), shape=(nf - 1, nt - 1)
    ).tocsr()
    best_per_room = np.asarray(overlap.max(axis=0).todense()).ravel()[room_ids]
    best_per_region = np.asarray(overlap.max(axis=1).todense()).ravel()[region_ids]
    ra = room_area[room_ids].astype(np.float64)
    ga = region_area[region_ids].astype(np.float64)
    return RoomScores(
        recall=float(np.mean(best_per_room / ra)),
        precision=float(np.mean(best_per_region / ga)),
        recall_by_area=float(best_per_room.sum() / ra.sum()),
        precision_by_area=float(best_per_region.sum() / ga.sum()),
        rooms=int(room_ids.size),
        regions=int(region_ids.size),
    )
