"""Zhang-Suen skeletons: junction and end cells by 3x3 templates, tracing, pruning, normals.

Bahrman et al. ("Thinning", "Classifying intersection- and start-cells", "Detecting door
hypotheses"): the free space is thinned to a one-cell-wide skeleton (Zhang & Suen), its
junction and end cells are found with 3x3 templates, the skeleton is traced into edges
between them, and a normal on each traced cell measures the free width across it.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from skimage.morphology import skeletonize

from merging.topology.critical import CriticalLine
from merging.topology.errors import TopologyError

__all__ = [
    "JUNCTION",
    "LEAF",
    "SkeletonEdge",
    "SkeletonGraph",
    "cell_classes",
    "door_hypotheses",
    "neighbourhood_codes",
    "normal_widths",
    "prune_spurs",
    "thin",
    "trace_skeleton",
]

JUNCTION = 0
"""Node kind: a cluster of junction cells (three or more branches meet)."""
LEAF = 1
"""Node kind: an end cell (one branch)."""
_LOOP = 2  # a cell chosen to cut a closed loop that has no junction

# The eight neighbours P2..P9 of Zhang & Suen, clockwise from (row - 1, col).
_RING = ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))
_EIGHT = np.ones((3, 3), dtype=bool)
_SQRT2 = math.sqrt(2.0)


def thin(free: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """One-cell-wide skeleton of free space by Zhang-Suen thinning (Bahrman et al.).

    Parameters
    ----------
    free : ndarray of shape (H, W), bool

    Returns
    -------
    ndarray of shape (H, W), bool
    """
    out: NDArray[np.bool_] = skeletonize(free, method="zhang")  # type: ignore[no-untyped-call]
    return out


def neighbourhood_codes(mask: NDArray[np.bool_]) -> NDArray[np.uint8]:
    """The 3x3 template index of every cell: bit k is set when ring neighbour k is set.

    Parameters
    ----------
    mask : ndarray of shape (H, W), bool

    Returns
    -------
    ndarray of shape (H, W), uint8
        Bit 0 is (row - 1, col), then clockwise; cells outside the grid count as unset.
    """
    padded = np.pad(mask, 1, constant_values=False).astype(np.uint8)
    height, width = mask.shape
    codes = np.zeros(mask.shape, dtype=np.uint8)
    for bit, (dr, dc) in enumerate(_RING):
        codes |= padded[1 + dr : 1 + dr + height, 1 + dc : 1 + dc + width] << np.uint8(bit)
    return codes


def _codes_at(
    padded: NDArray[np.bool_], rows: NDArray[np.intp], cols: NDArray[np.intp]
) -> NDArray[np.uint8]:
    """:func:`neighbourhood_codes` at some cells only; ``padded`` has a one-cell border."""
    codes = np.zeros(rows.shape, dtype=np.uint8)
    for bit, (dr, dc) in enumerate(_RING):
        codes |= padded[rows + 1 + dr, cols + 1 + dc].astype(np.uint8) << np.uint8(bit)
    return codes


@functools.cache
def _template_table() -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """For all 256 3x3 templates: neighbour count B(P) and 0->1 transitions A(P) (Zhang-Suen)."""
    codes = np.arange(256, dtype=np.uint16)
    bits = (codes[:, None] >> np.arange(8)) & 1
    count = bits.sum(axis=1).astype(np.uint8)
    transitions = ((bits == 0) & (np.roll(bits, -1, axis=1) == 1)).sum(axis=1).astype(np.uint8)
    return count, transitions


def cell_classes(skeleton: NDArray[np.bool_]) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Junction and end cells of a skeleton by 3x3 templates (Bahrman et al., Fig. 2a-b).

    A cell is a junction when walking round its eight neighbours meets three or more
    separate runs of skeleton cells (crossing number A(P) >= 3); it is an end when it has
    one neighbour, or two that touch each other (A(P) = 1).

    Parameters
    ----------
    skeleton : ndarray of shape (H, W), bool

    Returns
    -------
    junctions, ends : ndarray of shape (H, W), bool
    """
    count, transitions = _template_table()
    rows, cols = np.nonzero(skeleton)
    codes = _codes_at(np.pad(skeleton, 1), rows, cols)
    b = count[codes]
    a = transitions[codes]
    junctions = np.zeros_like(skeleton, dtype=bool)
    ends = np.zeros_like(skeleton, dtype=bool)
    junctions[rows, cols] = a >= 3
    ends[rows, cols] = (b == 1) | ((b == 2) & (a == 1))
    return junctions, ends


