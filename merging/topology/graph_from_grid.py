"""A topological map in the schemas' vocabulary from an occupancy grid (docs/topology.md).

The pipeline: regions and critical lines (:func:`~merging.topology.regions.segment_regions`,
Thrun and Bücken 1996), the pruned skeleton of the configuration space (Bahrman et al.), junction
kinds and
exits from the virtual rangefinder (the CRS report), door nodes at narrow critical lines, and
links along the skeleton between consecutive nodes.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from networkx.utils import UnionFind
from numpy.typing import NDArray
from scipy import ndimage as ndi
from scipy.spatial import cKDTree

from merging.topology.config import TopologyConfig
from merging.topology.critical import rasterize_lines
from merging.topology.junctions import classify_junction, type_exits
from merging.topology.regions import (
    RegionLine,
    RegionSegmentation,
    WindowedSegmentation,
    segment_window,
)
from merging.topology.skeleton import (
    JUNCTION,
    LEAF,
    SkeletonEdge,
    SkeletonGraph,
    prune_spurs,
    trace_skeleton,
)
from merging.topology.walls import snap_to_walls, wall_orientation
from schemas import MAX_EXITS, Link, LinkKind, Node, NodeKind, OccupancyGrid, normalize_angle

__all__ = ["GridTopology", "extract_topology", "graph_from_grid"]

_SNAP_ANGLE = math.radians(15.0)  # an implied exit snaps to a measured branch this close
_SAME_EXIT = math.radians(20.0)  # exits closer than this are one exit
_MIN_TURN = math.radians(45.0)  # a bend in a branch sharper than this is a corner candidate
_AXIS_NEAR, _AXIS_FAR = 1.0, 2.0  # a branch's axis is fitted this many clearances out
_DOOR_LOOKAHEAD = 1.0  # a branch passing a door within this (past its reach) leads to it, m


@dataclass(frozen=True)
class GridTopology:
    """Everything :func:`extract_topology` derived from a grid.

    Attributes
    ----------
    nodes : list of schemas.Node
        In the grid's map frame.
    links : list of schemas.Link
    segmentation : RegionSegmentation
        The regions, critical lines and region graph the nodes come from.
    skeleton : SkeletonGraph
        The pruned skeleton of the configuration space, cell coordinates.
    """

    nodes: list[Node]
    links: list[Link]
    segmentation: RegionSegmentation
    skeleton: SkeletonGraph


@dataclass
class _Place:
    """A node in the making, in cell coordinates; headings in the grid's cell axes."""

    cell: tuple[int, int]
    kind: NodeKind
    exits: list[float] = field(default_factory=list)
    attributes: dict[str, str | int | float | bool] = field(default_factory=dict)
    position: tuple[float, float] | None = None  # fractional (row, col) when not ``cell``


@dataclass(frozen=True)
class _Branch:
    """A skeleton branch leaving a place: its heading, corridor half-width, and door."""

    heading: float
    half_width: float
    door: bool


