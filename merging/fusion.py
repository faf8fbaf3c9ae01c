"""Fusing the robots' graphs: matched nodes become one, links are unioned."""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from networkx.utils import UnionFind
from numpy.typing import NDArray

from merging.anchoring import Anchoring
from merging.features import MapFeatures
from schemas import (
    Link,
    LinkKind,
    MergedLink,
    MergedNode,
    NodeKind,
    NodeRef,
    RobotMap,
    normalize_angle,
)
from schemas.geometry import transform_points, wrap_angle

__all__ = ["cluster_headings", "fuse_graphs"]

_SPECIFICITY: dict[str, int] = {
    "x_junction": 6,
    "t_junction": 5,
    "corner": 4,
    "dead_end": 4,
    "door": 3,
    "opening": 2,
    "room": 2,
    "unknown": 0,
}


def cluster_headings(headings: list[float], weights: list[float], tolerance: float) -> list[float]:
    """Merge headings closer than ``tolerance`` (radians) into their weighted circular mean.

    Greedy: headings are visited in decreasing weight; each joins the first cluster whose
    running mean is within ``tolerance``, else starts a new one. Returns the cluster means
    wrapped to (-pi, pi], sorted.
    """
    order = sorted(range(len(headings)), key=lambda i: -weights[i])
    sums: list[list[float]] = []  # per cluster: weighted sum of cos, of sin
    cos_tol = math.cos(tolerance)
    for i in order:
        c, s, w = math.cos(headings[i]), math.sin(headings[i]), weights[i]
        for cluster in sums:
            norm = math.hypot(cluster[0], cluster[1])
            if norm > 0 and (c * cluster[0] + s * cluster[1]) / norm >= cos_tol:
                cluster[0] += w * c
                cluster[1] += w * s
                break
        else:
            sums.append([w * c, w * s])
    return sorted(float(wrap_angle(math.atan2(sy, sx))) for sx, sy in sums)


@dataclass
class _LinkSum:
    """Running totals of the robots' links between one pair of merged nodes."""

    lengths: list[float] = field(default_factory=list)
    traversals: int = 0
    kinds: Counter[LinkKind] = field(default_factory=Counter)
    robots: set[str] = field(default_factory=set)

    def add(self, robot_id: str, link: Link) -> None:
        self.lengths.append(link.length)
        self.traversals += link.traversals
        self.kinds[link.kind] += 1
        self.robots.add(robot_id)


def _single(
    maps: Mapping[str, RobotMap],
    anchoring: Anchoring,
    placed: Mapping[str, NDArray[np.float64]],
    component_of: Mapping[str, int],
    member: tuple[str, int],
    merged_id: dict[tuple[str, int], str],
) -> MergedNode:
    """A node no other robot's node was fused with, moved into its component's frame."""
    robot_id, index = member
    node = maps[robot_id].nodes[index]
    node_id = f"{robot_id}/{node.id}"
    merged_id[member] = node_id
    turn = anchoring.poses[robot_id][2]
    x, y = placed[robot_id][index]
    return MergedNode.model_construct(
        id=node_id,
        component=component_of[robot_id],
        kind=node.kind,
        x=float(x),
        y=float(y),
        exits=sorted(normalize_angle(e + turn) for e in node.exits),
        detections=node.detections,
        visits=node.visits,
        anchor=False,
        provenance=[NodeRef.model_construct(robot_id=robot_id, node_id=node.id)],
    )


