"""Array form of one robot's topological map, ready for vectorised matching."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import cKDTree
from skimage.morphology import disk

from merging.grid_overlay import WallLayers, wall_layers
from schemas import NODE_KINDS, RobotMap

__all__ = [
    "CONFUSED_JUNCTION_WEIGHT",
    "COVERAGE_CELL",
    "DOOR_OPENING_WEIGHT",
    "EXIT_SLOTS",
    "KIND_CODES",
    "UNKNOWN_WEIGHT",
    "Coverage",
    "MapFeatures",
    "kind_compatibility",
    "map_features",
    "subset_features",
]

COVERAGE_CELL = 0.5
"""Cell size of the explored-area raster, metres."""
COVERAGE_RADIUS = 1.5
"""How far either side of a link or around a node the robot is taken to have looked, m."""

EXIT_SLOTS = 4
"""Exits kept per node for matching (corridor junctions have at most four)."""

KIND_CODES: dict[str, int] = {kind: code for code, kind in enumerate(NODE_KINDS)}
"""Integer code of each node kind, in schemas.NODE_KINDS order."""


CONFUSED_JUNCTION_WEIGHT = 0.5
"""Match weight of corner/T and T/X: a missed side exit turns one into the other."""
DOOR_OPENING_WEIGHT = 0.8
"""Match weight of door/opening: a door seen as a gap is an opening. Anchors count from it."""
UNKNOWN_WEIGHT = 0.3
"""Match weight of an ``unknown`` landmark with any kind."""


def _compatibility_matrix() -> NDArray[np.float64]:
    """How much a match between two kinds counts, 0..1.

    Same kind counts fully. Sonar detectors confuse some kinds (Dedeoglu et al. 1999 §3: 19-25 %
    missed features; a missed side exit turns a T-junction into a corner, a door seen
    as a gap is an opening), so those pairs count partly. Anything else never matches.
    """
    n = len(NODE_KINDS)
    m = np.eye(n)
    k = KIND_CODES

    def both(a: str, b: str, w: float) -> None:
        m[k[a], k[b]] = m[k[b], k[a]] = w

    both("corner", "t_junction", CONFUSED_JUNCTION_WEIGHT)
    both("t_junction", "x_junction", CONFUSED_JUNCTION_WEIGHT)
    both("door", "opening", DOOR_OPENING_WEIGHT)
    for other in NODE_KINDS:
        if other != "unknown":
            both("unknown", other, UNKNOWN_WEIGHT)
    m[k["unknown"], k["unknown"]] = UNKNOWN_WEIGHT
    return m


_COMPAT = _compatibility_matrix()


def kind_compatibility(
    kinds_a: NDArray[np.int64], kinds_b: NDArray[np.int64]
) -> NDArray[np.float64]:
    """Element-wise match weight of kind codes (broadcasting), 0..1."""
    return _COMPAT[kinds_a, kinds_b]


@dataclass(frozen=True)
class Coverage:
    """Where a robot has been: its links and nodes, widened by ``COVERAGE_RADIUS``.

    A landmark another robot saw inside this area should have been seen by this robot
    too (with the detection rate of Dedeoglu et al. 1999, about 80 %); one that was not is evidence
    against the transform that put it there.

    Attributes
    ----------
    origin : ndarray of shape (2,)
        Map-frame position of cell (0, 0)'s corner, metres.
    mask : ndarray of shape (H, W), bool
        True where the robot has been; rows are y, columns x, cells ``COVERAGE_CELL``.
    """

    origin: NDArray[np.float64]
    mask: NDArray[np.bool_]

    def contains(self, points: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether each map-frame point (shape (n, 2), metres) lies in the explored area."""
        ij = np.floor((points - self.origin) / COVERAGE_CELL).astype(np.int64)
        h, w = self.mask.shape
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
        out = np.zeros(points.shape[0], dtype=bool)
        out[inside] = self.mask[ij[inside, 1], ij[inside, 0]]
        return out


_DISK: NDArray[np.bool_] = disk(round(COVERAGE_RADIUS / COVERAGE_CELL), dtype=bool)  # type: ignore[no-untyped-call]
"""Cells within COVERAGE_RADIUS of the middle one (centre distance <= radius)."""


def _coverage(xy: NDArray[np.float64], links: NDArray[np.int64]) -> Coverage:
    """Rasterise nodes and links, then widen them by ``COVERAGE_RADIUS`` (dilation by a disk)."""
    pad = COVERAGE_RADIUS + COVERAGE_CELL
    if xy.shape[0] == 0:
        return Coverage(np.zeros(2), np.zeros((1, 1), dtype=bool))
    origin = xy.min(axis=0) - pad
    size = np.ceil((xy.max(axis=0) + pad - origin) / COVERAGE_CELL).astype(np.int64) + 1
    seed = np.zeros((int(size[1]), int(size[0])), dtype=bool)
    samples = [xy]
    if links.shape[0]:
        a, b = xy[links[:, 0]], xy[links[:, 1]]
        steps = int(np.ceil(np.linalg.norm(b - a, axis=1).max() / (0.5 * COVERAGE_CELL))) + 1
        f = np.linspace(0.0, 1.0, steps)[None, :, None]
        samples.append((a[:, None, :] * (1 - f) + b[:, None, :] * f).reshape(-1, 2))
    pts = np.vstack(samples)
    ij = np.floor((pts - origin) / COVERAGE_CELL).astype(np.int64)
    seed[ij[:, 1], ij[:, 0]] = True
    return Coverage(origin, ndimage.binary_dilation(seed, structure=_DISK))


