"""Regions between critical lines, the region graph (Thrun and Bücken 1996; Bahrman et al.)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import networkx as nx
import numpy as np
from networkx.utils import UnionFind
from numpy.typing import NDArray
from scipy import ndimage as ndi

from merging.topology.binarize import BinaryMaps, binarize
from merging.topology.config import TopologyConfig
from merging.topology.critical import CriticalLine, rasterize_lines
from merging.topology.errors import TopologyError
from merging.topology.frame import GridFrame
from merging.topology.skeleton import door_hypotheses, prune_spurs, thin, trace_skeleton
from merging.topology.voronoi import critical_lines, critical_points
from schemas import OccupancyGrid

__all__ = [
    "Method",
    "Region",
    "RegionLine",
    "RegionSegmentation",
    "WindowedSegmentation",
    "label_regions",
    "region_borders",
    "segment_regions",
    "segment_window",
]

Method = Literal["thrun", "bahrman"]
"""Which critical lines cut the regions: Thrun and Bücken's points or Bahrman et al.'s normals."""

_FOUR = ndi.generate_binary_structure(2, 1)
_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class Region:
    """One region of free space.

    Attributes
    ----------
    id : int
        Its label in :attr:`RegionSegmentation.labels` (1, 2, ...).
    area : float
        Square metres.
    centre : tuple of float
        (x, y) in the grid's map frame, metres: on the skeleton when the region has skeleton
        cells (Bahrman et al., Fig. 2d), else its free cell nearest to its centre of gravity.
    centre_cell : tuple of int
        (row, col) of the centre.
    width : float
        Widest free width inside the region (twice its largest clearance), metres.
    typical_width : float
        Median free width along the region's skeleton, metres (``width`` when the region
        has no skeleton cell): a corridor's width even where the region has a wide spot.
    """

    id: int
    area: float
    centre: tuple[float, float]
    centre_cell: tuple[int, int]
    width: float
    typical_width: float


@dataclass(frozen=True)
class RegionLine:
    """A critical line kept as a border between two regions.

    Attributes
    ----------
    regions : tuple of int
        The ids of the two regions it separates (smaller first).
    segment : ndarray of shape (2, 2), float
        Its two ends (x, y) in the map frame, metres.
    point : tuple of float
        The critical point (x, y), metres.
    point_cell : tuple of int
        (row, col) of the critical point.
    width : float
        Free width across the passage, metres.
    line : CriticalLine
        The same line in (full-grid) cell coordinates.
    """

    regions: tuple[int, int]
    segment: NDArray[np.float64]
    point: tuple[float, float]
    point_cell: tuple[int, int]
    width: float
    line: CriticalLine


@dataclass(frozen=True)
class RegionSegmentation:
    """Free space cut into regions by critical lines, and the region graph.

    Attributes
    ----------
    labels : ndarray of shape (H, W), int32
        Region id of every cell; 0 = not free (or an isolated free pocket smaller than
        ``min_region_area``, which belongs to no region).
    regions : list of Region
        In id order.
    lines : list of RegionLine
        The critical lines that separate regions.
    graph : networkx.Graph
        Nodes are region ids (attributes ``area``, ``centre``, ``width``); an edge joins two
        regions that a critical line separates (Thrun and Bücken 1996 step 5), with attributes
        ``lines``
        (indices into ``lines``) and ``width`` (the widest of them, metres).
    frame : GridFrame
        Where the grid sits in its map frame.
    maps : BinaryMaps
        The free space and configuration space the regions were built on.
    skeleton : ndarray of shape (H, W), bool
        Skeleton of the configuration space.
    clearance : ndarray of shape (H, W), float
        Distance to the nearest obstacle of the free space, cells (the configuration
        space is where it exceeds the robot radius).
    method : str
        ``"thrun"`` or ``"bahrman"``.
    """

    labels: NDArray[np.int32]
    regions: list[Region]
    lines: list[RegionLine]
    graph: nx.Graph
    frame: GridFrame
    maps: BinaryMaps
    skeleton: NDArray[np.bool_]
    clearance: NDArray[np.float64]
    method: str


def region_borders(labels: NDArray[np.int32]) -> dict[tuple[int, int], int]:
    """How many 4-neighbour cell pairs each pair of regions shares.

    Parameters
    ----------
    labels : ndarray of shape (H, W), int32
        0 = background.

    Returns
    -------
    dict of (int, int) to int
        Keyed by (smaller id, larger id).
    """
    pairs = []
    for a, b in ((labels[:, :-1], labels[:, 1:]), (labels[:-1, :], labels[1:, :])):
        touch = (a != b) & (a > 0) & (b > 0)
        lo = np.minimum(a[touch], b[touch]).astype(np.int64)
        hi = np.maximum(a[touch], b[touch]).astype(np.int64)
        pairs.append(lo * (int(labels.max()) + 1) + hi)
    keys, counts = np.unique(np.concatenate(pairs), return_counts=True)
    base = int(labels.max()) + 1
    return {(int(k // base), int(k % base)): int(n) for k, n in zip(keys, counts, strict=True)}


class _Union:
    """Region ids in sets with the widest clearance and area of each set.

    networkx's union-find keeps the partition; each set is called by one of its region
    ids, that of the larger-area side of every union (ties: the first argument's), and
    its width and area are kept under that id. The tie-breaks of :func:`label_regions`
    compare these ids, so they do not depend on which member networkx makes the root.
    """

    def __init__(self, widths: NDArray[np.float64], areas: NDArray[np.float64]) -> None:
        self._sets = UnionFind(range(len(widths)))
        self._id = list(range(len(widths)))  # indexed by networkx's root of each set
        self.width = widths.copy()
        self.area = areas.copy()

    def find(self, a: int) -> int:
        root: int = self._sets[a]
        return self._id[root]

    def union(self, a: int, b: int) -> int:
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return ra
        if self.area[ra] < self.area[rb]:
            ra, rb = rb, ra
        self._sets.union(ra, rb)
        self._id[self._sets[ra]] = ra
        self.width[ra] = max(self.width[ra], self.width[rb])
        self.area[ra] += self.area[rb]
        return ra


def _line_sides(line: CriticalLine, labels: NDArray[np.int32], reach: float) -> tuple[int, int]:
    """Labels just either side of a line's critical point, along the line's normal."""
    direction = line.ends[1] - line.ends[0]
    norm = float(np.hypot(*direction))
    if norm == 0:
        return 0, 0
    normal = np.array([direction[1], -direction[0]]) / norm
    height, width = labels.shape
    steps = np.arange(1.0, reach + 1.0)
    sides = []
    for sign in (1.0, -1.0):
        cells = np.rint(line.point + sign * steps[:, None] * normal).astype(np.intp)
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < height) & (cells[:, 1] >= 0)
        inside &= cells[:, 1] < width
        stop = int(np.argmin(inside)) if not inside.all() else len(cells)
        found = labels[cells[:stop, 0], cells[:stop, 1]]
        hit = np.flatnonzero(found > 0)
        sides.append(int(found[hit[0]]) if hit.size else 0)
    return sides[0], sides[1]


def label_regions(
    maps: BinaryMaps,
    lines: Sequence[CriticalLine],
    clearance: NDArray[np.float64],
    resolution: float,
    config: TopologyConfig,
) -> tuple[NDArray[np.int32], list[tuple[int, int, int]]]:
    """Cut free space along critical lines, flood-fill the pieces, merge weak borders.

    The configuration space minus the rasterised lines is flood-filled with 4-connectivity
    (Bahrman et al., "Approximating room hypotheses"); every other free cell joins the nearest
    piece. Then (1) a line is dropped, merging its two sides, when it is not narrow
    compared with them (wider than ``narrowness_ratio`` times the widest point of the
    narrower side), and (2) pieces smaller than ``min_region_area`` join the neighbour they
    share most border with.

    Parameters
    ----------
    maps : BinaryMaps
    lines : sequence of CriticalLine
    clearance : ndarray of shape (H, W), float
        Distance to the nearest obstacle, cells.
    resolution : float
        Metres per cell.
    config : TopologyConfig

    Returns
    -------
    labels : ndarray of shape (H, W), int32
        1..n, 0 = not in a region.
    kept : list of (int, int, int)
        For every line that still separates two regions: (line index, region a, region b).
    """
    # every cell the threshold or the filtering calls free belongs to a region
    free, cspace = maps.free | maps.thresholded, maps.cspace
    barrier, _ = rasterize_lines(lines, free)
    pieces, count = ndi.label(cspace & ~barrier, structure=_FOUR)
    # free cells with no piece: the nearest piece of the same free component, or, for
    # free components with no configuration space at all, a piece of their own
    components, _ = ndi.label(free, structure=_FOUR)
    has_piece = np.zeros(int(components.max()) + 1, dtype=bool)
    has_piece[components[pieces > 0]] = True
    has_piece[0] = True
    orphan = ~has_piece[components]
    if orphan.any():
        extra, n_extra = ndi.label(orphan, structure=_FOUR)
        pieces = np.where(extra > 0, extra + count, pieces).astype(np.int32)
        count += n_extra
    if count == 0:
        return np.zeros(free.shape, dtype=np.int32), []
    near = ndi.distance_transform_edt(pieces == 0, return_distances=False, return_indices=True)
    full = pieces.astype(np.int32, copy=True)
    fill = free & (pieces == 0)
    full[fill] = pieces[near[0][fill], near[1][fill]]

    cell_area = resolution * resolution
    areas = np.bincount(full.ravel(), minlength=count + 1).astype(np.float64) * cell_area
    widths = 2.0 * _label_max(clearance, full, count)
    sets = _Union(widths, areas)

    reach = 3.0 + config.robot_radius / resolution
    sides = [_line_sides(line, pieces, reach) for line in lines]
    separating = [(i, a, b) for i, (a, b) in enumerate(sides) if a > 0 and b > 0 and a != b]
    # (1) weak borders: a line that is not narrow compared with both sides goes
    changed = True
    while changed:
        changed = False
        for i, a, b in separating:
            ra, rb = sets.find(a), sets.find(b)
            if ra == rb:
                continue
            narrow_side = min(sets.width[ra], sets.width[rb])
            if lines[i].width > config.narrowness_ratio * narrow_side:
                sets.union(ra, rb)
                changed = True
    # (2) small regions join the neighbour they share most border with, smallest first
    min_area = config.min_region_area
    borders = region_borders(full)
    neighbours: dict[int, dict[int, int]] = {}
    for (a, b), n in borders.items():
        neighbours.setdefault(a, {})[b] = neighbours.setdefault(a, {}).get(b, 0) + n
        neighbours.setdefault(b, {})[a] = neighbours.setdefault(b, {}).get(a, 0) + n
    # the pieces of every set, kept up to date as sets join (so that a set's border is
    # summed over its own pieces, not found by scanning all of them)
    members: dict[int, list[int]] = {}
    for k in range(1, count + 1):
        members.setdefault(sets.find(k), []).append(k)
    changed = True
    while changed:
        changed = False
        roots = sorted({sets.find(k) for k in range(1, count + 1)}, key=lambda k: sets.area[k])
        for root in roots:
            if sets.find(root) != root or sets.area[root] >= min_area:
                continue
            shared: dict[int, int] = {}
            for k in members[root]:
                for other, n in neighbours.get(k, {}).items():
                    ro = sets.find(other)
                    if ro != root:
                        shared[ro] = shared.get(ro, 0) + n
            if shared:
                best = max(shared.items(), key=lambda kv: (kv[1], -kv[0]))[0]
                joined = sets.union(root, best)
                members[joined].extend(members.pop(best if joined == root else root))
                changed = True
    roots_of = np.array([sets.find(k) for k in range(count + 1)])
    roots_of[0] = 0
    # isolated pockets below the minimum area belong to no region
    small = np.zeros(count + 1, dtype=bool)
    for k in range(1, count + 1):
        small[k] = sets.area[roots_of[k]] < min_area
    roots_of[small] = 0
    # renumber 1..n in the order of each region's first piece (pieces are numbered in
    # raster order, so this is translation-invariant)
    first_piece = np.full(count + 1, count + 1, dtype=np.int64)
    np.minimum.at(first_piece, roots_of[1:], np.arange(1, count + 1))
    used = np.flatnonzero(first_piece <= count)
    used = used[used > 0]
    lut_roots = np.zeros(count + 1, dtype=np.int32)
    lut_roots[used[np.argsort(first_piece[used])]] = np.arange(1, used.size + 1, dtype=np.int32)
    lut = lut_roots[roots_of]
    lut[0] = 0
    labels = lut[full].astype(np.int32)
    kept = []
    for i, a, b in separating:
        la, lb = int(lut[a]), int(lut[b])
        if la > 0 and lb > 0 and la != lb:
            kept.append((i, min(la, lb), max(la, lb)))
    return labels, kept


def _find_lines(
    maps: BinaryMaps,
    skeleton: NDArray[np.bool_],
    clearance: NDArray[np.float64],
    basis: NDArray[np.intp],
    resolution: float,
    config: TopologyConfig,
    method: Method,
) -> list[CriticalLine]:
    robot = config.robot_radius / resolution
    max_width = config.max_critical_width / resolution
    if method == "thrun":
        points = critical_points(
            skeleton, clearance, config.critical_neighbourhood / resolution, min_rise=1.0
        )
        # basis points lie on the real walls (the distance transform is of the free space),
        # so the lines reach the walls without extension
        return critical_lines(
            points, clearance, basis, min_basis_angle=config.min_basis_angle, max_width=max_width
        )
    # spurs are judged in the space the skeleton was built on: the configuration space
    cspace_clearance = np.maximum(clearance - robot, 0.0)
    graph = prune_spurs(trace_skeleton(skeleton), cspace_clearance, config.spur_length / resolution)
    # Bahrman et al.'s adaptive threshold (half the mean normal length), capped by the widest
    # critical line allowed
    found = door_hypotheses(
        graph,
        maps.cspace,
        clearance,
        adaptive_factor=0.5,
        constant_width=max_width - 2 * robot,  # normals are measured in the cspace
        max_depth=1.0 / resolution,
    )
    out = []
    for line in found:
        ends = []
        for end in line.ends:
            v = end - line.point
            n = float(np.hypot(*v))
            ends.append(line.point + v * (1.0 + (robot + 1.5) / max(n, 1e-9)))
        out.append(
            CriticalLine(line.point, np.vstack(ends), line.width + 2 * robot, line.clearance)
        )
    return out


def _label_max(
    values: NDArray[np.float64], labels: NDArray[np.int32], n: int
) -> NDArray[np.float64]:
    """Largest value under each label 0..n, shape (n + 1,)."""
    out = np.zeros(n + 1, dtype=np.float64)
    np.maximum.at(out, labels.ravel(), values.ravel())
    return out


def _crop_box(free: NDArray[np.bool_], margin: int) -> tuple[slice, slice]:
    """The bounding box of the free cells, grown by ``margin`` cells, clipped to the grid."""
    rows = np.flatnonzero(free.any(axis=1))
    cols = np.flatnonzero(free.any(axis=0))
    height, width = free.shape
    return (
        slice(max(0, int(rows[0]) - margin), min(height, int(rows[-1]) + margin + 1)),
        slice(max(0, int(cols[0]) - margin), min(width, int(cols[-1]) + margin + 1)),
    )


def _paste(
    part: NDArray[np.generic], box: tuple[slice, slice], shape: tuple[int, int]
) -> NDArray[np.generic]:
    full = np.zeros(shape, dtype=part.dtype)
    full[box] = part
    return full


def segment_regions(
    grid: OccupancyGrid,
    config: TopologyConfig | None = None,
    *,
    method: Method = "thrun",
) -> RegionSegmentation:
    """Cut a grid's free space into regions separated by critical lines.

    Thrun and Bücken (1996): threshold, Voronoi diagram, critical points and lines, regions,
    region graph;
    with Bahrman et al.'s filtering (gap closing, small-blob removal, robot-radius dilation) and
    area centres on the skeleton. ``method="bahrman"`` cuts along Bahrman et al.'s door hypotheses
    (short skeleton normals) instead of Thrun and Bücken's (1996) critical lines.

    Parameters
    ----------
    grid : OccupancyGrid
    config : TopologyConfig, optional
    method : {"thrun", "bahrman"}

    Returns
    -------
    RegionSegmentation

    Raises
    ------
    TopologyError
        When the grid has no free cell.
    """
    return segment_window(grid, config, method=method).full()


@dataclass(frozen=True)
class WindowedSegmentation:
    """A segmentation computed on the window of a grid around its free cells.

    Everything :func:`segment_regions` derives depends only on the free cells and a margin
    around them, so it is computed on that window: a large map that is mostly unknown
    costs what its known part costs.

    Attributes
    ----------
    window : RegionSegmentation
        Arrays of the window's shape (h, w); every cell coordinate in it (``point_cell``,
        ``line``, ``centre_cell``) is relative to the window's cell (0, 0). Map-frame
        positions (``centre``, ``segment``, ``point``) and ``frame`` are the grid's.
    offset : tuple of int
        (row, col) of the window's cell (0, 0) in the grid, cells.
    shape : tuple of int
        (H, W) of the whole grid, cells.
    """

    window: RegionSegmentation
    offset: tuple[int, int]
    shape: tuple[int, int]

    def full(self) -> RegionSegmentation:
        """The same segmentation on the whole grid (arrays of shape (H, W), grid cells)."""
        seg, shape = self.window, self.shape
        h, w = seg.labels.shape
        box = (
            slice(self.offset[0], self.offset[0] + h),
            slice(self.offset[1], self.offset[1] + w),
        )
        offset = np.array(self.offset, dtype=np.float64)
        lines = []
        for item in seg.lines:
            point = item.line.point + offset
            lines.append(
                RegionLine(
                    regions=item.regions,
                    segment=item.segment,
                    point=item.point,
                    point_cell=(round(point[0]), round(point[1])),
                    width=item.width,
                    line=CriticalLine(
                        point, item.line.ends + offset, item.line.width, item.line.clearance
                    ),
                )
            )
        regions = [
            replace(
                r,
                centre_cell=(r.centre_cell[0] + self.offset[0], r.centre_cell[1] + self.offset[1]),
            )
            for r in seg.regions
        ]
        clearance = _paste(seg.clearance, box, shape).astype(np.float64)
        basis = np.full((2, *shape), -1, dtype=np.intp)
        basis[(slice(None), *box)] = (
            seg.maps.basis + np.array(self.offset, dtype=np.intp)[:, None, None]
        )
        return RegionSegmentation(
            labels=_paste(seg.labels, box, shape).astype(np.int32),
            regions=regions,
            lines=lines,
            graph=seg.graph,
            frame=seg.frame,
            maps=BinaryMaps(
                thresholded=_paste(seg.maps.thresholded, box, shape).astype(bool),
                free=_paste(seg.maps.free, box, shape).astype(bool),
                cspace=_paste(seg.maps.cspace, box, shape).astype(bool),
                clearance=clearance,
                basis=basis,
            ),
            skeleton=_paste(seg.skeleton, box, shape).astype(bool),
            clearance=clearance,
            method=seg.method,
        )


def segment_window(
    grid: OccupancyGrid,
    config: TopologyConfig | None = None,
    *,
    method: Method = "thrun",
) -> WindowedSegmentation:
    """:func:`segment_regions` on the bounding box of the free cells, without pasting back.

    The window is the bounding box of the cells below ``free_threshold``, grown by the gap
    closing radius, the robot radius and 3 cells, clipped to the grid.

    Parameters
    ----------
    grid : OccupancyGrid
    config : TopologyConfig, optional
    method : {"thrun", "bahrman"}

    Returns
    -------
    WindowedSegmentation

    Raises
    ------
    TopologyError
        When the grid has no free cell.
    """
    cfg = config or TopologyConfig()
    if method not in ("thrun", "bahrman"):
        raise TopologyError(f"method must be 'thrun' or 'bahrman', got {method!r}")
    frame = GridFrame.of(grid)
    res = grid.resolution
    cells = grid.to_array()
    known_free = (cells >= 0) & (cells < cfg.free_threshold)
    if not known_free.any():
        raise TopologyError(
            f"the grid ({grid.width} x {grid.height} cells) has no free cell below "
            f"{cfg.free_threshold} % occupancy"
        )
    # work on the bounding box of the free cells: the rest can hold no region
    margin = int(np.ceil((cfg.gap_closing_radius + cfg.robot_radius) / res)) + 3
    box = _crop_box(known_free, margin)
    offset = np.array([box[0].start, box[1].start], dtype=np.float64)
    maps = binarize(cells[box], res, cfg)
    clearance, basis = maps.clearance, maps.basis
    skeleton = thin(maps.cspace)
    lines = _find_lines(maps, skeleton, clearance, basis, res, cfg, method)
    labels, kept = label_regions(maps, lines, clearance, res, cfg)

    n = int(labels.max())
    index = np.arange(1, n + 1)
    areas = np.bincount(labels.ravel(), minlength=n + 1)[1:] * res * res
    widest = _label_max(clearance, labels, n)[1:]
    centres = _centres(labels, skeleton, maps.cspace, n)
    typical = _skeleton_medians(labels, skeleton, clearance, n)
    grid_centres = centres + offset.astype(np.intp)
    centre_xy = frame.cells_to_xy(grid_centres[:, 0], grid_centres[:, 1])
    regions = [
        Region(
            id=int(k),
            area=float(areas[k - 1]),
            centre=(float(centre_xy[k - 1, 0]), float(centre_xy[k - 1, 1])),
            centre_cell=(int(centres[k - 1, 0]), int(centres[k - 1, 1])),
            width=float(2.0 * widest[k - 1] * res),
            typical_width=float(
                2.0 * (typical[k - 1] if typical[k - 1] >= 0 else widest[k - 1]) * res
            ),
        )
        for k in index
    ]
    region_lines: list[RegionLine] = []
    graph = nx.Graph()
    for region in regions:
        graph.add_node(region.id, area=region.area, centre=region.centre, width=region.width)
    for i, a, b in kept:
        line = lines[i]
        ends = line.ends + offset
        point = line.point + offset
        seg = frame.cells_to_xy(ends[:, 0], ends[:, 1])
        pt = frame.cells_to_xy([point[0]], [point[1]])[0]
        region_lines.append(
            RegionLine(
                regions=(a, b),
                segment=seg,
                point=(float(pt[0]), float(pt[1])),
                point_cell=(round(line.point[0]), round(line.point[1])),
                width=float(line.width * res),
                line=line,
            )
        )
        k = len(region_lines) - 1
        if graph.has_edge(a, b):
            graph.edges[a, b]["lines"].append(k)
            graph.edges[a, b]["width"] = max(graph.edges[a, b]["width"], line.width * res)
        else:
            graph.add_edge(a, b, lines=[k], width=float(line.width * res))
    window = RegionSegmentation(
        labels=labels.astype(np.int32, copy=False),
        regions=regions,
        lines=region_lines,
        graph=graph,
        frame=frame,
        maps=maps,
        skeleton=skeleton.astype(bool, copy=False),
        clearance=clearance,
        method=method,
    )
    return WindowedSegmentation(
        window=window,
        offset=(int(box[0].start), int(box[1].start)),
        shape=(grid.height, grid.width),
    )


def _skeleton_medians(
    labels: NDArray[np.int32], skeleton: NDArray[np.bool_], clearance: NDArray[np.float64], n: int
) -> NDArray[np.float64]:
    """Median clearance of each region's skeleton cells, shape (n,); -1 without any."""
    out = np.full(n, -1.0)
    lab = labels[skeleton]
    values = clearance[skeleton]
    keep = lab > 0
    lab, values = lab[keep], values[keep]
    if lab.size == 0:
        return out
    order = np.lexsort((values, lab))
    lab, values = lab[order], values[order]
    starts = np.r_[0, np.flatnonzero(np.diff(lab)) + 1]
    stops = np.r_[starts[1:], lab.size]
    for a, b in zip(starts, stops, strict=True):
        out[lab[a] - 1] = float(np.median(values[a:b]))
    return out