class _Context:
    """The arrays every step reads: free space, clearances, doors, the pruned skeleton."""

    def __init__(
        self,
        seg: RegionSegmentation,
        cfg: TopologyConfig,
        res: float,
        offset: tuple[int, int] = (0, 0),
    ) -> None:
        self.res = res
        # the window's cell (0, 0) in the grid; axes are fitted in the grid's cells, so
        # that their rounding does not depend on where the window starts
        self.offset = np.array(offset, dtype=np.intp)
        free = seg.maps.free
        door_lines = [r.line for r in seg.lines if r.width <= cfg.door_max_width]
        self.door_mask = rasterize_lines(door_lines, free)[0] if door_lines else np.zeros_like(free)
        # the rangefinder sees doors as closed: a corridor that ends beside doors is a dead
        # end and a corner with a door in it a corner, as for a robot's own detectors
        obstacles = ~free | self.door_mask
        # only obstacle cells that border free space can be the closest in an arc
        self.obstacles = obstacles & ndi.binary_dilation(
            ~obstacles, structure=np.ones((3, 3), bool)
        )
        self.clearance = seg.clearance
        # spurs are judged in the space the skeleton was built on: the configuration space
        cspace_clearance = np.maximum(seg.clearance - cfg.robot_radius / res, 0.0)
        self.skeleton = prune_spurs(
            trace_skeleton(seg.skeleton), cspace_clearance, cfg.spur_length / res
        )
        self.arcs = [_arc_lengths(e.cells) for e in self.skeleton.edges]

    def half(self, cell: tuple[int, int] | NDArray[np.intp]) -> float:
        return max(float(self.clearance[int(cell[0]), int(cell[1])]), 1.0)

    def centred(self, cell: tuple[int, int]) -> tuple[int, int]:
        """The centre of the largest free disc within half a clearance of ``cell``.

        Thinning puts a junction's cell a little off where the corridors' centre lines
        meet, differently for every rotation of the grid; the point of greatest clearance
        nearby does not move with the raster.
        """
        radius = max(1.5, 0.5 * self.half(cell))
        reach = math.ceil(radius)
        height, width = self.clearance.shape
        r0, r1 = max(0, cell[0] - reach), min(height, cell[0] + reach + 1)
        c0, c1 = max(0, cell[1] - reach), min(width, cell[1] + reach + 1)
        rr, cc = np.mgrid[r0:r1, c0:c1]
        inside = (rr - cell[0]) ** 2 + (cc - cell[1]) ** 2 <= radius * radius
        values = np.where(inside, self.clearance[r0:r1, c0:c1], -1.0)
        top = values >= values.max() - 0.5
        mean = np.array([rr[top].mean(), cc[top].mean()])
        k = int(np.argmin((rr[top] - mean[0]) ** 2 + (cc[top] - mean[1]) ** 2))
        return int(rr[top][k]), int(cc[top][k])

    def dead_end(self, k: int, start: int, sign: int) -> tuple[int, int]:
        """Where a dead end's corridor reaches its full width, walking in from its tip.

        The tip of a skeleton branch wanders with the raster (and with how its corner spurs
        were pruned); the first cell whose clearance reaches the corridor's half-width, about
        one half-width from the end wall, does not.
        """
        edge = self.skeleton.edges[k]
        arc = self.arcs[k]
        j = _index_at(arc, start, sign, 1.5 / self.res)
        lo, hi = sorted((start, j))
        part = edge.cells[lo : hi + 1]
        values = self.clearance[part[:, 0], part[:, 1]]
        target = float(np.median(values)) - 1.0
        order = np.arange(len(part)) if sign > 0 else np.arange(len(part))[::-1]
        reached = order[values[order] >= target]
        cell = part[reached[0]] if reached.size else edge.cells[start]
        return int(cell[0]), int(cell[1])

    def branch(self, k: int, start: int, sign: int, origin: tuple[int, int]) -> _Branch:
        """The branch along edge ``k`` from index ``start`` in direction ``sign``."""
        edge = self.skeleton.edges[k]
        arc = self.arcs[k]
        own = self.half(origin)
        reach = max(2.0 * own, 0.5 / self.res)
        j = _index_at(arc, start, sign, reach)
        d = edge.cells[j] - np.asarray(origin)
        if not d.any():
            d = edge.cells[min(max(start + sign, 0), len(edge.cells) - 1)] - edge.cells[start]
        # the heading is the axis of the branch beyond the place's own clearance disc (a
        # least-squares line through its cells), which a wiggle of the skeleton hardly turns
        far = _index_at(arc, start, sign, max(_AXIS_FAR * own, own + 0.5 / self.res))
        if self.skeleton.node_kinds[edge.target if sign > 0 else edge.source] == LEAF:
            # stop short of a dead end's tip, which bends towards a corner of the end wall
            tip = len(edge.cells) - 1 if sign > 0 else 0
            short = _index_at(arc, tip, -sign, 2.0 * self.half(edge.cells[tip]))
            far = min(far, short) if sign > 0 else max(far, short)
        lo, hi = sorted((_index_at(arc, start, sign, _AXIS_NEAR * own), far))
        axis_cells = (edge.cells[lo : hi + 1] + self.offset).astype(np.float64)
        if len(axis_cells) >= 4:
            centred = axis_cells - axis_cells.mean(axis=0)
            axis = np.linalg.svd(centred, full_matrices=False)[2][0]
            if float(axis @ d) < 0:
                axis = -axis
            d = axis
        heading = math.atan2(float(d[0]), float(d[1]))
        lo, hi = sorted((start, j))
        part = edge.cells[lo : hi + 1]
        half = max(float(np.median(self.clearance[part[:, 0], part[:, 1]])), 1.0)
        near = np.abs(arc - arc[start]) <= reach + _DOOR_LOOKAHEAD / self.res
        if sign > 0:
            near[:start] = False
        else:
            near[start + 1 :] = False
        door = bool(self.door_mask[edge.cells[near, 0], edge.cells[near, 1]].any())
        return _Branch(heading, half, door)


