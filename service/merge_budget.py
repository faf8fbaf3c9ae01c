"""The address space a merge may take, scaled by the grids it merges, within a ceiling.

A merge worker process runs with the hard ``RLIMIT_AS`` at the ceiling
(``TOPOMERGE_MERGE_MEMORY_MB``) and, for each merge, the soft limit at what the process
already holds plus the merge's :func:`merge_need` (at most the ceiling): small merges
keep a tight limit, a fleet of large grids gets what its grids need, and a merge whose
estimate is beyond the ceiling is not started: :func:`plan_budget` names the robot whose
grid is too large, its cells and the budget, and the scheduler leaves that robot out.

The estimate follows what the engine allocates. The grid registration and the overlay
work on each grid cropped to its known cells (:func:`merging.grid_overlay.known_box`),
one pair of grids at a time, so a merge's peak grows with the known cells of its two
largest grids (:data:`PAIR_BYTES_PER_CELL`); every map stays parsed while the merge
runs (its base64 text and its int8 cells, the features of its grid, the overlay layer
of its known cells), so the peak also grows with all grids' cells
(:data:`MAP_BYTES_PER_CELL`); and thread arenas, FFT buffers and the landmark path
cost about the same for any merge (:data:`MERGE_BYTES`), on top of the worker's imports
(:data:`WORKER_BYTES`).
"""

from __future__ import annotations

import base64
import re
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from service.merge_job import decompress

__all__ = [
    "MAP_BYTES_PER_CELL",
    "MERGE_BYTES",
    "PAIR_BYTES_PER_CELL",
    "WORKER_BYTES",
    "BudgetPlan",
    "GridSize",
    "grid_size",
    "merge_need",
    "plan_budget",
]

_MiB = 1024 * 1024

WORKER_BYTES = 352 * _MiB
"""Address space of an idle merge worker after its imports (numpy, scipy, the engine,
pydantic): 342 MiB measured (``VmPeak``, case ``idle`` of the command below), rounded
up. The base of a merge's estimate; the worker itself starts each merge's soft limit
from what it holds then (its caches and what earlier merges left)."""

MERGE_BYTES = 512 * _MiB
"""Address space any merge takes beyond the idle worker, whatever its grids' size:
thread arenas (glibc reserves 64 MiB of address space per thread that allocates),
scipy's FFT workers, the landmark matching of every pair, the merged map's JSON.

Measured on an AMD EPYC, 2 vCPU, Python 3.11.7, as ``VmPeak`` of one
:func:`service.merge_job.run_merge` in a fresh process, less the idle worker's 342
MiB::

    python scripts/measure_merge_memory.py fleet:2:400:0 fleet:10:400:0 fleet:20:400:0 \
        pair1600:11 fleet:2:1600:0.05 fleet:5:1600:0.05 fleet:20:1600:0.05 \
        lattice:2048 lattice:4096

=====================================  =========  ==========  ============  ========
case                                   known (2)  every grid  need (RSS)    estimate
=====================================  =========  ==========  ============  ========
2 robots, 400 x 400 at 0.2 m           0.16 M     0.32 M      323 (272)     525
10 robots, 400 x 400 at 0.2 m          0.18 M     1.6 M       449 (395)     541
20 robots, 400 x 400 (bench service)   0.18 M     3.2 M       466 (415)     559
1600 x 1600 pair of bench merge-grids  0.19 M     5.1 M       272 (162)     581
2 robots, 1600 x 1600 at 0.05 m        2.57 M     5.1 M       429 (378)     727
5 robots, 1600 x 1600 at 0.05 m        2.67 M     12.8 M      545 (493)     821
20 robots, 1600 x 1600 at 0.05 m       2.88 M     51.2 M      855 (770)     1,273
2048 x 2048 lattice, grid only         4.19 M     4.2 M       543 (492)     816
4096 x 4096 lattice (bench abuse)      16.8 M     16.8 M      1,479 (1,571) 1,728
=====================================  =========  ==========  ============  ========

(MiB; "known (2)": known cells of the two largest grids; "every grid": cells of all
grids; "RSS": the process's resident peak; "estimate": :func:`merge_need`, above every
measured need.) The need of the 400 x 400 fleets grows with the robots faster than
their cells do (landmark matching and the results of each pair, about 16 MiB a robot up
to 10 robots, little after): this fixed part is set above the largest of them (466 MiB
less its cells' share) with some 90 MiB to spare.

With these figures the default ceiling, 1792 MiB, holds 20 robots with 80 m x 80 m grids
at 5 cm (estimate 352 + 1,273 = 1,625 MiB; measured 1,197) and not one 4096 x 4096 grid
(estimate 2,080 MiB; measured 1,821 MiB of address space and 1.5 GiB resident, over
ten minutes of CPU)."""

PAIR_BYTES_PER_CELL = 64
"""Address space per known cell of the merge's two largest grids, bytes: the grid
registration's levels and distance fields (two levels of four bool and six float64
layers, about 52 bytes a cell), the overlay's resampled layers, the topology derived
from a grid-only map. Measured (the table of :data:`MERGE_BYTES`): the 1600 x 1600 pair
of ``bench merge-grids`` (0.19 M known cells) and two fleet maps of the same size (2.57
M) differ by 157 MiB, 68 bytes a known cell; the two lattices by 936 MiB for 12.6 M
cells, 78 bytes a cell of both terms."""

