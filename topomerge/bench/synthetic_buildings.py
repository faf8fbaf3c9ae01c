"""Procedural buildings and noisy robot views of them, with ground truth, for benchmarks.

A building is a graph of true landmarks (junctions, corners, dead ends, doors) joined by
corridors. A robot's view is the part it explored, seen the way a sonar robot of seed
001 would see it: link lengths with an error that grows with distance, heading drift
that accumulates along the path (or stays bounded with a compass), position noise,
missed landmarks and false alarms, all in the robot's own frame.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass, field

import networkx as nx
import numpy as np
from numpy.typing import NDArray

from merging.rigid_fit import fit_rigid_2d
from schemas import Link, Node, RobotMap
from schemas.geometry import Pose, wrap_angle

__all__ = [
    "Building",
    "NoiseModel",
    "RobotView",
    "corridor_grid",
    "cut_view",
    "irregular_building",
    "oracle_alignment",
    "true_correspondences",
]

CORRIDOR_HALF_WIDTH = 1.0  # metres; doors sit on the wall line, this far off the centreline


@dataclass
class Building:
    """True landmarks and the corridors between them.

    Attributes
    ----------
    name : str
    xy : ndarray of shape (n, 2)
        World positions, metres.
    kinds : list of str, length n
    exits : list of list of float
        World-frame exit headings per landmark, radians.
    graph : networkx.Graph
        Corridor adjacency between landmark indices.
    """

    name: str
    xy: NDArray[np.float64]
    kinds: list[str]
    exits: list[list[float]]
    graph: nx.Graph

    @property
    def size(self) -> int:
        """Number of landmarks."""
        return len(self.kinds)


@dataclass(frozen=True)
class NoiseModel:
    """How a sonar robot's map deviates from the truth (defaults: BENCHMARKS.md's noise).

    Attributes
    ----------
    position_sigma : float
        Per-landmark position noise, metres.
    length_error : float
        Relative link-length error, so the error grows with distance travelled.
    heading_drift : float
        Heading random walk of an odometry-only robot, radians per sqrt(metre).
    compass_sigma : float
        Heading noise of a compass robot, radians (not accumulating; 2 degree resolution).
    exit_sigma : float
        Noise on each exit heading, radians.
    missed : float
        Share of true landmarks in view that are not detected (Dedeoglu et al. 1999: 19-25 %).
    false_alarms : float
        Share of detections that are false (Dedeoglu et al. 1999: 20-23 %).
    """

    position_sigma: float = 0.15
    length_error: float = 0.03
    heading_drift: float = math.radians(0.5)
    compass_sigma: float = math.radians(1.0)
    exit_sigma: float = math.radians(3.0)
    missed: float = 0.2
    false_alarms: float = 0.2


@dataclass
class RobotView:
    """One robot's map of part of a building, with the truth behind it.

    Attributes
    ----------
    robot_map : RobotMap
        What the robot posts, in its own frame.
    truth : list of int or None
        For each node of ``robot_map``, the true landmark index, or None for a false alarm.
    frame_pose : (x, y, theta)
        True pose of the robot's map frame in the world.
    visited : set of int
        True landmarks inside the explored region (detected or missed).
    """

    robot_map: RobotMap
    truth: list[int | None]
    frame_pose: Pose
    visited: set[int] = field(default_factory=set)


def _kind_and_exits(xy: NDArray[np.float64], node: int, graph: nx.Graph) -> tuple[str, list[float]]:
    headings = []
    for other in graph.neighbors(node):
        d = xy[other] - xy[node]
        headings.append(math.atan2(d[1], d[0]))
    headings.sort()
    degree = len(headings)
    if degree == 1:
        return "dead_end", headings
    if degree == 2:
        turn = abs(float(wrap_angle(headings[1] - headings[0])))
        return ("corner" if turn < math.radians(150) else "straight"), headings
    if degree == 3:
        return "t_junction", headings
    return "x_junction", headings


def _finish(
    name: str,
    lattice_xy: NDArray[np.float64],
    graph: nx.Graph,
    door_spacing: float,
    rng: np.random.Generator,
    regular_doors: bool,
) -> Building:
    """Drop straight pass-through nodes, classify junctions, and add doors on corridors."""
    graph = graph.copy()
    for node in list(graph.nodes):
        if graph.degree(node) == 0:
            graph.remove_node(node)
    changed = True
    while changed:  # contract straight degree-2 nodes: they are not landmarks
        changed = False
        for node in list(graph.nodes):
            if (
                graph.degree(node) == 2
                and _kind_and_exits(lattice_xy, node, graph)[0] == "straight"
            ):
                u, v = list(graph.neighbors(node))
                graph.remove_node(node)
                graph.add_edge(u, v)
                changed = True
    keep = sorted(graph.nodes)
    remap = {old: new for new, old in enumerate(keep)}
    xy = [lattice_xy[k] for k in keep]
    kinds: list[str] = []
    exits: list[list[float]] = []
    for k in keep:
        kind, heads = _kind_and_exits(lattice_xy, k, graph)
        kinds.append(kind)
        exits.append(heads)
    out = nx.Graph()
    out.add_nodes_from(range(len(keep)))
    for u, v in sorted((min(remap[a], remap[b]), max(remap[a], remap[b])) for a, b in graph.edges):
        pu, pv = lattice_xy[keep[u]], lattice_xy[keep[v]]
        length = float(np.linalg.norm(pv - pu))
        if regular_doors:
            fractions = [0.5] if length > door_spacing else []
            sides = [1.0]
        else:
            count = int(rng.poisson(length / door_spacing))
            fractions = sorted(rng.uniform(0.15, 0.85, size=count).tolist())
            sides = rng.choice([-1.0, 1.0], size=count).tolist()
        direction = (pv - pu) / max(length, 1e-9)
        normal = np.array([-direction[1], direction[0]])
        chain = [u]
        for f, side in zip(fractions, sides * len(fractions), strict=False):
            p = pu + f * (pv - pu) + side * CORRIDOR_HALF_WIDTH * normal
            into_room = math.atan2(side * normal[1], side * normal[0])
            xy.append(p)
            kinds.append("door")
            exits.append([into_room, float(wrap_angle(into_room + math.pi))])
            new = len(kinds) - 1
            out.add_node(new)
            chain.append(new)
        chain.append(v)
        for a, b in itertools.pairwise(chain):
            out.add_edge(a, b)
    return Building(name, np.asarray(xy, dtype=np.float64), kinds, exits, out)


def irregular_building(
    rng: np.random.Generator,
    nx_cells: int = 6,
    ny_cells: int = 5,
    keep_extra: float = 0.35,
    door_spacing: float = 7.0,
    name: str = "irregular",
    spacing: tuple[float, float] = (5.0, 14.0),
) -> Building:
    """An orthogonal corridor network with irregular spacing, loops and doors.

    Junction rows and columns are ``spacing`` (by default 5-14 m) apart; corridors are a
    random spanning tree of the lattice plus a share ``keep_extra`` of the remaining
    lattice edges (loops). Doors: a Poisson number per corridor, ``door_spacing`` metres
    apart on average (``math.inf``: none).
    """
    xs = np.cumsum(rng.uniform(*spacing, size=nx_cells))
    ys = np.cumsum(rng.uniform(*spacing, size=ny_cells))
    lattice = np.array([(x, y) for y in ys for x in xs])
    g = nx.grid_2d_graph(nx_cells, ny_cells)
    index = {(i, j): j * nx_cells + i for i in range(nx_cells) for j in range(ny_cells)}
    weighted = nx.Graph()
    for a, b in g.edges:
        weighted.add_edge(index[a], index[b], weight=float(rng.uniform()))
    tree = nx.minimum_spanning_tree(weighted)
    corridors = nx.Graph(tree.edges)
    for a, b in weighted.edges:
        if not corridors.has_edge(a, b) and rng.uniform() < keep_extra:
            corridors.add_edge(a, b)
    return _finish(name, lattice, corridors, door_spacing, rng, regular_doors=False)


def corridor_grid(
    rng: np.random.Generator, n_cells: int = 8, spacing: float = 8.0, name: str = "corridor_grid"
) -> Building:
    """A regular grid of identical corridors: T junctions on the edges, X inside.

    Every corridor segment has one door in its middle on the same side: every part of
    the building looks like every other part (perceptual aliasing).
    """
    coords = np.arange(n_cells) * spacing
    lattice = np.array([(x, y) for y in coords for x in coords])
    g = nx.grid_2d_graph(n_cells, n_cells)
    index = {(i, j): j * n_cells + i for i in range(n_cells) for j in range(n_cells)}
    corridors = nx.Graph((index[a], index[b]) for a, b in g.edges)
    return _finish(name, lattice, corridors, spacing * 0.75, rng, regular_doors=True)


def _explore(
    building: Building,
    start: int,
    budget: int,
    rng: np.random.Generator,
    forbidden: set[int] | None = None,
) -> tuple[list[int], dict[int, int]]:
    """Landmarks a robot visits from ``start`` (randomised breadth-first), with the tree."""
    forbidden = forbidden or set()
    order = [start]
    parent = {start: start}
    queue = deque([start])
    while queue and len(order) < budget:
        node = queue.popleft()
        nbrs = [n for n in building.graph.neighbors(node) if n not in parent and n not in forbidden]
        rng.shuffle(nbrs)
        for n in nbrs:
            if len(order) >= budget:
                break
            parent[n] = node
            order.append(n)
            queue.append(n)
    return order, parent


def cut_view(
    building: Building,
    robot_id: str,
    start: int,
    budget: int,
    rng: np.random.Generator,
    *,
    compass: bool,
    noise: NoiseModel | None = None,
    forbidden: set[int] | None = None,
) -> RobotView:
    """What one robot maps when it explores ``budget`` landmarks from ``start``.

    Positions are dead-reckoned along the exploration tree: each step's length carries
    a relative error and its heading the accumulated drift (bounded noise with a
    compass), so errors grow with distance from the start as odometry errors do.

    Parameters
    ----------
    building : Building
    robot_id : str
    start : int
        Index of the landmark the robot starts at.
    budget : int
        Landmarks explored (before misses and false alarms).
    rng : numpy.random.Generator
    compass : bool
        Compass-referenced map (frame aligned with the world up to a small error) or
        odometry-only (frame = start pose, unknown heading).
    noise : NoiseModel, optional
    forbidden : set of int, optional
        Landmarks the robot cannot reach (for disjoint views).

    Returns
    -------
    RobotView
    """
    noise = noise or NoiseModel()
    order, parent = _explore(building, start, budget, rng, forbidden)
    # Dead reckoning along the exploration tree (the robot's estimate in world axes).
    est: dict[int, NDArray[np.float64]] = {start: building.xy[start].copy()}
    drift: dict[int, float] = {start: 0.0}
    for node in order[1:]:
        up = parent[node]
        step = building.xy[node] - building.xy[up]
        length = float(np.linalg.norm(step))
        if compass:
            err = float(rng.normal(0.0, noise.compass_sigma))
        else:
            err = drift[up] + float(rng.normal(0.0, noise.heading_drift * math.sqrt(length)))
        drift[node] = err
        c, s = math.cos(err), math.sin(err)
        scale = 1.0 + float(rng.normal(0.0, noise.length_error))
        est[node] = est[up] + scale * np.array(
            [c * step[0] - s * step[1], s * step[0] + c * step[1]]
        )

    # The robot's frame: its start pose; a compass frame is world-aligned up to a small error.
    heading0 = (
        float(rng.normal(0.0, noise.compass_sigma))
        if compass
        else float(rng.uniform(-math.pi, math.pi))
    )
    origin = building.xy[start] + rng.normal(0.0, 0.3, size=2)
    frame_pose: Pose = (float(origin[0]), float(origin[1]), heading0)
    c0, s0 = math.cos(-heading0), math.sin(-heading0)

    def to_frame(p: NDArray[np.float64]) -> tuple[float, float]:
        d = p - origin
        return (c0 * d[0] - s0 * d[1], s0 * d[0] + c0 * d[1])

    detected = [n for n in order if rng.uniform() >= noise.missed]
    nodes: list[Node] = []
    truth: list[int | None] = []
    node_of: dict[int, str] = {}
    where: dict[str, tuple[float, float]] = {}
    for n in detected:
        p = est[n] + rng.normal(0.0, noise.position_sigma, size=2)
        x, y = to_frame(p)
        exits = [
            float(wrap_angle(e + drift[n] - heading0 + rng.normal(0.0, noise.exit_sigma)))
            for e in building.exits[n]
        ]
        node_id = f"n{len(nodes)}"
        node_of[n] = node_id
        where[node_id] = (x, y)
        nodes.append(Node(id=node_id, kind=building.kinds[n], x=x, y=y, exits=exits))  # type: ignore[arg-type]
        truth.append(n)

    # Links between detected landmarks along the explored corridors (misses contracted).
    links: list[Link] = []
    seen_pairs: set[tuple[str, str]] = set()
    explored = set(order)
    sub = building.graph.subgraph(explored)
    for n in detected:
        # Walk outward through missed landmarks to the next detected ones.
        stack = [(m, n) for m in sub.neighbors(n)]
        visited = {n}
        while stack:
            m, _ = stack.pop()
            if m in visited:
                continue
            visited.add(m)
            if m in node_of:
                a, b = sorted((node_of[n], node_of[m]))
                if (a, b) not in seen_pairs:
                    seen_pairs.add((a, b))
                    _add_link(links, where, a, b)
            else:
                stack.extend((k, m) for k in sub.neighbors(m))

    # False alarms: spurious landmarks beside explored corridors (Dedeoglu et al. 1999: ~20 % of
    # detections).
    n_false = round(len(detected) * noise.false_alarms / max(1e-9, 1.0 - noise.false_alarms))
    edges = [(u, v) for u, v in sub.edges]
    for _ in range(n_false if edges else 0):
        u, v = edges[int(rng.integers(len(edges)))]
        f = float(rng.uniform(0.2, 0.8))
        p = est.get(u, building.xy[u]) * (1 - f) + est.get(v, building.xy[v]) * f
        p = p + rng.normal(0.0, 0.5, size=2)
        x, y = to_frame(p)
        d = building.xy[v] - building.xy[u]
        along = math.atan2(d[1], d[0]) - heading0
        kind = str(rng.choice(["door", "opening", "door", "corner", "t_junction", "dead_end"]))
        side = along + math.pi / 2 * float(rng.choice([-1.0, 1.0]))
        exits = {
            "door": [side, side + math.pi],
            "opening": [side, side + math.pi],
            "corner": [along, side],
            "t_junction": [along, along + math.pi, side],
            "dead_end": [along],
        }[kind]
        node_id = f"n{len(nodes)}"
        nodes.append(
            Node(
                id=node_id,
                kind=kind,  # type: ignore[arg-type]
                x=x,
                y=y,
                exits=[float(wrap_angle(e + rng.normal(0.0, noise.exit_sigma))) for e in exits],
            )
        )
        truth.append(None)
        near = node_of.get(u) or node_of.get(v)
        if near is not None:
            where[node_id] = (x, y)
            _add_link(links, where, near, node_id)

    # Shuffle node order so that ids carry no information.
    perm = rng.permutation(len(nodes))
    nodes = [nodes[i] for i in perm]
    truth = [truth[i] for i in perm]
    robot_map = RobotMap(
        robot_id=robot_id,
        seq=1,
        heading_reference="compass" if compass else "odometry",
        nodes=nodes,
        links=links,
    )
    return RobotView(robot_map, truth, frame_pose, explored)


def _add_link(links: list[Link], where: dict[str, tuple[float, float]], a: str, b: str) -> None:
    (ax, ay), (bx, by) = where[a], where[b]
    dx, dy = bx - ax, by - ay
    links.append(Link(source=a, target=b, length=math.hypot(dx, dy), bearing=math.atan2(dy, dx)))


def true_correspondences(a: RobotView, b: RobotView) -> list[tuple[int, int]]:
    """Pairs (node index in a, node index in b) that are the same true landmark."""
    where_b = {t: i for i, t in enumerate(b.truth) if t is not None}
    return [(i, where_b[t]) for i, t in enumerate(a.truth) if t is not None and t in where_b]


def oracle_alignment(a: RobotView, b: RobotView) -> Pose | None:
    """Least-squares rigid fit of B's frame into A's over the true correspondences.

    This carries the same drift the maps do, so it is the best any merge could do.
    None with fewer than two true correspondences.
    """
    pairs = true_correspondences(a, b)
    if len(pairs) < 2:
        return None
    pa = np.array([(a.robot_map.nodes[i].x, a.robot_map.nodes[i].y) for i, _ in pairs])
    pb = np.array([(b.robot_map.nodes[j].x, b.robot_map.nodes[j].y) for _, j in pairs])
    return fit_rigid_2d(pb, pa)