@dataclass(frozen=True)
class SkeletonEdge:
    """A traced branch of the skeleton between two nodes.

    Attributes
    ----------
    source, target : int
        Node indices; equal for a loop that leaves and returns to one junction.
    cells : ndarray of shape (m, 2), intp
        (row, col) from the source node's cell to the target node's cell, inclusive.
    length : float
        Length along the cells, cells (steps of 1 and sqrt 2).
    """

    source: int
    target: int
    cells: NDArray[np.intp]
    length: float


@dataclass(frozen=True)
class SkeletonGraph:
    """A skeleton traced into nodes (junctions, ends) and edges (branches).

    Attributes
    ----------
    node_cells : ndarray of shape (n, 2), intp
        (row, col) of each node.
    node_kinds : ndarray of shape (n,), int8
        :data:`JUNCTION` or :data:`LEAF` (a loop without junctions is cut at a
        junction-kind node).
    edges : list of SkeletonEdge
    merged_cells : ndarray of shape (k, 2), intp
        Cells of former junctions that pruning left with two branches (corner candidates).
    """

    node_cells: NDArray[np.intp]
    node_kinds: NDArray[np.int8]
    edges: list[SkeletonEdge]
    merged_cells: NDArray[np.intp]

    def degrees(self) -> NDArray[np.intp]:
        """Number of edge ends at each node, shape (n,)."""
        deg = np.zeros(len(self.node_cells), dtype=np.intp)
        for edge in self.edges:
            deg[edge.source] += 1
            deg[edge.target] += 1
        return deg


def _path_length(cells: NDArray[np.intp]) -> float:
    if len(cells) < 2:
        return 0.0
    steps = np.diff(cells, axis=0).astype(np.float64)
    return float(np.hypot(steps[:, 0], steps[:, 1]).sum())


def _order_paths(
    path: NDArray[np.bool_], labels: NDArray[np.int32]
) -> tuple[NDArray[np.intp], NDArray[np.int32]]:
    """Order the cells of every simple path component from one end to the other.

    Two sweeps of Dijkstra over the 8-neighbour graph of path cells: the farthest cell from
    any cell of a path is one of its ends, and distance from that end orders the path.

    Returns the flat indices of path cells in order and the component of each.
    """
    flat = np.flatnonzero(path)
    index = np.full(path.size, -1, dtype=np.int64)
    index[flat] = np.arange(flat.size)
    height, width = path.shape
    rows, cols = np.divmod(flat, width)
    src: list[NDArray[np.int64]] = []
    dst: list[NDArray[np.int64]] = []
    wts: list[NDArray[np.float64]] = []
    for dr, dc, weight in ((0, 1, 1.0), (1, 0, 1.0), (1, 1, _SQRT2), (1, -1, _SQRT2)):
        r2, c2 = rows + dr, cols + dc
        ok = (r2 < height) & (c2 >= 0) & (c2 < width)
        nb = np.full(flat.size, -1, dtype=np.int64)
        nb[ok] = index[r2[ok] * width + c2[ok]]
        ok = nb >= 0
        src.append(np.flatnonzero(ok))
        dst.append(nb[ok])
        wts.append(np.full(int(ok.sum()), weight))
    n = flat.size
    graph = coo_matrix(
        (np.concatenate(wts), (np.concatenate(src), np.concatenate(dst))), shape=(n, n)
    ).tocsr()
    comp = labels.ravel()[flat]
    # one seed per component: its first cell in raster order
    first = np.unique(comp, return_index=True)[1]
    dist = dijkstra(graph, directed=False, indices=first, min_only=True)
    order = np.lexsort((dist, comp))
    last = np.r_[np.flatnonzero(np.diff(comp[order])), n - 1]
    far = order[last]
    dist = dijkstra(graph, directed=False, indices=far, min_only=True)
    order = np.lexsort((dist, comp))
    return flat[order], comp[order]