def _arc_lengths(cells: NDArray[np.intp]) -> NDArray[np.float64]:
    if len(cells) < 2:
        return np.zeros(len(cells))
    steps = np.hypot(*np.diff(cells, axis=0).T.astype(np.float64))
    return np.concatenate(([0.0], np.cumsum(steps)))


def _index_at(arc: NDArray[np.float64], start: int, sign: int, reach: float) -> int:
    """Index of the cell ``reach`` along the branch from ``start`` (clipped to its end)."""
    target = arc[start] + sign * reach
    if sign > 0:
        return int(min(np.searchsorted(arc, target), len(arc) - 1))
    return int(max(np.searchsorted(arc, target) - 1, 0))


def _dedupe_angles(angles: list[float]) -> list[float]:
    out: list[float] = []
    for a in angles:
        if all(abs(normalize_angle(a - b)) > _SAME_EXIT for b in out):
            out.append(normalize_angle(a))
    return out[:MAX_EXITS]


def _snap(implied: list[float], measured: list[float]) -> list[float]:
    """Replace each implied exit by the measured branch within _SNAP_ANGLE, if any (a
    measured branch bends where the skeleton enters a junction; the implied exits of a
    the CRS report type are at right angles to the entry)."""
    out = []
    for a in implied:
        best = min(measured, key=lambda m: abs(normalize_angle(a - m)), default=None)
        if best is not None and abs(normalize_angle(a - best)) <= _SNAP_ANGLE:
            out.append(best)
        else:
            out.append(a)
    return _dedupe_angles(out)


def _classified(
    ctx: _Context, cell: tuple[int, int], branches: list[_Branch]
) -> tuple[NodeKind | None, list[float], dict[str, str | int | float | bool]]:
    """Kind, exits and attributes of a place from its corridor branches (the CRS report).

    Robots arrive along corridors, so branches that lead through a door are neither
    entries nor exits (unless every branch does).
    """
    corridors = [b for b in branches if not b.door] or branches
    headings = [b.heading for b in corridors]
    reading = classify_junction(ctx.obstacles, cell, headings, [b.half_width for b in corridors])
    attributes: dict[str, str | int | float | bool] = {
        "junction_type": reading.junction_type,
        "confidence": round(reading.confidence, 3),
    }
    if reading.kind is None or reading.kind == "opening":
        return reading.kind, _dedupe_angles(headings), attributes
    return (
        reading.kind,
        _snap(type_exits(reading.junction_type, reading.entry), headings),
        attributes,
    )


def graph_from_grid(
    grid: OccupancyGrid, config: TopologyConfig | None = None
) -> tuple[list[Node], list[Link]]:
    """Landmark nodes and links of a grid, ready to merge like a robot's topological map.

    Nodes are junctions (``corner``, ``t_junction``, ``x_junction``, ``dead_end``;
    ``opening`` where a corridor opens into a wide area; ``unknown`` for a skeleton
    junction the rangefinder reads as a straight corridor) with their exits, ``door``
    nodes at critical lines no wider than ``door_max_width``, and with
    ``config.room_nodes`` one ``room`` node per region. Junction kinds come from seed
    003's fuzzy rangefinder with doors seen as closed, so that a corridor's junctions read
    as a robot driving the corridor would map them. Positions and exits are in the grid's
    map frame (``grid.origin``, yaw included). Links follow the skeleton between
    consecutive nodes: ``length`` along the skeleton, ``bearing`` from source to target,
    ``kind`` ``door`` (to or from a door), ``open_space`` (median free width above
    ``corridor_max_width``) or ``corridor``.

    Parameters
    ----------
    grid : OccupancyGrid
    config : TopologyConfig, optional

    Returns
    -------
    nodes : list of schemas.Node
        Ids unique (``j<n>`` for junctions, ``door<n>``, ``room<n>``).
    links : list of schemas.Link
        At most one per pair of nodes (the shortest), never from a node to itself.

    Raises
    ------
    TopologyError
        When the grid has no free cell.
    """
    cfg = config or TopologyConfig()
    nodes, links, _ = _derive(segment_window(grid, cfg), cfg)
    return nodes, links