def fuse_graphs(
    maps: Mapping[str, RobotMap],
    features: Mapping[str, MapFeatures],
    anchoring: Anchoring,
    exit_tolerance: float,
    max_anchor_distance: float,
) -> tuple[list[MergedNode], list[MergedLink]]:
    """Build the merged graph of every component.

    Nodes matched across robots (the inliers of the kept matches) become one merged
    node: position the detection-weighted mean of the members in the component frame,
    kind the detection-weighted vote (ties to the more specific kind), exits clustered,
    detection and visit counters summed, provenance kept. Unmatched nodes are carried
    over through their robot's pose. Links are unioned: one merged link per pair of
    merged nodes, length averaged, traversals summed, the robots that have it listed.

    Parameters
    ----------
    maps : mapping of str to RobotMap
    features : mapping of str to MapFeatures
    anchoring : Anchoring
    exit_tolerance : float
        Radians within which exits are one.
    max_anchor_distance : float
        Metres; a correspondence the final poses put farther apart is not fused.

    Returns
    -------
    (list of MergedNode, list of MergedLink)
        Sorted by id, and by (source, target). Built with ``model_construct``: every
        value comes from validated robot maps and is already in range, and validating
        thousands of nodes again would cost more than the matching.
    """
    # matched nodes of different robots become one merged node (networkx's union-find)
    uf = UnionFind()
    for (a, b), match in anchoring.edges.items():
        if match.best is None:
            continue
        pa = transform_points(anchoring.poses[a], features[a].xy[match.best.a])
        pb = transform_points(anchoring.poses[b], features[b].xy[match.best.b])
        close = np.linalg.norm(pa - pb, axis=1) <= max_anchor_distance
        for i, j, ok in zip(
            match.best.a.tolist(), match.best.b.tolist(), close.tolist(), strict=True
        ):
            if ok:
                uf.union((a, int(i)), (b, int(j)))

    groups: dict[tuple[str, int], list[tuple[str, int]]] = defaultdict(list)
    for robot_id, robot_map in maps.items():
        for index in range(len(robot_map.nodes)):
            groups[uf[(robot_id, index)]].append((robot_id, index))

    # Every robot's nodes in its component's frame, once (vectorised).
    placed = {
        r: transform_points(anchoring.poses[r], features[r].xy) for r in maps if features[r].size
    }
    component_of = {r: anchoring.component_of(r) for r in maps}
    merged_id: dict[tuple[str, int], str] = {}
    nodes: list[MergedNode] = []
    for members in groups.values():
        if len(members) == 1:  # most nodes: carried over through the robot's pose
            nodes.append(_single(maps, anchoring, placed, component_of, members[0], merged_id))
            continue
        members.sort(key=lambda m: (m[0], maps[m[0]].nodes[m[1]].id))
        first_robot, first_index = members[0]
        node_id = f"{first_robot}/{maps[first_robot].nodes[first_index].id}"
        heads: list[float] = []
        head_w: list[float] = []
        votes: Counter[NodeKind] = Counter()
        weights = np.empty(len(members))
        xy = np.empty((len(members), 2))
        visits = 0
        provenance: list[NodeRef] = []
        for k, (robot_id, index) in enumerate(members):
            node = maps[robot_id].nodes[index]
            turn = anchoring.poses[robot_id][2]
            xy[k] = placed[robot_id][index]
            weights[k] = node.detections
            heads.extend(e + turn for e in node.exits)
            head_w.extend([float(node.detections)] * len(node.exits))
            votes[node.kind] += node.detections
            visits += node.visits
            provenance.append(NodeRef.model_construct(robot_id=robot_id, node_id=node.id))
            merged_id[(robot_id, index)] = node_id
        x, y = (weights @ xy) / weights.sum()
        nodes.append(
            MergedNode.model_construct(
                id=node_id,
                component=component_of[first_robot],
                kind=max(votes, key=lambda kind: (votes[kind], _SPECIFICITY[kind])),
                x=float(x),
                y=float(y),
                exits=cluster_headings(heads, head_w, exit_tolerance),
                detections=int(weights.sum()),
                visits=visits,
                anchor=len({robot for robot, _ in members}) > 1,
                provenance=provenance,
            )
        )
    nodes.sort(key=lambda n: n.id)
    position = {n.id: (n.x, n.y, n.component) for n in nodes}

    acc: dict[tuple[str, str], _LinkSum] = {}
    for robot_id, robot_map in maps.items():
        position_of = robot_map.node_index()
        for link in robot_map.links:
            s = merged_id[(robot_id, position_of[link.source])]
            t = merged_id[(robot_id, position_of[link.target])]
            if s != t:
                acc.setdefault((min(s, t), max(s, t)), _LinkSum()).add(robot_id, link)
    links: list[MergedLink] = []
    for (s, t), total in sorted(acc.items()):
        sx, sy, comp = position[s]
        tx, ty, _ = position[t]
        links.append(
            MergedLink.model_construct(
                source=s,
                target=t,
                component=comp,
                length=sum(total.lengths) / len(total.lengths),
                bearing=math.atan2(ty - sy, tx - sx),
                kind=total.kinds.most_common(1)[0][0],
                traversals=total.traversals,
                robots=sorted(total.robots),
            )
        )
    return nodes, links