def trace_skeleton(skeleton: NDArray[np.bool_]) -> SkeletonGraph:
    """Trace a skeleton into junction and end nodes joined by ordered branches (Bahrman et al.).

    Parameters
    ----------
    skeleton : ndarray of shape (H, W), bool
        One cell wide, as from :func:`thin`.

    Returns
    -------
    SkeletonGraph
    """
    if skeleton.ndim != 2:
        raise TopologyError(f"skeleton must be 2-D, got shape {skeleton.shape}")
    skel = skeleton.astype(bool, copy=True)
    junctions, ends = cell_classes(skel)
    count, transitions = _template_table()
    rows, cols = np.nonzero(skel)
    padded = np.pad(skel, 1)
    counts = count[_codes_at(padded, rows, cols)]
    # where lines cross on a slant, thinning can leave a 2x2 block (or a cell with four
    # neighbours) in which no single cell has three separate runs: a junction all the same
    in_block = np.zeros(rows.shape, dtype=bool)
    for dr, dc in ((0, 0), (0, -1), (-1, 0), (-1, -1)):
        r0, c0 = rows + 1 + dr, cols + 1 + dc
        in_block |= (
            padded[r0, c0] & padded[r0 + 1, c0] & padded[r0, c0 + 1] & padded[r0 + 1, c0 + 1]
        )
    is_junction = junctions[rows, cols] | in_block | (counts >= 4)
    for _ in range(4):
        # a branch cell that still splits three ways once the junction cells are removed
        # belongs to the junction too (junctions of Zhang-Suen skeletons are often 2-3
        # cells), and so does a cell beside a junction with three skeleton neighbours,
        # which would join two of its branches diagonally past it
        flags = np.zeros_like(padded)
        flags[rows + 1, cols + 1] = is_junction
        path_padded = padded & ~flags
        splits = transitions[_codes_at(path_padded, rows, cols)] >= 3
        beside = _codes_at(flags, rows, cols) > 0
        more = ~is_junction & (splits | ((counts >= 3) & beside))
        if not more.any():
            break
        is_junction |= more
    junctions[rows, cols] = is_junction
    width = skel.shape[1]
    # closed loops with no junction and no end: cut each at its first cell
    path = skel & ~junctions
    plabels, pcount = ndi.label(path, structure=_EIGHT)
    if pcount:
        near_junction = ndi.binary_dilation(junctions, structure=_EIGHT)
        touched = np.zeros(pcount + 1, dtype=bool)
        touched[np.unique(plabels[ends | (near_junction & path)])] = True
        loops = np.flatnonzero(~touched[1:]) + 1
        if loops.size:
            first_cell = np.unique(plabels.ravel(), return_index=True)[1]
            junctions.ravel()[first_cell[loops]] = True
            path = skel & ~junctions
            plabels, pcount = ndi.label(path, structure=_EIGHT)
    jlabels, jcount = ndi.label(junctions, structure=_EIGHT)
    padded_j = np.pad(jlabels, 1)

    node_cells: list[tuple[int, int]] = []
    node_kinds: list[int] = []
    # junction clusters: the member cell nearest to the cluster's centroid
    if jcount:
        jr, jc = np.nonzero(jlabels)
        jl = jlabels[jr, jc]
        sizes = np.bincount(jl, minlength=jcount + 1).astype(np.float64)
        mr = np.bincount(jl, weights=jr, minlength=jcount + 1) / np.maximum(sizes, 1)
        mc = np.bincount(jl, weights=jc, minlength=jcount + 1) / np.maximum(sizes, 1)
        d2 = (jr - mr[jl]) ** 2 + (jc - mc[jl]) ** 2
        order = np.lexsort((d2, jl))
        firsts = order[np.r_[0, np.flatnonzero(np.diff(jl[order])) + 1]]
        for k in firsts:
            node_cells.append((int(jr[k]), int(jc[k])))
            node_kinds.append(JUNCTION)

    def touching(r: int, c: int) -> list[int]:
        window = padded_j[r : r + 3, c : c + 3]
        return sorted(int(v) - 1 for v in np.unique(window[window > 0]))

    def leaf(r: int, c: int) -> int:
        node_cells.append((int(r), int(c)))
        node_kinds.append(LEAF)
        return len(node_cells) - 1

    edges: list[SkeletonEdge] = []
    if pcount:
        ordered, comp = _order_paths(path, plabels)
        bounds = np.r_[0, np.flatnonzero(np.diff(comp)) + 1, comp.size]
        for start, stop in itertools.pairwise(bounds):
            rr, cc = np.divmod(ordered[start:stop], width)
            cells = np.column_stack((rr, cc)).astype(np.intp)
            first = touching(int(rr[0]), int(cc[0]))
            last = touching(int(rr[-1]), int(cc[-1]))
            if len(cells) == 1:
                if not first:
                    continue  # an isolated dot
                src = first[0]
                dst = first[1] if len(first) > 1 else leaf(rr[0], cc[0])
            else:
                src = first[0] if first else leaf(rr[0], cc[0])
                others = [j for j in last if j != src]
                dst = others[0] if others else last[0] if last else leaf(rr[-1], cc[-1])
            full = cells
            if node_kinds[src] == JUNCTION:
                full = np.vstack((np.array(node_cells[src], dtype=np.intp), full))
            if node_kinds[dst] == JUNCTION:
                full = np.vstack((full, np.array(node_cells[dst], dtype=np.intp)))
            edges.append(SkeletonEdge(src, dst, full, _path_length(full)))
    cells_arr = np.array(node_cells, dtype=np.intp).reshape(-1, 2)
    return SkeletonGraph(
        node_cells=cells_arr,
        node_kinds=np.array(node_kinds, dtype=np.int8),
        edges=edges,
        merged_cells=np.empty((0, 2), dtype=np.intp),
    )