def extract_topology(grid: OccupancyGrid, config: TopologyConfig | None = None) -> GridTopology:
    """Like :func:`graph_from_grid`, and also return the intermediate structures.

    Parameters
    ----------
    grid : OccupancyGrid
    config : TopologyConfig, optional

    Returns
    -------
    GridTopology
    """
    cfg = config or TopologyConfig()
    windowed = segment_window(grid, cfg)
    nodes, links, skeleton = _derive(windowed, cfg)
    return GridTopology(
        nodes=nodes,
        links=links,
        segmentation=windowed.full(),
        skeleton=_shifted(skeleton, windowed.offset),
    )


def _shifted(sk: SkeletonGraph, offset: tuple[int, int]) -> SkeletonGraph:
    """The same skeleton graph with its cells moved by ``offset`` (row, col) cells."""
    shift = np.array(offset, dtype=np.intp)
    return SkeletonGraph(
        node_cells=sk.node_cells + shift,
        node_kinds=sk.node_kinds,
        edges=[SkeletonEdge(e.source, e.target, e.cells + shift, e.length) for e in sk.edges],
        merged_cells=sk.merged_cells + shift,
    )


def _derive(
    windowed: WindowedSegmentation, cfg: TopologyConfig
) -> tuple[list[Node], list[Link], SkeletonGraph]:
    """Nodes, links and pruned skeleton (window cells) of a segmentation's window.

    Every step runs on the window around the free cells (:func:`segment_window`); only
    the nodes' positions are put back into the grid's cells and map frame.
    """
    seg = windowed.window
    res = seg.frame.resolution
    ctx = _Context(seg, cfg, res, windowed.offset)
    sk = ctx.skeleton
    edges = sk.edges
    merge_cells = cfg.junction_merge_distance / res

    internal, find, groups = _junction_groups(ctx, merge_cells)
    places: list[_Place] = []
    group_place: dict[int, int] = {}
    for root, members in sorted(groups.items()):
        group_place[root] = len(places)
        places.append(_group_place(ctx, sk, members, root, internal, find))

    locate = _SkeletonIndex(edges, seg.labels.shape)
    stations: dict[int, list[tuple[int, int]]] = {}  # edge -> [(index along it, place)]
    node_cells = np.array([pl.cell for pl in places], dtype=np.float64).reshape(-1, 2)
    for k, i in _corner_candidates(ctx, internal, node_cells, merge_cells, locate):
        cell = ctx.centred((int(edges[k].cells[i][0]), int(edges[k].cells[i][1])))
        branches = [ctx.branch(k, i, 1, cell), ctx.branch(k, i, -1, cell)]
        kind, exits, attributes = _classified(ctx, cell, branches)
        corridors = sum(not b.door for b in branches)
        # a bend reads as a corner; a bend where one side is a door ends the corridor
        if (kind == "corner" and corridors == 2) or (kind == "dead_end" and corridors == 1):
            places.append(_Place(cell, kind, exits, attributes))
            stations.setdefault(k, []).append((i, len(places) - 1))

    rooms = _room_ids(seg, cfg)
    for region_line in seg.lines:
        if region_line.width > cfg.door_max_width:
            continue
        hit = locate.find(region_line.point_cell, 3.0 + cfg.robot_radius / res)
        cell = region_line.point_cell
        if hit is not None:
            cell = (int(edges[hit[0]].cells[hit[1]][0]), int(edges[hit[0]].cells[hit[1]][1]))
        centre, door_exits = _door_geometry(seg, region_line, rooms, windowed.offset)
        a, b = region_line.regions
        places.append(
            _Place(
                cell,
                "door",
                door_exits,
                {"width": round(region_line.width, 3), "regions": f"{a},{b}"},
                position=centre,
            )
        )
        if hit is not None:
            stations.setdefault(hit[0], []).append((hit[1], len(places) - 1))
    if cfg.room_nodes:
        for region in seg.regions:
            hit = locate.find(region.centre_cell, math.inf)
            cell = region.centre_cell
            if hit is not None:
                cell = (int(edges[hit[0]].cells[hit[1]][0]), int(edges[hit[0]].cells[hit[1]][1]))
            attributes = {"area": round(region.area, 3), "region": region.id}
            places.append(_Place(cell, "room", [], attributes))
            if hit is not None:
                stations.setdefault(hit[0], []).append((hit[1], len(places) - 1))

    links = _links(ctx, places, stations, group_place, find, internal, cfg)
    places, links = _absorb_door_junctions(places, links)
    places, links = _drop_room_interiors(seg, places, links, cfg)
    # rectilinear buildings: exits onto the wall directions (Thrun and Bücken's (1996) wall
    # orientation)
    orientation, strength = wall_orientation(seg.maps.free)
    if cfg.wall_snap_angle > 0 and strength >= cfg.wall_snap_strength:
        for pl in places:
            pl.exits = _dedupe_angles(snap_to_walls(pl.exits, orientation, cfg.wall_snap_angle))
    nodes, out_links = _to_schemas(seg, places, links, windowed.offset)
    return nodes, out_links, sk


