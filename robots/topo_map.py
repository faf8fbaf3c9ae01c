"""The robot's topological map: landmarks and the links travelled (Dedeoglu et al. 1999 §2.2.2)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from robots.errors import RobotsError
from schemas import Link, LinkKind, Node, NodeKind, normalize_angle

__all__ = [
    "TopoLink",
    "TopoMapError",
    "TopoNode",
    "TopologicalMap",
    "merge_exits",
]

EXIT_TOLERANCE = math.radians(30.0)
"""Two exit headings closer than this are the same exit (our choice: corridors are orthogonal)."""


class TopoMapError(RobotsError):
    """A node or link that does not exist, or an impossible link (the message says which)."""


@dataclass
class TopoNode:
    """A landmark (Dedeoglu et al. 1999 §2.2.2: kind, position, exits, detections and visits).

    Attributes
    ----------
    id : str
    kind : str
        One of :data:`schemas.NODE_KINDS`.
    x, y : float
        Position in the robot's map frame, metres.
    exits : list of float
        Headings of the corridors leaving the node, radians in the map frame.
    detections : int
        How many times the landmark was detected.
    visits : int
        How many times the robot was actually at it.
    attributes : dict
        Free-form facts (e.g. the gap width of a door).
    sigma : float or None
        Standard deviation of the position, metres, isotropic (exported as
        ``position_covariance``); None when unknown.
    """

    id: str
    kind: NodeKind
    x: float
    y: float
    exits: list[float] = field(default_factory=list)
    detections: int = 1
    visits: int = 0
    attributes: dict[str, str | int | float | bool] = field(default_factory=dict)
    sigma: float | None = None

    def to_schema(self) -> Node:
        """The wire form, :class:`schemas.Node`."""
        return Node(
            id=self.id,
            kind=self.kind,
            x=float(self.x),
            y=float(self.y),
            exits=[normalize_angle(e) for e in self.exits][:8],
            detections=max(1, self.detections),
            visits=self.visits,
            attributes=dict(self.attributes),
            position_covariance=(
                None if self.sigma is None else (self.sigma**2, 0.0, self.sigma**2)
            ),
        )


@dataclass
class TopoLink:
    """A traversable connection (Dedeoglu et al. 1999 §2.2.2: length, bearing, kind, traversals).

    Attributes
    ----------
    source, target : str
        Node ids, in the direction of the first traversal.
    length : float
        Distance travelled between the two nodes on the first traversal, metres.
    bearing : float
        Direction from source to target in the map frame, radians.
    kind : str
        One of :data:`schemas.LINK_KINDS`.
    compass : float or None
        Mean raw compass heading while traversing source to target, radians.
    traversals : int
        How many times the robot went along the link, either way.
    """

    source: str
    target: str
    length: float
    bearing: float
    kind: LinkKind = "corridor"
    compass: float | None = None
    traversals: int = 1

    def to_schema(self) -> Link:
        """The wire form, :class:`schemas.Link`."""
        return Link(
            source=self.source,
            target=self.target,
            length=max(0.0, float(self.length)),
            bearing=normalize_angle(self.bearing),
            kind=self.kind,
            compass=None if self.compass is None else normalize_angle(self.compass),
            traversals=self.traversals,
        )


def merge_exits(
    exits: list[float], new: list[float], tolerance: float = EXIT_TOLERANCE
) -> list[float]:
    """Union of two exit lists; headings within ``tolerance`` count as one (kept from ``exits``).

    Parameters
    ----------
    exits, new : list of float
        Headings, radians.
    tolerance : float
        Radians.

    Returns
    -------
    list of float
        ``exits`` followed by the headings of ``new`` that match none of them.
    """
    out = list(exits)
    for e in new:
        if all(abs(math.remainder(e - o, 2.0 * math.pi)) > tolerance for o in out):
            out.append(e)
    return out


class TopologicalMap:
    """Nodes and links of one robot, in its map frame.

    Node ids are ``n0``, ``n1``, ... in order of creation. Links are undirected for
    counting (a traversal either way increments ``traversals``) and keep the direction of
    their first traversal.
    """

    def __init__(self) -> None:
        self._nodes: dict[str, TopoNode] = {}
        self._links: dict[tuple[str, str], TopoLink] = {}
        self._next = 0

    # ------------------------------------------------------------------ nodes
    @property
    def nodes(self) -> list[TopoNode]:
        """All nodes, oldest first."""
        return list(self._nodes.values())

    @property
    def links(self) -> list[TopoLink]:
        """All links, oldest first."""
        return list(self._links.values())

    def node(self, node_id: str) -> TopoNode:
        """The node with this id.

        Raises
        ------
        TopoMapError
            If there is none.
        """
        try:
            return self._nodes[node_id]
        except KeyError:
            raise TopoMapError(f"no node {node_id!r} in the map") from None

    def add_node(
        self,
        kind: NodeKind,
        x: float,
        y: float,
        exits: list[float] | None = None,
        *,
        visited: bool = False,
        attributes: dict[str, str | int | float | bool] | None = None,
        sigma: float | None = None,
    ) -> TopoNode:
        """Create a landmark node detected once (and visited once if ``visited``)."""
        if not (math.isfinite(x) and math.isfinite(y)):
            raise TopoMapError(f"node position ({x}, {y}) is not finite")
        node = TopoNode(
            id=f"n{self._next}",
            kind=kind,
            x=float(x),
            y=float(y),
            exits=list(exits or []),
            detections=1,
            visits=1 if visited else 0,
            attributes=dict(attributes or {}),
            sigma=sigma,
        )
        self._next += 1
        self._nodes[node.id] = node
        return node

    def redetect(
        self, node_id: str, exits: list[float] | None = None, *, visited: bool = False
    ) -> TopoNode:
        """Count another detection (and visit) of an existing landmark; merge its exits."""
        node = self.node(node_id)
        node.detections += 1
        if visited:
            node.visits += 1
        if exits:
            node.exits = merge_exits(node.exits, exits)[:8]
        return node

    # ------------------------------------------------------------------ links
    def link(self, source: str, target: str) -> TopoLink | None:
        """The link between two nodes, either direction, or None."""
        key = (source, target) if source <= target else (target, source)
        return self._links.get(key)

    def traverse(
        self,
        source: str,
        target: str,
        length: float,
        *,
        compass: float | None = None,
        kind: LinkKind = "corridor",
    ) -> TopoLink:
        """Record that the robot went from ``source`` to ``target``.

        A new link gets the travelled ``length``, the bearing between the two nodes'
        positions and the mean compass reading; an existing one only counts the traversal.

        Raises
        ------
        TopoMapError
            Unknown node, or source equal to target.
        """
        if source == target:
            raise TopoMapError(f"cannot link node {source!r} to itself")
        a, b = self.node(source), self.node(target)
        existing = self.link(source, target)
        if existing is not None:
            existing.traversals += 1
            return existing
        created = TopoLink(
            source=source,
            target=target,
            length=float(length),
            bearing=math.atan2(b.y - a.y, b.x - a.x),
            kind=kind,
            compass=compass,
        )
        key = (source, target) if source <= target else (target, source)
        self._links[key] = created
        return created

    def neighbours(self, node_id: str) -> list[str]:
        """Ids of the nodes linked to ``node_id``."""
        out = []
        for link in self._links.values():
            if link.source == node_id:
                out.append(link.target)
            elif link.target == node_id:
                out.append(link.source)
        return out

    def link_headings(self, node_id: str) -> list[float]:
        """Bearings of the links leaving ``node_id``, radians in the map frame."""
        out = []
        for link in self._links.values():
            if link.source == node_id:
                out.append(link.bearing)
            elif link.target == node_id:
                out.append(normalize_angle(link.bearing + math.pi))
        return out

    # ------------------------------------------------------------------ export
    def to_schema(self) -> tuple[list[Node], list[Link]]:
        """Nodes and links in wire form."""
        return [n.to_schema() for n in self._nodes.values()], [
            link.to_schema() for link in self._links.values()
        ]