@dataclass(frozen=True)
class MapFeatures:
    """One map's nodes and links as arrays.

    Attributes
    ----------
    robot_id : str
    compass : bool
        True when the map's headings are compass-referenced.
    ids : list of str, length n
        Node ids, in the map's order.
    xy : ndarray of shape (n, 2)
        Node positions, metres, map frame.
    kinds : ndarray of shape (n,), int64
        Codes from :data:`KIND_CODES`.
    exits : ndarray of shape (n, EXIT_SLOTS)
        Exit headings, radians in the map frame; NaN in unused slots.
    exit_count : ndarray of shape (n,), int64
    detections : ndarray of shape (n,), float64
    links : ndarray of shape (m, 2), int64
        Node indices of each link.
    link_set : frozenset of (int, int)
        Links as ordered index pairs (smaller first), for fast lookup.
    tree : scipy.spatial.cKDTree or None
        Over ``xy``; None for an empty map.
    coverage : Coverage
        The explored area.
    walls : WallLayers or None
        The robot's grid prepared for wall agreement; None without a grid.
    kind_density : ndarray of shape (len(NODE_KINDS),)
        Nodes of each kind per square metre of explored area: how likely a landmark of
        that kind turns up by chance at a given place.
    """

    robot_id: str
    compass: bool
    ids: list[str]
    xy: NDArray[np.float64]
    kinds: NDArray[np.int64]
    exits: NDArray[np.float64]
    exit_count: NDArray[np.int64]
    detections: NDArray[np.float64]
    links: NDArray[np.int64]
    link_set: frozenset[tuple[int, int]]
    tree: cKDTree | None
    coverage: Coverage
    kind_density: NDArray[np.float64]
    walls: WallLayers | None = None

    @property
    def size(self) -> int:
        """Number of nodes."""
        return len(self.ids)


def _assemble(
    robot_id: str,
    compass: bool,
    ids: list[str],
    xy: NDArray[np.float64],
    kinds: NDArray[np.int64],
    exits: NDArray[np.float64],
    detections: NDArray[np.float64],
    links: NDArray[np.int64],
) -> MapFeatures:
    coverage = _coverage(xy, links)
    area = max(float(coverage.mask.sum()) * COVERAGE_CELL**2, 1.0)
    density = np.bincount(kinds, minlength=len(NODE_KINDS)).astype(np.float64) / area
    return MapFeatures(
        robot_id=robot_id,
        compass=compass,
        ids=ids,
        xy=xy,
        kinds=kinds,
        exits=exits,
        exit_count=np.sum(~np.isnan(exits), axis=1).astype(np.int64),
        detections=detections,
        links=links,
        link_set=frozenset((min(a, b), max(a, b)) for a, b in links.tolist()),
        tree=cKDTree(xy) if len(ids) else None,
        coverage=coverage,
        kind_density=density,
    )


def subset_features(features: MapFeatures, nodes: NDArray[np.int64]) -> MapFeatures:
    """The features of a subset of a map's nodes, with the links among them.

    Parameters
    ----------
    features : MapFeatures
    nodes : ndarray of shape (k,), int64
        Node indices to keep, in the order wanted.

    Returns
    -------
    MapFeatures
    """
    remap = np.full(features.size, -1, dtype=np.int64)
    remap[nodes] = np.arange(nodes.size)
    links = remap[features.links] if features.links.size else features.links
    links = links[(links >= 0).all(axis=1)] if links.size else links.reshape(0, 2)
    return _assemble(
        features.robot_id,
        features.compass,
        [features.ids[i] for i in nodes.tolist()],
        features.xy[nodes],
        features.kinds[nodes],
        features.exits[nodes],
        features.detections[nodes],
        links,
    )


def map_features(robot_map: RobotMap) -> MapFeatures:
    """Convert a robot's map to :class:`MapFeatures`.

    Parameters
    ----------
    robot_map : RobotMap

    Returns
    -------
    MapFeatures
    """
    n = len(robot_map.nodes)
    xy = np.array([(node.x, node.y) for node in robot_map.nodes], dtype=np.float64).reshape(n, 2)
    kinds = np.array([KIND_CODES[node.kind] for node in robot_map.nodes], dtype=np.int64)
    exits = np.full((n, EXIT_SLOTS), np.nan)
    for row, node in enumerate(robot_map.nodes):
        values = node.exits[:EXIT_SLOTS]
        exits[row, : len(values)] = values
    detections = np.array([node.detections for node in robot_map.nodes], dtype=np.float64)
    index = robot_map.node_index()
    pairs = [(index[link.source], index[link.target]) for link in robot_map.links]
    links = np.array(pairs, dtype=np.int64).reshape(len(pairs), 2)
    features = _assemble(
        robot_map.robot_id,
        robot_map.heading_reference == "compass",
        [node.id for node in robot_map.nodes],
        xy,
        kinds,
        exits,
        detections,
        links,
    )
    if robot_map.grid is None:
        return features
    return replace(features, walls=wall_layers(robot_map.grid))
