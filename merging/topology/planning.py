"""Shortest paths on the region graph versus on the grid (Thrun and Bücken 1996, results).

Thrun and Bücken (1996) plan on the topological graph first and then find the shortest grid
path that follows exactly that topological plan; it reports how much cheaper the topological search
is and how much longer its paths are (1.82 % on its Figure 3 map). Here the grid planner
is Dijkstra on the 8-connected configuration space (each settled cell is one expansion),
and the topological planner is Dijkstra over the critical lines of the region graph (each
settled critical line is one expansion) whose plan is refined by Dijkstra restricted to
the regions it passes.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from cachetools import FIFOCache
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage as ndi
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from merging.topology.config import TopologyConfig
from merging.topology.errors import NoPathError, TopologyError
from merging.topology.regions import RegionSegmentation, segment_regions
from schemas import OccupancyGrid

__all__ = ["PathPlanner", "PlannedPath", "plan_path"]

_SQRT2 = math.sqrt(2.0)
_SUBGRAPH_CACHE = 64  # region subgraphs kept for reuse by later queries
_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class PlannedPath:
    """A path between two points and what it cost to find.

    Attributes
    ----------
    points : ndarray of shape (n, 2), float
        Waypoints (x, y) in the grid's map frame, metres, start first; cell centres with
        collinear runs removed.
    length : float
        Metres along the 8-connected cell path.
    expansions : int
        Nodes the planner settled: critical lines for ``"topological"``, cells for
        ``"grid"``.
    refinement_expansions : int
        Cells settled while refining a topological plan on the grid (0 for ``"grid"``).
    regions : list of int
        Region ids the path passes, in order (topological plans).
    method : str
        ``"topological"`` or ``"grid"``.
    baseline : PlannedPath or None
        The grid-only optimum, when asked for.
    """

    points: NDArray[np.float64]
    length: float
    expansions: int
    refinement_expansions: int = 0
    regions: list[int] = field(default_factory=list)
    method: Literal["topological", "grid"] = "topological"
    baseline: PlannedPath | None = None


def _grid_graph(mask: NDArray[np.bool_]) -> tuple[csr_matrix, NDArray[np.int64]]:
    """8-connected graph of the True cells (edge weights 1 and sqrt 2, in cells).

    Diagonal steps are allowed only when both orthogonal neighbours are free, so a path
    never cuts a corner of an obstacle.
    """
    flat = np.flatnonzero(mask)
    index = np.full(mask.size, -1, dtype=np.int64)
    index[flat] = np.arange(flat.size)
    height, width = mask.shape
    rows, cols = np.divmod(flat, width)
    src, dst, wts = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r2, c2 = rows + dr, cols + dc
        ok = (r2 < height) & (c2 >= 0) & (c2 < width)
        ok[ok] = mask[r2[ok], c2[ok]]
        if dr and dc:
            ok[ok] &= mask[rows[ok] + dr, cols[ok]] & mask[rows[ok], cols[ok] + dc]
        src.append(np.flatnonzero(ok))
        dst.append(index[r2[ok] * width + c2[ok]])
        wts.append(np.full(int(ok.sum()), _SQRT2 if dr and dc else 1.0))
    s, d, w = np.concatenate(src), np.concatenate(dst), np.concatenate(wts)
    n = flat.size
    graph = csr_matrix((np.r_[w, w], (np.r_[s, d], np.r_[d, s])), shape=(n, n))
    return graph, flat


def _settled_before(distances: NDArray[np.float64], target: float) -> int:
    """Cells an early-exit Dijkstra settles before (and including) the target."""
    return int(np.count_nonzero(distances <= target + 1e-9))


def _simplify(cells: NDArray[np.intp]) -> NDArray[np.intp]:
    """Drop the cells inside straight runs of a cell path."""
    if len(cells) <= 2:
        return cells
    step = np.diff(cells, axis=0)
    turn = np.any(step[1:] != step[:-1], axis=1)
    keep = np.r_[True, turn, True]
    out: NDArray[np.intp] = cells[keep]
    return out


class PathPlanner:
    """Grid and topological planning on one segmentation, for many queries.

    Parameters
    ----------
    segmentation : RegionSegmentation
    """

    def __init__(self, segmentation: RegionSegmentation) -> None:
        self.segmentation = segmentation
        self.space = segmentation.maps.cspace
        self.graph, self.cells = _grid_graph(self.space)
        self.index = np.full(self.space.size, -1, dtype=np.int64)
        self.index[self.cells] = np.arange(self.cells.size)
        self.res = segmentation.frame.resolution
        self.labels = segmentation.labels
        lines = segmentation.lines
        self.line_points = np.array([ln.point_cell for ln in lines], dtype=np.float64).reshape(
            -1, 2
        )
        self.line_regions = [ln.regions for ln in lines]
        self.region_lines: dict[int, list[int]] = {}
        for i, (a, b) in enumerate(self.line_regions):
            self.region_lines.setdefault(a, []).append(i)
            self.region_lines.setdefault(b, []).append(i)
        self._crossing: dict[tuple[int, int, int], float] | None = None
        # first in, first out: the oldest region subgraph goes when the cache is full
        self._subgraphs: FIFOCache[
            tuple[tuple[int, ...], int], tuple[csr_matrix, NDArray[np.int64], NDArray[np.int64]]
        ] = FIFOCache(maxsize=_SUBGRAPH_CACHE)

    def crossing_costs(self) -> dict[tuple[int, int, int], float]:
        """Length of the shortest path inside each region between each pair of its critical
        lines, cells, keyed (region, line, line); computed once, like the memorised plans
        of Thrun and Bücken 1996 ("pre-compute and memorize all plans connecting two nodes").

        Straight lines between critical points would cut through the walls of a region
        that is not convex (a ring corridor); these are the grid distances within it.
        """
        if self._crossing is not None:
            return self._crossing
        costs: dict[tuple[int, int, int], float] = {}
        height, width = self.space.shape
        for region, members in self.region_lines.items():
            mask = self.space & (self.labels == region)
            graph, cells = _grid_graph(mask)
            local = np.full(self.space.size, -1, dtype=np.int64)
            local[cells] = np.arange(cells.size)
            anchors = []
            for i in members:
                r, c = (round(v) for v in self.line_points[i])
                r0, r1, c0, c1 = max(0, r - 4), min(height, r + 5), max(0, c - 4), min(width, c + 5)
                rr, cc = np.nonzero(mask[r0:r1, c0:c1])
                if rr.size == 0:
                    anchors.append(-1)
                    continue
                k = int(np.argmin((rr + r0 - r) ** 2 + (cc + c0 - c) ** 2))
                anchors.append(int(local[(rr[k] + r0) * width + cc[k] + c0]))
            valid = [a for a in anchors if a >= 0]
            if len(valid) < 2:
                continue
            dist = dijkstra(graph, directed=False, indices=valid)
            row = {a: n for n, a in enumerate(valid)}
            for i, a in zip(members, anchors, strict=True):
                for j, b in zip(members, anchors, strict=True):
                    if i < j and a >= 0 and b >= 0 and math.isfinite(dist[row[a], b]):
                        costs[(region, i, j)] = costs[(region, j, i)] = float(dist[row[a], b])
        self._crossing = costs
        return costs

    # ------------------------------------------------------------------ queries
    def cell_of(self, xy: ArrayLike, what: str = "point") -> int:
        """Flat index of the configuration-space cell at (or nearest to) a point.

        Raises
        ------
        TopologyError
            When the point is off the grid or farther than the robot radius plus 0.5 m
            from any cell the robot can occupy.
        """
        p = np.asarray(xy, dtype=np.float64).reshape(2)
        if not np.isfinite(p).all():
            raise TopologyError(f"{what} {tuple(p)} is not a finite (x, y)")
        rc = self.segmentation.frame.xy_to_cells(p[None, :])[0]
        r, c = round(rc[0]), round(rc[1])
        height, width = self.space.shape
        if not (0 <= r < height and 0 <= c < width):
            raise TopologyError(f"{what} ({p[0]:.2f}, {p[1]:.2f}) m lies outside the grid")
        if self.space[r, c]:
            return int(r * width + c)
        reach = math.ceil(0.5 / self.res) + 8
        r0, r1 = max(0, r - reach), min(height, r + reach + 1)
        c0, c1 = max(0, c - reach), min(width, c + reach + 1)
        rr, cc = np.nonzero(self.space[r0:r1, c0:c1])
        if rr.size == 0:
            raise TopologyError(
                f"{what} ({p[0]:.2f}, {p[1]:.2f}) m is not in free space the robot can reach"
            )
        k = int(np.argmin((rr + r0 - r) ** 2 + (cc + c0 - c) ** 2))
        return int((rr[k] + r0) * width + cc[k] + c0)

    def _points(self, flat_cells: NDArray[np.int64]) -> NDArray[np.float64]:
        width = self.space.shape[1]
        rows, cols = np.divmod(flat_cells, width)
        cells = _simplify(np.column_stack((rows, cols)))
        return self.segmentation.frame.cells_to_xy(cells[:, 0], cells[:, 1])

    def _path(
        self, graph: csr_matrix, cells: NDArray[np.int64], s: int, g: int
    ) -> tuple[float, int, NDArray[np.int64]] | None:
        """Dijkstra from local index s; (length in cells, settled count, flat path) to g."""
        dist, pred = dijkstra(graph, directed=False, indices=s, return_predecessors=True)
        if not math.isfinite(dist[g]):
            return None
        chain = [g]
        while chain[-1] != s:
            chain.append(int(pred[chain[-1]]))
        return float(dist[g]), _settled_before(dist, float(dist[g])), cells[chain[::-1]]

    def grid_path(self, start_xy: ArrayLike, goal_xy: ArrayLike) -> PlannedPath:
        """The optimal 8-connected path on the configuration space (the baseline)."""
        s = int(self.index[self.cell_of(start_xy, "start")])
        g = int(self.index[self.cell_of(goal_xy, "goal")])
        found = self._path(self.graph, self.cells, s, g)
        if found is None:
            raise NoPathError("no path: start and goal are not connected in free space")
        length, settled, chain = found
        return PlannedPath(self._points(chain), length * self.res, settled, method="grid")

    def region_plan(self, start_flat: int, goal_flat: int) -> tuple[list[int], int]:
        """Dijkstra over critical lines between the start's and goal's regions.

        Returns the regions passed, in order, and the number of settled nodes (critical
        lines plus the goal). Distances are straight lines between critical points, the
        start and the goal.
        """
        width = self.space.shape[1]
        sr, sc = divmod(start_flat, width)
        gr, gc = divmod(goal_flat, width)
        ra, rb = int(self.labels[sr, sc]), int(self.labels[gr, gc])
        if ra == 0 or rb == 0:
            raise TopologyError("start or goal lies in no region")
        if ra == rb:
            return [ra], 1
        start = np.array([sr, sc], dtype=np.float64)
        goal = np.array([gr, gc], dtype=np.float64)
        n = len(self.line_points)
        goal_node = n
        best = np.full(n + 1, math.inf)
        back = np.full(n + 1, -1, dtype=np.int64)
        via = np.zeros(n + 1, dtype=np.int64)  # region entered through each line
        heap: list[tuple[float, int]] = []
        for i in self.region_lines.get(ra, []):
            d = float(np.hypot(*(self.line_points[i] - start)))
            if d < best[i]:
                best[i], back[i] = d, -1
                a, b = self.line_regions[i]
                via[i] = b if a == ra else a
                heapq.heappush(heap, (d, i))
        crossing = self.crossing_costs()
        settled = np.zeros(n + 1, dtype=bool)
        expansions = 0
        while heap:
            d, i = heapq.heappop(heap)
            if settled[i]:
                continue
            settled[i] = True
            expansions += 1
            if i == goal_node:
                break
            region = int(via[i])
            if region == rb:
                total = d + float(np.hypot(*(self.line_points[i] - goal)))
                if total < best[goal_node]:
                    best[goal_node], back[goal_node] = total, i
                    heapq.heappush(heap, (total, goal_node))
            for j in self.region_lines.get(region, []):
                if settled[j] or (region, i, j) not in crossing:
                    continue
                nd = d + crossing[(region, i, j)]
                if nd < best[j]:
                    a, b = self.line_regions[j]
                    best[j], back[j], via[j] = nd, i, b if a == region else a
                    heapq.heappush(heap, (nd, j))
        if not math.isfinite(best[goal_node]):
            raise NoPathError("no path: the goal's region cannot be reached on the region graph")
        chain = []
        i = int(back[goal_node])
        while i >= 0:
            chain.append(i)
            i = int(back[i])
        regions = [ra] + [int(via[i]) for i in reversed(chain)]
        return regions, expansions

    def region_subgraph(
        self, regions: Sequence[int], widen: int = 0
    ) -> tuple[csr_matrix, NDArray[np.int64], NDArray[np.int64]]:
        """The grid graph of the configuration-space cells of some regions.

        Parameters
        ----------
        regions : sequence of int
            Region ids.
        widen : int
            Also admit cells this many cells beyond those regions.

        Returns
        -------
        graph : scipy.sparse.csr_matrix
            8-connected, weights in cells.
        cells : ndarray of shape (n,), int64
            Flat grid index of each graph node.
        local : ndarray of shape (H * W,), int64
            Graph node of each flat grid index, -1 outside.
        """
        key = (tuple(sorted(set(regions))), widen)
        cached = self._subgraphs.get(key)
        if cached is not None:
            return cached
        allowed = self.space & np.isin(self.labels, key[0])
        if widen:
            allowed = ndi.binary_dilation(allowed, structure=_EIGHT, iterations=widen) & self.space
        graph, cells = _grid_graph(allowed)
        local = np.full(self.space.size, -1, dtype=np.int64)
        local[cells] = np.arange(cells.size)
        self._subgraphs[key] = (graph, cells, local)
        return graph, cells, local

    def refine(
        self, start_flat: int, goal_flat: int, regions: Sequence[int]
    ) -> tuple[float, int, NDArray[np.int64]]:
        """The shortest grid path that follows a topological plan (Thrun and Bücken 1996).

        Dijkstra restricted to the plan's regions; if a region is pinched so that the plan
        does not connect there, the regions are widened by three cells.

        Returns
        -------
        length : float
            Cells.
        settled : int
            Cells Dijkstra settled before reaching the goal.
        path : ndarray of shape (m,), int64
            Flat grid indices from start to goal.
        """
        for widen in (0, 3):
            graph, cells, local = self.region_subgraph(regions, widen)
            s, g = int(local[start_flat]), int(local[goal_flat])
            if s < 0 or g < 0:
                continue
            found = self._path(graph, cells, s, g)
            if found is not None:
                return found
        raise NoPathError("no path: start and goal are not connected in free space")

    def topological_path(
        self, start_xy: ArrayLike, goal_xy: ArrayLike, *, baseline: bool = False
    ) -> PlannedPath:
        """Plan on the region graph, then follow that plan on the grid (Thrun and Bücken 1996)."""
        sf = self.cell_of(start_xy, "start")
        gf = self.cell_of(goal_xy, "goal")
        regions, expansions = self.region_plan(sf, gf)
        length, refined, chain = self.refine(sf, gf, regions)
        base = self.grid_path(start_xy, goal_xy) if baseline else None
        return PlannedPath(
            self._points(chain),
            length * self.res,
            expansions,
            refinement_expansions=refined,
            regions=regions,
            method="topological",
            baseline=base,
        )


def plan_path(
    grid: OccupancyGrid,
    start_xy: ArrayLike,
    goal_xy: ArrayLike,
    *,
    segmentation: RegionSegmentation | None = None,
    config: TopologyConfig | None = None,
    baseline: bool = False,
) -> PlannedPath:
    """A path from start to goal, planned on the region graph and refined on the grid.

    Parameters
    ----------
    grid : OccupancyGrid
    start_xy, goal_xy : array_like of shape (2,), float
        (x, y) in the grid's map frame, metres. A point within the robot radius of a wall
        moves to the nearest cell the robot can occupy.
    segmentation : RegionSegmentation, optional
        Reuse a segmentation of ``grid`` (from :func:`segment_regions`); computed when
        omitted.
    config : TopologyConfig, optional
        Used only when ``segmentation`` is omitted.
    baseline : bool
        Also plan grid-only (Dijkstra on all cells) and attach it as ``baseline``.

    Returns
    -------
    PlannedPath

    Raises
    ------
    TopologyError
        When a point is off the grid or not in free space, or no path exists.
    """
    seg = segmentation if segmentation is not None else segment_regions(grid, config)
    if seg.labels.shape != (grid.height, grid.width):
        raise TopologyError(
            f"segmentation is {seg.labels.shape[1]} x {seg.labels.shape[0]} cells but the grid "
            f"is {grid.width} x {grid.height}"
        )
    return PathPlanner(seg).topological_path(start_xy, goal_xy, baseline=baseline)