def prune_spurs(
    graph: SkeletonGraph, clearance: NDArray[np.float64], spur_length: float
) -> SkeletonGraph:
    """Remove short dangling branches, then join branches at nodes left with two of them.

    A branch that ends in a leaf is a spur when its leaf lies within ``clearance(junction)
    + spur_length`` of its junction, i.e. it hardly leaves the junction's clearance disc
    (corners of rooms and bumps in walls grow such branches). Pruning repeats until no
    spur is left.

    Parameters
    ----------
    graph : SkeletonGraph
    clearance : ndarray of shape (H, W), float
        Distance to the nearest obstacle, cells.
    spur_length : float
        Cells.

    Returns
    -------
    SkeletonGraph
        With ``merged_cells`` holding the cells of junctions that pruning turned into plain
        branch cells.
    """
    cells = graph.node_cells
    kinds = graph.node_kinds.copy()
    edges: dict[int, SkeletonEdge] = dict(enumerate(graph.edges))
    incident: dict[int, set[int]] = defaultdict(set)
    for key, edge in edges.items():
        incident[edge.source].add(key)
        incident[edge.target].add(key)
    merged: list[tuple[int, int]] = []
    next_key = len(edges)

    def degree(node: int) -> int:
        return sum(2 if edges[k].source == edges[k].target else 1 for k in incident[node])

    changed = True
    while changed:
        changed = False
        # 1) cut spurs (leaf branches that stay within their junction's clearance disc)
        for key in list(edges):
            if key not in edges or edges[key].source == edges[key].target:
                continue
            edge = edges[key]
            for leaf, root in ((edge.source, edge.target), (edge.target, edge.source)):
                if kinds[leaf] != LEAF or degree(leaf) != 1 or degree(root) < 3:
                    continue
                reach = float(np.hypot(*(cells[leaf] - cells[root])))
                r0, c0 = cells[root]
                if reach <= clearance[r0, c0] + spur_length:
                    del edges[key]
                    incident[edge.source].discard(key)
                    incident[edge.target].discard(key)
                    changed = True
                    break
        # 2) join the two branches at every node now left with exactly two
        for node in range(len(cells)):
            if kinds[node] != JUNCTION or len(incident[node]) != 2 or degree(node) != 2:
                continue
            k1, k2 = sorted(incident[node])
            e1, e2 = edges[k1], edges[k2]
            c1 = e1.cells if e1.target == node else e1.cells[::-1]
            a = e1.source if e1.target == node else e1.target
            c2 = e2.cells if e2.source == node else e2.cells[::-1]
            b = e2.target if e2.source == node else e2.source
            joined = np.vstack((c1, c2[1:]))
            for k in (k1, k2):
                del edges[k]
                incident[a].discard(k)
                incident[b].discard(k)
                incident[node].discard(k)
            new = SkeletonEdge(a, b, joined, e1.length + e2.length)
            edges[next_key] = new
            incident[a].add(next_key)
            incident[b].add(next_key)
            next_key += 1
            merged.append((int(cells[node][0]), int(cells[node][1])))
            kinds[node] = -1  # no longer a node
            changed = True
    # renumber the surviving nodes
    used = sorted({e.source for e in edges.values()} | {e.target for e in edges.values()})
    renum = {old: new for new, old in enumerate(used)}
    out_edges = [
        SkeletonEdge(renum[e.source], renum[e.target], e.cells, e.length)
        for _, e in sorted(edges.items())
    ]
    return SkeletonGraph(
        node_cells=cells[used].reshape(-1, 2),
        node_kinds=kinds[used].astype(np.int8),
        edges=out_edges,
        merged_cells=np.array(merged, dtype=np.intp).reshape(-1, 2),
    )