MAP_BYTES_PER_CELL = 12
"""Address space per cell of every grid of the merge, bytes: each map parsed and held
while the merge runs (its base64 text and int8 cells, its grid's features, the overlay
layer of its known cells). Measured (the table of :data:`MERGE_BYTES`): 2 to 5 robots
with 1600 x 1600 grids, 116 MiB for 7.7 M cells (16 bytes a cell); 5 to 20 robots, 310
MiB for 38.4 M cells (8.5 bytes a cell)."""


@dataclass(frozen=True)
class GridSize:
    """The size of one stored map's grid.

    Attributes
    ----------
    width, height : int
        Cells.
    known : int
        Cells of the smallest window holding every known cell (what the engine crops
        each grid to); 0 when no cell is known.
    """

    width: int
    height: int
    known: int

    @property
    def cells(self) -> int:
        """width x height."""
        return self.width * self.height


_GRID = re.compile(rb'"grid":\{"resolution":[^,]*,"width":(\d+),"height":(\d+)')
_DATA = re.compile(rb'"data":"([A-Za-z0-9+/=]*)"')


def grid_size(body: bytes) -> GridSize | None:
    """The grid size of a stored map (zlib of the canonical JSON), or None without a grid.

    Reads the grid's header and decodes its cells only, without parsing the map.

    Parameters
    ----------
    body : bytes
        A stored map (:class:`service.merge_job.JobMap` ``body``).

    Returns
    -------
    GridSize or None
    """
    text = decompress(body)
    found = _GRID.search(text)
    if found is None:
        return None
    width, height = int(found.group(1)), int(found.group(2))
    data = _DATA.search(text, found.end())
    known = width * height
    if data is not None:
        cells = np.frombuffer(base64.b64decode(data.group(1)), dtype=np.int8)
        if cells.size == width * height:
            seen = cells.reshape(height, width) >= 0
            rows = np.flatnonzero(seen.any(axis=1))
            cols = np.flatnonzero(seen.any(axis=0))
            known = int((rows[-1] - rows[0] + 1) * (cols[-1] - cols[0] + 1)) if rows.size else 0
    return GridSize(width, height, known)


def merge_need(grids: Mapping[str, GridSize | None]) -> int:
    """Address space a merge of these grids takes beyond an idle worker, bytes.

    :data:`MERGE_BYTES`, :data:`PAIR_BYTES_PER_CELL` per known cell of the two largest
    grids and :data:`MAP_BYTES_PER_CELL` per cell of every grid.

    Parameters
    ----------
    grids : mapping of str to GridSize or None
        Each robot's grid (None: the robot's map has none).

    Returns
    -------
    int
    """
    sizes = [g for g in grids.values() if g is not None]
    largest = sorted((g.known for g in sizes), reverse=True)[:2]
    return (
        MERGE_BYTES
        + PAIR_BYTES_PER_CELL * sum(largest)
        + MAP_BYTES_PER_CELL * sum(g.cells for g in sizes)
    )


@dataclass(frozen=True)
class BudgetPlan:
    """What a merge may use, and the robots whose grids do not fit the ceiling.

    Attributes
    ----------
    need_bytes : int
        :func:`merge_need` of the robots kept.
    estimate_bytes : int
        :data:`WORKER_BYTES` plus ``need_bytes``: the merge's estimated address space.
    refused : dict of str to str
        Robot id to why its map is not merged (words for people), largest grid first.
    """

    need_bytes: int
    estimate_bytes: int
    refused: dict[str, str]


def _shape(size: GridSize) -> str:
    return f"{size.width} x {size.height}"


def plan_budget(grids: Mapping[str, GridSize | None], ceiling_bytes: int) -> BudgetPlan:
    """The merge's need and the robots to leave out so that its estimate fits the ceiling.

    While the estimate (:data:`WORKER_BYTES` plus :func:`merge_need`) is over the
    ceiling, the robot with the largest grid (known cells, then robot id) is refused. A
    ceiling below the estimate of a merge without grids (864 MiB) refuses nothing: the
    estimate says nothing about such a merge, which runs under the ceiling alone (a
    merge that then overruns it leaves a robot out, as without this plan).

    Parameters
    ----------
    grids : mapping of str to GridSize or None
        Each robot's grid.
    ceiling_bytes : int
        The most a merge worker may take (``TOPOMERGE_MERGE_MEMORY_MB``); 0: no ceiling
        (nothing refused).

    Returns
    -------
    BudgetPlan
    """
    kept = dict(grids)
    refused: dict[str, str] = {}
    floor = WORKER_BYTES + merge_need({})
    while True:
        need = merge_need(kept)
        estimate = WORKER_BYTES + need
        if ceiling_bytes < floor or estimate <= ceiling_bytes:
            return BudgetPlan(need, estimate, refused)
        robot_id, size = max(
            ((r, g) for r, g in kept.items() if g is not None),
            key=lambda item: (item[1].known, item[1].cells, item[0]),
        )
        del kept[robot_id]
        others = sorted(
            ((r, g) for r, g in kept.items() if g is not None),
            key=lambda item: (-item[1].known, item[0]),
        )
        beside = (
            f"; the next largest: robot {others[0][0]!r}, {_shape(others[0][1])}" if others else ""
        )
        refused[robot_id] = (
            f"its grid of {_shape(size)} cells ({size.known:,} known{beside}) needs an "
            f"estimated {estimate // _MiB:,} MiB of address space to merge, over the "
            f"ceiling of {ceiling_bytes // _MiB:,} MiB (TOPOMERGE_MERGE_MEMORY_MB)"
        )