def _centres(
    labels: NDArray[np.int32], skeleton: NDArray[np.bool_], cspace: NDArray[np.bool_], n: int
) -> NDArray[np.intp]:
    """Bahrman et al., Fig. 2d: the region's skeleton cell nearest to its centre of gravity.

    A region without skeleton cells takes its configuration-space cell nearest to its
    centre of gravity, or failing that its nearest cell.
    """
    out = np.zeros((n, 2), dtype=np.intp)
    if n == 0:
        return out
    # centres of gravity from every other row and column (a quarter of the cells: the
    # same centre to well under a cell for any region of 1.5 m² or more)
    sub = labels[::2, ::2]
    rows, cols = np.nonzero(sub)
    lab = sub[rows, cols]
    counts = np.bincount(lab, minlength=n + 1).astype(np.float64)
    gr = 2.0 * np.bincount(lab, weights=rows, minlength=n + 1) / np.maximum(counts, 1)
    gc = 2.0 * np.bincount(lab, weights=cols, minlength=n + 1) / np.maximum(counts, 1)
    missing = np.flatnonzero(counts[1:] == 0) + 1  # slivers missed by the sampling
    for k in missing:
        rr, cc = np.nonzero(labels == k)
        gr[k], gc[k] = rr.mean(), cc.mean()
    done = np.zeros(n + 1, dtype=bool)
    done[0] = True
    for tier in (skeleton & (labels > 0), cspace & (labels > 0), labels > 0):
        r, c = np.nonzero(tier)
        lab_t = labels[r, c]
        pick = ~done[lab_t]
        r, c, lab_t = r[pick], c[pick], lab_t[pick]
        if lab_t.size == 0:
            continue
        d2 = (r - gr[lab_t]) ** 2 + (c - gc[lab_t]) ** 2
        order = np.lexsort((d2, lab_t))
        firsts = order[np.r_[0, np.flatnonzero(np.diff(lab_t[order])) + 1]]
        out[lab_t[firsts] - 1, 0] = r[firsts]
        out[lab_t[firsts] - 1, 1] = c[firsts]
        done[lab_t[firsts]] = True
        if done.all():
            break
    return out