def _junction_groups(
    ctx: _Context, merge_cells: float
) -> tuple[set[int], Callable[[int], int], dict[int, list[int]]]:
    """Union skeleton junctions that are one junction of the building.

    Two junctions joined by a very short edge are one (an X often thins into two T's a few
    cells apart), and so are junctions whose largest free discs lie together (a wide
    crossing whose corridors are offset thins into junctions up to a corridor width apart).
    Every edge between members of one group is internal to it.
    """
    sk = ctx.skeleton
    # networkx's union-find keeps the groups; each group is called by the node the
    # target side of its last union was called by, so the ids (and the order of places
    # sorted by them) do not depend on which member networkx makes the root
    sets = UnionFind(range(len(sk.node_cells)))
    group_id = list(range(len(sk.node_cells)))  # indexed by networkx's root

    def find(a: int) -> int:
        root: int = sets[a]
        return group_id[root]

    def join(a: int, b: int) -> None:
        kept = find(b)
        sets.union(a, b)
        group_id[sets[b]] = kept

    for e in sk.edges:
        if (
            e.source != e.target
            and sk.node_kinds[e.source] == JUNCTION
            and sk.node_kinds[e.target] == JUNCTION
            and e.length <= merge_cells
        ):
            join(e.source, e.target)
    junctions = [n for n in range(len(sk.node_cells)) if sk.node_kinds[n] == JUNCTION]
    if junctions:
        centres = np.array(
            [ctx.centred((int(sk.node_cells[n][0]), int(sk.node_cells[n][1]))) for n in junctions]
        )
        for a, b in cKDTree(centres).query_pairs(merge_cells):
            join(junctions[a], junctions[b])
    internal = {k for k, e in enumerate(sk.edges) if find(e.source) == find(e.target)}
    groups: dict[int, list[int]] = {}
    for node in range(len(sk.node_cells)):
        groups.setdefault(find(node), []).append(node)
    return internal, find, groups


