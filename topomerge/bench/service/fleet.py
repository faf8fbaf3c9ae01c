"""The maps the benchmark's robots post: views of one generated building, as JSON bytes."""

from __future__ import annotations

import itertools
import math

import networkx as nx
import numpy as np
from numpy.typing import NDArray

from schemas import normalize_angle
from topomerge.bench.synthetic_buildings import Building, irregular_building

__all__ = ["generate_fleet", "with_seq"]

_SPACING = (4.0, 7.0)
"""Metres between neighbouring junction rows and columns of the generated building."""
_KEEP_EXTRA = 0.45
"""Share of the lattice links beyond a spanning tree that stay corridors (loops)."""
_CORRIDOR_HALF_WIDTH = 0.8
"""Half the width of the corridors drawn in each robot's grid, metres."""
_POSITION_SIGMA = 0.05
"""Position noise of each landmark in a robot's map, metres."""


def _building(rng: np.random.Generator, nodes: int) -> Building:
    """A corridor lattice without doors holding at least ``2 * nodes`` landmarks.

    The lattice grows one row and column at a time until it does (straight pass-through
    junctions are not landmarks, so a lattice has fewer landmarks than junctions).
    """
    side = max(4, math.ceil(math.sqrt(nodes * 2.2)))
    while True:
        building = irregular_building(
            rng,
            nx_cells=side,
            ny_cells=side,
            keep_extra=_KEEP_EXTRA,
            door_spacing=math.inf,
            name="service-bench",
            spacing=_SPACING,
        )
        if building.size >= 2 * nodes:
            return building
        side += 1


def _explore(graph: nx.Graph, start: int, count: int) -> list[int]:
    """Breadth-first order of the first ``count`` landmarks reached from ``start``."""
    reached = itertools.chain([start], (v for _, v in nx.bfs_edges(graph, start)))
    return list(itertools.islice(reached, count))


def _rasterise(
    segments: NDArray[np.float64], origin: NDArray[np.float64], side: int, resolution: float
) -> NDArray[np.int8]:
    """Corridors (segments (S, 2, 2) in the map frame) as free cells, walls around them
    occupied, the rest unknown; rows along y from ``origin``."""
    from scipy.ndimage import distance_transform_edt
    from skimage.draw import line

    centre_lines = np.zeros((side, side), dtype=bool)
    ends = np.clip(np.rint((segments - origin) / resolution - 0.5), 0, side - 1).astype(int)
    for (c0, r0), (c1, r1) in ends:
        rows, cols = line(r0, c0, r1, c1)  # type: ignore[no-untyped-call]
        centre_lines[rows, cols] = True
    distance = distance_transform_edt(~centre_lines) * resolution
    cells = np.full((side, side), -1, dtype=np.int8)
    cells[distance <= _CORRIDOR_HALF_WIDTH + max(0.25, 1.5 * resolution)] = 100  # walls
    cells[distance <= _CORRIDOR_HALF_WIDTH] = 0
    return cells


def _walk(local: NDArray[np.float64], explored: nx.Graph, poses: int) -> NDArray[np.float64]:
    """A depth-first walk along the explored corridors from node 0 (the start), there and
    back along every branch, sampled to ``poses`` points: a robot's path, which never
    cuts through walls."""
    route = [0]
    for parent, child, kind in nx.dfs_labeled_edges(explored, source=0):
        if parent == child:
            continue
        if kind == "forward":
            route.append(child)
        elif kind == "reverse":
            route.append(parent)
    points = local[route]
    steps = np.hypot(*np.diff(points, axis=0).T)
    along = np.concatenate([[0.0], np.cumsum(steps)])
    at = np.linspace(0.0, along[-1], poses)
    return np.column_stack([np.interp(at, along, points[:, 0]), np.interp(at, along, points[:, 1])])