def normal_widths(
    cells: NDArray[np.intp], free: NDArray[np.bool_], max_reach: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Normals on a traced branch and the free width along them (Bahrman et al., Fig. 2c).

    The tangent at ``P_i`` averages the point pairs ``(P_{i+1}, P_{i+2})`` and
    ``(P_{i-1}, P_{i-2})`` (Bahrman et al.); the normal is perpendicular to it, and a ray cast
    both ways along it measures the clearance on either side.

    Parameters
    ----------
    cells : ndarray of shape (m, 2), intp
        Ordered (row, col) of one branch.
    free : ndarray of shape (H, W), bool
        The space the rays travel in; cells outside the grid are obstacles.
    max_reach : float
        Longest ray, cells.

    Returns
    -------
    normals : ndarray of shape (m, 2), float
        Unit normals (d_row, d_col).
    left, right : ndarray of shape (m,), float
        Free distance along ``+normal`` and ``-normal``, cells.
    """
    p = cells.astype(np.float64)
    m = len(p)
    idx = np.arange(m)

    def at(k: NDArray[np.intp]) -> NDArray[np.float64]:
        return p[np.clip(k, 0, m - 1)]

    ahead = (at(idx + 1) + at(idx + 2)) / 2.0
    behind = (at(idx - 1) + at(idx - 2)) / 2.0
    tangent = ahead - behind
    norm = np.hypot(tangent[:, 0], tangent[:, 1])
    norm[norm == 0] = 1.0
    tangent /= norm[:, None]
    normals = np.column_stack((tangent[:, 1], -tangent[:, 0]))
    left = _ray_lengths(p, normals, free, max_reach)
    right = _ray_lengths(p, -normals, free, max_reach)
    return normals, left, right


def _ray_lengths(
    origins: NDArray[np.float64],
    directions: NDArray[np.float64],
    free: NDArray[np.bool_],
    max_reach: float,
    step: float = 0.5,
) -> NDArray[np.float64]:
    """Distance from each origin along its direction to the first non-free cell, cells."""
    height, width = free.shape
    out = np.full(len(origins), max_reach)
    alive = np.ones(len(origins), dtype=bool)
    for t in np.arange(step, max_reach + step, step):
        if not alive.any():
            break
        pos = origins[alive] + t * directions[alive]
        r = np.rint(pos[:, 0]).astype(np.intp)
        c = np.rint(pos[:, 1]).astype(np.intp)
        inside = (r >= 0) & (r < height) & (c >= 0) & (c < width)
        hit = ~inside
        hit[inside] = ~free[r[inside], c[inside]]
        ids = np.flatnonzero(alive)[hit]
        out[ids] = t - step / 2.0
        alive[ids] = False
    return out


def door_hypotheses(
    graph: SkeletonGraph,
    free: NDArray[np.bool_],
    clearance: NDArray[np.float64],
    *,
    adaptive_factor: float | None = 0.5,
    constant_width: float | None = None,
    max_depth: float = 20.0,
) -> list[CriticalLine]:
    """Door hypotheses: skeleton normals much shorter than usual (Bahrman et al.).

    Bahrman et al. calls a normal a critical line when its length is below a threshold: either
    adaptive, ``adaptive_factor`` times the mean length of all normals on the skeleton
    ("total side clearance"), or a constant width. Along every run of consecutive cells
    under the threshold the shortest normal is kept; runs longer than ``max_depth`` are
    narrow corridors rather than doors and are skipped.

    Parameters
    ----------
    graph : SkeletonGraph
    free : ndarray of shape (H, W), bool
        Space the normals are measured in.
    clearance : ndarray of shape (H, W), float
        Distance transform of the space the skeleton was built on, cells.
    adaptive_factor : float or None
        Scale of the adaptive threshold; None to use ``constant_width`` only.
    constant_width : float or None
        Constant threshold, cells; when both are given, the smaller applies.
    max_depth : float
        Longest run of narrow cells that still counts as a door, cells.

    Returns
    -------
    list of CriticalLine
    """
    if adaptive_factor is None and constant_width is None:
        raise TopologyError("door_hypotheses needs adaptive_factor or constant_width")
    if not graph.edges:
        return []
    reach = float(2.0 * clearance.max() + 4.0)
    per_edge = []
    for edge in graph.edges:
        normals, left, right = normal_widths(edge.cells, free, reach)
        per_edge.append((edge, normals, left, right))
    all_widths = np.concatenate([left + right for _, _, left, right in per_edge])
    thresholds = []
    if adaptive_factor is not None:
        thresholds.append(adaptive_factor * float(all_widths.mean()))
    if constant_width is not None:
        thresholds.append(constant_width)
    threshold = min(thresholds)
    lines: list[CriticalLine] = []
    for edge, normals, left, right in per_edge:
        widths = left + right
        narrow = widths < threshold
        narrow[[0, -1]] = False  # never at a junction or an end
        if not narrow.any():
            continue
        runs, count = ndi.label(narrow)
        for k in range(1, count + 1):
            members = np.flatnonzero(runs == k)
            if len(members) > max_depth:
                continue
            i = int(members[np.argmin(widths[members])])
            p = edge.cells[i].astype(np.float64)
            ends = np.vstack((p + left[i] * normals[i], p - right[i] * normals[i]))
            r, c = edge.cells[i]
            lines.append(CriticalLine(p, ends, float(widths[i]), float(clearance[r, c])))
    return lines