def _group_place(
    ctx: _Context,
    sk: SkeletonGraph,
    members: list[int],
    root: int,
    internal: set[int],
    find: Callable[[int], int],
) -> _Place:
    """A junction group's place: the member cell nearest the members' mean, classified."""
    member_cells = sk.node_cells[members]
    mean = member_cells.mean(axis=0)
    cell = member_cells[int(np.argmin(((member_cells - mean) ** 2).sum(axis=1)))]
    pos = (int(cell[0]), int(cell[1]))
    ends = []
    for k, e in enumerate(sk.edges):
        if k in internal:
            continue
        if find(e.source) == root:
            ends.append((k, 0, 1))
        if find(e.target) == root:
            ends.append((k, len(e.cells) - 1, -1))
    if not ends:
        return _Place(pos, "unknown")
    leaf = bool((sk.node_kinds[members] == LEAF).all())
    pos = ctx.dead_end(*ends[0]) if leaf and len(ends) == 1 else ctx.centred(pos)
    branches = [ctx.branch(k, start, sign, pos) for k, start, sign in ends]
    kind, exits, attributes = _classified(ctx, pos, branches)
    if kind is None:
        kind = "dead_end" if leaf else "unknown"
    return _Place(pos, kind, exits, attributes)


class _SkeletonIndex:
    """Which pruned-skeleton edge and index a cell is on (or the nearest such cell)."""

    def __init__(self, edges: list[SkeletonEdge], shape: tuple[int, int]) -> None:
        self.lookup = np.full(shape, -1, dtype=np.int64)
        if not edges:
            self.tree: cKDTree | None = None
            return
        self.owner = np.concatenate([np.full(len(e.cells), k) for k, e in enumerate(edges)])
        self.position = np.concatenate([np.arange(len(e.cells)) for e in edges])
        cells = np.concatenate([e.cells for e in edges])
        self.lookup[cells[:, 0], cells[:, 1]] = np.arange(len(cells))
        self.tree = cKDTree(cells)

    def find(self, cell: tuple[int, int], radius: float) -> tuple[int, int] | None:
        """(edge, index) of the skeleton cell at ``cell`` or nearest within ``radius`` cells."""
        if self.tree is None:
            return None
        k = int(self.lookup[cell])
        if k < 0:
            dist, found = self.tree.query(cell, distance_upper_bound=radius)
            if not math.isfinite(dist):
                return None
            k = int(found)
        return int(self.owner[k]), int(self.position[k])


def _corner_candidates(
    ctx: _Context,
    internal: set[int],
    node_cells: NDArray[np.float64],
    merge_cells: float,
    locate: _SkeletonIndex,
) -> list[tuple[int, int]]:
    """Places inside branches that may be corners: dissolved junctions and sharp bends.

    Pruning a corner's spur leaves its junction with two branches (the commonest corner
    on a Zhang-Suen skeleton); a bend sharper than 45 degrees over 1.5 half-widths either
    side catches the rest. Candidates near a junction or a stronger candidate are dropped.
    """
    edges = ctx.skeleton.edges
    found: list[tuple[int, int, float]] = []  # (edge, index, turn)
    for cell in ctx.skeleton.merged_cells:
        hit = locate.find((int(cell[0]), int(cell[1])), 2.0)
        if hit is not None:
            found.append((hit[0], hit[1], math.pi))
    for k, e in enumerate(edges):
        if k in internal or len(e.cells) < 7:
            continue
        half = float(np.median(ctx.clearance[e.cells[:, 0], e.cells[:, 1]]))
        w = max(3, round(1.5 * half))
        if len(e.cells) <= 2 * w:
            continue
        p = e.cells.astype(np.float64)
        a = p[w:-w] - p[: -2 * w]
        b = p[2 * w :] - p[w:-w]
        turn = np.abs(np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], (a * b).sum(axis=1)))
        peaks = (turn >= _MIN_TURN) & (turn == ndi.maximum_filter1d(turn, 2 * w + 1))
        found.extend((k, int(i + w), float(turn[i])) for i in np.flatnonzero(peaks))
    found.sort(key=lambda c: (-c[2], c[0], c[1]))
    kept: list[tuple[int, int]] = []
    for k, i, _turn in found:
        cell = edges[k].cells[i]
        radius = merge_cells + ctx.half(cell)
        if len(node_cells) and float(np.min(np.hypot(*(node_cells - cell).T))) <= radius:
            continue
        if any(float(np.hypot(*(edges[k2].cells[i2] - cell))) <= radius for k2, i2 in kept):
            continue
        kept.append((k, i))
    return kept