def generate_fleet(
    robots: int,
    *,
    nodes: int = 60,
    grid_side: int = 400,
    resolution: float | None = None,
    variants: int = 3,
    rng: np.random.Generator | int | None = None,
) -> list[list[bytes]]:
    """Map snapshots of ``robots`` robots exploring one generated building.

    The building is :func:`~topomerge.bench.synthetic_buildings.irregular_building`
    without doors (junctions 4-7 m apart). Each robot explores ``nodes`` landmarks
    breadth-first from its own start, in its own frame (start pose = origin, an unknown
    rotation: odometry-referenced), with 5 cm of position noise; its grid is
    ``grid_side`` cells square around what it explored. Successive variants add
    trajectory and visits, as a robot's map does over time.

    Parameters
    ----------
    robots : int
    nodes : int
        Landmarks per map.
    grid_side : int
        Cells along each side of each grid.
    resolution : float, optional
        Metres per cell; by default the finest multiple of 5 cm that holds every map.
    variants : int
        Snapshots per robot, posted in turn.
    rng : numpy Generator, int or None

    Returns
    -------
    list of list of bytes
        Per robot, ``variants`` RobotMap JSON documents with ``"seq":0`` (see
        :func:`with_seq`).
    """
    from schemas import Link, Node, OccupancyGrid, Pose2D, RobotMap, TrajectoryPose

    gen = np.random.default_rng(rng)
    building = _building(gen, nodes)
    explored = []
    for _ in range(robots):
        start = int(gen.integers(building.size))
        explored.append((start, _explore(building.graph, start, nodes)))
    if resolution is None:
        extent = max(float(np.ptp(building.xy[o], axis=0).max()) for _, o in explored)
        resolution = 0.05 * math.ceil((extent + 6.0) / grid_side / 0.05)
    fleet: list[list[bytes]] = []
    for r, (start, order) in enumerate(explored):
        yaw = float(gen.uniform(-math.pi, math.pi))
        c, s = math.cos(-yaw), math.sin(-yaw)
        rot = np.array([[c, -s], [s, c]])
        local = (building.xy[order] - building.xy[start]) @ rot.T
        local = local + gen.normal(0.0, _POSITION_SIGMA, size=local.shape)
        where = {world: i for i, world in enumerate(order)}
        sub = nx.relabel_nodes(building.graph.subgraph(order), where)
        edges = sorted((min(a, b), max(a, b)) for a, b in sub.edges)
        # kinds and exits of the true landmarks (one classifier: synthetic_buildings),
        # exits turned into the robot's frame
        exits = [sorted(normalize_angle(e - yaw) for e in building.exits[w]) for w in order]
        centre = 0.5 * (local.min(axis=0) + local.max(axis=0))
        origin = centre - 0.5 * grid_side * resolution
        segments = np.array([[local[a], local[b]] for a, b in edges]).reshape(-1, 2, 2)
        cells = _rasterise(segments, origin, grid_side, resolution)
        grid = OccupancyGrid.from_array(cells, resolution, Pose2D(x=origin[0], y=origin[1]))
        path = _walk(local, sub, 5 * len(order))
        delta = np.diff(path, axis=0, append=path[-1:] + (path[-1:] - path[-2:-1]))
        heading = np.arctan2(delta[:, 1], delta[:, 0])
        snapshots = []
        for v in range(variants):
            length = int(len(path) * (0.6 + 0.4 * (v + 1) / variants))
            map_nodes = [
                Node(
                    id=f"n{i}",
                    kind=building.kinds[w],  # type: ignore[arg-type]
                    x=float(local[i, 0]),
                    y=float(local[i, 1]),
                    exits=exits[i][:8],
                    detections=1 + v + i % 3,
                    visits=1 + v,
                )
                for i, w in enumerate(order)
            ]
            links = [
                Link(
                    source=f"n{a}",
                    target=f"n{b}",
                    length=float(np.hypot(*(local[b] - local[a]))),
                    bearing=math.atan2(*(local[b] - local[a])[::-1]),
                )
                for a, b in edges
            ]
            trajectory = [
                TrajectoryPose(t=0.5 * k, x=float(p[0]), y=float(p[1]), theta=float(heading[k]))
                for k, p in enumerate(path[:length])
            ]
            robot_map = RobotMap(
                robot_id=f"r{r:02d}",
                seq=0,
                stamp=float(v),
                heading_reference="odometry",
                nodes=map_nodes,
                links=links,
                grid=grid,
                trajectory=trajectory,
            )
            snapshots.append(robot_map.model_dump_json().encode())
        fleet.append(snapshots)
    return fleet


def with_seq(template: bytes, seq: int) -> bytes:
    """A snapshot with its seq set (the JSON starts ``{"robot_id":"..","seq":0,``)."""
    return template.replace(b'"seq":0,', b'"seq":%d,' % seq, 1)
