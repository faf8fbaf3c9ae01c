"""Relocalization: match a new landmark to the robot's own nodes (Dedeoglu et al. 1999 §2.3.2)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from robots.topo_map import TopologicalMap, TopoNode
from schemas import NodeKind

__all__ = [
    "JUNCTION_KINDS",
    "Match",
    "RelocalizationConfig",
    "exits_agree",
    "find_match",
    "kind_from_exits",
]

JUNCTION_KINDS: frozenset[str] = frozenset({"corner", "t_junction", "x_junction"})
"""Kinds that differ only by their number of exits; a corner seen again with one more exit
open is the same place, a T-junction."""


@dataclass(frozen=True)
class RelocalizationConfig:
    """Matching thresholds (our values; Dedeoglu et al. 1999 states the criteria, not numbers).

    Attributes
    ----------
    base_radius : float
        Search radius right after a correction, metres.
    radius_per_metre : float
        Growth of the radius with distance travelled since the last correction (the
        odometry error it may have accumulated: twice the corrected odometry's drift,
        under 1 % in ``bench landmarks``), metres per metre.
    max_radius : float
        Dedeoglu et al. (1999) §2.3.2: position corrections of up to 10 metres.
    door_radius : float
        Doors are many and alike (one every few metres): they only match this close and
        never correct the pose, metres.
    exit_tolerance : float
        Exit headings within this agree, radians.
    ambiguity_ratio : float
        The best candidate must be this many times closer than the second best to be a
        unique and strong match.
    """

    base_radius: float = 1.5
    radius_per_metre: float = 0.02
    max_radius: float = 10.0
    door_radius: float = 1.2
    exit_tolerance: float = math.radians(30.0)
    ambiguity_ratio: float = 2.0

    def radius(self, kind: str, travelled: float) -> float:
        """Search radius for a landmark of this kind after ``travelled`` metres, metres."""
        if kind == "door":
            return self.door_radius
        return min(self.max_radius, self.base_radius + self.radius_per_metre * travelled)


@dataclass(frozen=True)
class Match:
    """A unique, strong match of a new landmark to an existing node.

    Attributes
    ----------
    node_id : str
    distance : float
        Between the new landmark and the node, metres.
    corrects_pose : bool
        Whether the match may correct the robot's pose (junctions and dead ends: "corridors
        that come to an end ... are ranked higher"; doors never).
    """

    node_id: str
    distance: float
    corrects_pose: bool


def kind_from_exits(exits: list[float]) -> NodeKind:
    """corner / t_junction / x_junction from the number of distinct exits (2, 3, 4)."""
    n = len(exits)
    if n <= 1:
        return "dead_end"
    if n == 2:
        return "corner"
    if n == 3:
        return "t_junction"
    return "x_junction"


def _close(a: float, b: float, tol: float) -> bool:
    return abs(math.remainder(a - b, 2.0 * math.pi)) <= tol


def exits_agree(new: list[float], old: list[float], tolerance: float) -> bool:
    """Whether the exits of a new observation fit a node's.

    Every exit of the smaller set must match one of the larger set (a junction seen
    from another arm may show fewer exits, never different ones).
    """
    if not new or not old:
        return True
    small, large = (new, old) if len(new) <= len(old) else (old, new)
    return all(any(_close(a, b, tolerance) for b in large) for a in small)


def _compatible(kind: str, node: TopoNode) -> bool:
    if kind == node.kind:
        return True
    return kind in JUNCTION_KINDS and node.kind in JUNCTION_KINDS


def find_match(
    topo: TopologicalMap,
    kind: str,
    x: float,
    y: float,
    exits: list[float],
    *,
    travelled: float,
    config: RelocalizationConfig | None = None,
    exclude: frozenset[str] = frozenset(),
) -> Match | None:
    """Search the map for the node a new landmark is a revisit of (Dedeoglu et al. 1999 §2.3.2).

    The criteria are Dedeoglu et al.'s (1999): the node's approximate coordinates (within a radius
    that
    grows with the distance travelled since the last correction, at most 10 m), its kind
    (junction kinds are interchangeable within ``base_radius``, since an exit may have
    been missed), and the
    headings of its exits (which, in a compass-referenced map, are compass headings). A
    match is returned only if it is unique and strong: no other candidate within
    ``ambiguity_ratio`` times its distance.

    Parameters
    ----------
    topo : TopologicalMap
    kind : str
    x, y : float
        Position of the new landmark, map frame, metres.
    exits : list of float
        Its exit headings, radians.
    travelled : float
        Metres since the last pose correction.
    config : RelocalizationConfig, optional
    exclude : frozenset of str
        Node ids that may not match (e.g. the node just left).

    Returns
    -------
    Match or None
    """
    cfg = config or RelocalizationConfig()
    radius = cfg.radius(kind, travelled)
    scored: list[tuple[float, TopoNode]] = []
    for node in topo.nodes:
        if node.id in exclude or not _compatible(kind, node):
            continue
        d = math.hypot(node.x - x, node.y - y)
        if d > radius:
            continue
        if node.kind != kind and d > cfg.base_radius:
            continue  # another junction kind (an exit missed) only close by
        if not exits_agree(exits, node.exits, cfg.exit_tolerance):
            continue
        scored.append((d, node))
    if not scored:
        return None
    scored.sort(key=lambda item: item[0])
    best_d, best = scored[0]
    if len(scored) > 1 and scored[1][0] < cfg.ambiguity_ratio * max(best_d, 0.25):
        return None
    return Match(best.id, best_d, corrects_pose=kind != "door" and best.kind != "door")