_LinkTable = dict[tuple[int, int], tuple[float, LinkKind]]


def _links(
    ctx: _Context,
    places: list[_Place],
    stations: dict[int, list[tuple[int, int]]],
    group_place: dict[int, int],
    find: Callable[[int], int],
    internal: set[int],
    cfg: TopologyConfig,
) -> _LinkTable:
    """The shortest skeleton stretch between consecutive places, per pair of places."""
    best: _LinkTable = {}
    corridor_cells = cfg.corridor_max_width / ctx.res
    for k, e in enumerate(ctx.skeleton.edges):
        if k in internal:
            continue
        seq = [(0, group_place[find(e.source)])]
        seq += sorted(stations.get(k, []))
        seq.append((len(e.cells) - 1, group_place[find(e.target)]))
        for (i1, p1), (i2, p2) in itertools.pairwise(seq):
            if p1 == p2:
                continue
            length = float(ctx.arcs[k][i2] - ctx.arcs[k][i1]) * ctx.res
            part = e.cells[i1 : i2 + 1]
            widths = 2.0 * ctx.clearance[part[:, 0], part[:, 1]]
            kind: LinkKind = "corridor"
            if places[p1].kind == "door" or places[p2].kind == "door":
                kind = "door"
            elif float(np.median(widths)) > corridor_cells:
                kind = "open_space"
            key = (min(p1, p2), max(p1, p2))
            if key not in best or length < best[key][0]:
                best[key] = (length, kind)
    return best


def _absorb_door_junctions(
    places: list[_Place], links: _LinkTable
) -> tuple[list[_Place], _LinkTable]:
    """A junction that reads as a straight corridor only branches off to a door: the door
    takes its place in the corridor, as a robot maps a door it drives past (Dedeoglu et al.
    1999)."""
    links = dict(links)
    absorbed: set[int] = set()
    for index, pl in enumerate(places):
        if pl.kind != "unknown":
            continue
        mine = [(key, value) for key, value in links.items() if index in key]
        to_doors = [
            (value[0], key[0] if key[1] == index else key[1])
            for key, value in mine
            if places[key[0] if key[1] == index else key[1]].kind == "door"
        ]
        if not to_doors:
            continue
        hop, door = min(to_doors)
        for key, (length, kind) in mine:
            del links[key]
            other = key[0] if key[1] == index else key[1]
            if other == door:
                continue
            new_key = (min(door, other), max(door, other))
            new = (length + hop, "door" if kind == "corridor" else kind)
            if new_key not in links or new[0] < links[new_key][0]:
                links[new_key] = new
        absorbed.add(index)
    keep = [i for i in range(len(places)) if i not in absorbed]
    renumber = {old: new for new, old in enumerate(keep)}
    return [places[i] for i in keep], {
        (renumber[a], renumber[b]): value for (a, b), value in links.items()
    }


def _room_ids(seg: RegionSegmentation, cfg: TopologyConfig) -> set[int]:
    """Regions that are rooms rather than corridors: area below ``corridor_elongation``
    times the typical width squared (a corridor is long for its width)."""
    return {
        r.id
        for r in seg.regions
        if r.area < cfg.corridor_elongation * r.typical_width * r.typical_width
    }


def _door_geometry(
    seg: RegionSegmentation, door: RegionLine, rooms: set[int], offset: tuple[int, int]
) -> tuple[tuple[float, float], list[float]]:
    """A door's centre (fractional window cell) and exits, as a robot's door detector
    reports them.

    The centre is the middle of the critical line (between the jambs); the exits are into
    the room (normal to the line, towards the side that is a room, else the smaller side)
    and both ways along the wall (Dedeoglu et al.'s (1999) door: a gap in a corridor wall).
    ``seg`` is a window whose cell (0, 0) is the grid's cell ``offset``; the geometry is
    worked out in the grid's cells, so that it does not depend on where the window starts.
    """
    shift = np.array(offset, dtype=np.float64)
    ends = door.line.ends + shift
    centre = (ends[0] + ends[1]) / 2.0
    along = ends[1] - ends[0]
    along = along / max(float(np.hypot(*along)), 1e-9)
    normal = np.array([along[1], -along[0]])
    height, width = seg.labels.shape
    side_labels = []
    for sign in (1.0, -1.0):
        r, c = np.rint(centre + sign * 4.0 * normal).astype(int) - np.array(offset)
        side_labels.append(int(seg.labels[r, c]) if 0 <= r < height and 0 <= c < width else 0)
    areas = {region.id: region.area for region in seg.regions}

    def roomness(label: int) -> tuple[bool, float]:
        return (label in rooms, -areas.get(label, math.inf))

    into = normal if roomness(side_labels[0]) >= roomness(side_labels[1]) else -normal
    exits = [math.atan2(float(v[0]), float(v[1])) for v in (into, along, -along)]
    return (float(centre[0] - shift[0]), float(centre[1] - shift[1])), exits


def _drop_room_interiors(
    seg: RegionSegmentation, places: list[_Place], links: _LinkTable, cfg: TopologyConfig
) -> tuple[list[_Place], _LinkTable]:
    """Remove skeleton places inside rooms, keeping the rooms' connections.

    The skeleton of a room is decided by its corners and furniture, so its junctions and
    ends move with every rotation or small change of the grid; a robot mapping corridors
    does not see them either. A region is a room when it is not elongated: area below
    ``corridor_elongation`` times its typical width squared. Each dropped place's
    neighbours are joined pairwise (through the room, kind ``open_space`` unless a door is
    involved).
    """
    rooms = _room_ids(seg, cfg)
    if not rooms:
        return places, links
    links = dict(links)
    dropped: set[int] = set()
    for index, pl in enumerate(places):
        if pl.kind in ("door", "room") or int(seg.labels[pl.cell]) not in rooms:
            continue
        mine = [(key, value) for key, value in links.items() if index in key]
        others = [(key[0] if key[1] == index else key[1], value) for key, value in mine]
        for key, _ in mine:
            del links[key]
        for i, (a, (la, ka)) in enumerate(others):
            for b, (lb, kb) in others[i + 1 :]:
                if a == b:
                    continue
                kind: LinkKind = "door" if "door" in (ka, kb) else "open_space"
                key = (min(a, b), max(a, b))
                if key not in links or la + lb < links[key][0]:
                    links[key] = (la + lb, kind)
        dropped.add(index)
    keep = [i for i in range(len(places)) if i not in dropped]
    renumber = {old: new for new, old in enumerate(keep)}
    return [places[i] for i in keep], {
        (renumber[a], renumber[b]): value for (a, b), value in links.items()
    }


def _to_schemas(
    seg: RegionSegmentation, places: list[_Place], links: _LinkTable, offset: tuple[int, int]
) -> tuple[list[Node], list[Link]]:
    """Nodes and links in the grid's map frame; places are in the cells of a window whose
    cell (0, 0) is the grid's cell ``offset``."""
    frame = seg.frame
    where = [p.position if p.position is not None else p.cell for p in places]
    xy = frame.cells_to_xy([w[0] + offset[0] for w in where], [w[1] + offset[1] for w in where])
    counters: dict[str, int] = {}
    ids: list[str] = []
    nodes: list[Node] = []
    for index, pl in enumerate(places):
        prefix = {"door": "door", "room": "room"}.get(pl.kind, "j")
        ids.append(f"{prefix}{counters.get(prefix, 0)}")
        counters[prefix] = counters.get(prefix, 0) + 1
        exits = _dedupe_angles([frame.heading(math.sin(a), math.cos(a)) for a in pl.exits])
        nodes.append(
            Node(
                id=ids[-1],
                kind=pl.kind,
                x=float(xy[index, 0]),
                y=float(xy[index, 1]),
                exits=exits,
                attributes={"source": "grid", **pl.attributes},
            )
        )
    out: list[Link] = []
    for (a, b), (length, kind) in sorted(links.items()):
        d = xy[b] - xy[a]
        out.append(
            Link(
                source=ids[a],
                target=ids[b],
                length=max(length, float(np.hypot(*d))),
                bearing=normalize_angle(math.atan2(float(d[1]), float(d[0]))),
                kind=kind,
            )
        )
    return nodes, out
