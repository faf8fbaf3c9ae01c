"""Fusing graphs: matched nodes become one, unmatched ones are carried over, links unioned."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merging.anchoring import Anchoring
from merging.features import map_features
from merging.fusion import cluster_headings, fuse_graphs
from merging.pairwise import PairMatch
from merging.verify import Alignment
from schemas import Link, MergedLink, MergedNode, Node, NodeKind, RobotMap
from schemas.geometry import Pose, invert, transform_points, wrap_angle

B_POSE: Pose = (5.0, -2.0, math.radians(60))
"""Pose of robot b's frame in the merged frame (robot a's)."""
TOLERANCE = math.radians(25)


def _link(source: Node, target: Node, traversals: int = 1) -> Link:
    dx, dy = target.x - source.x, target.y - source.y
    return Link(
        source=source.id,
        target=target.id,
        length=math.hypot(dx, dy),
        bearing=math.atan2(dy, dx),
        traversals=traversals,
    )


def _b_node(
    node_id: str,
    kind: NodeKind,
    merged_xy: tuple[float, float],
    merged_exits: list[float],
    detections: int = 1,
    visits: int = 0,
) -> Node:
    """A node of robot b given where it is in the merged frame."""
    x, y = transform_points(invert(B_POSE), [merged_xy])[0]
    exits = [float(wrap_angle(e - B_POSE[2])) for e in merged_exits]
    return Node(
        id=node_id,
        kind=kind,
        x=float(x),
        y=float(y),
        exits=exits,
        detections=detections,
        visits=visits,
    )


A0 = Node(id="a0", kind="corner", x=0.0, y=0.0, exits=[0.0, math.pi / 2], detections=2, visits=1)
A1 = Node(id="a1", kind="dead_end", x=10.0, y=0.0, exits=[math.pi])
A2 = Node(id="a2", kind="door", x=0.0, y=10.0)
# b saw a0 0.2 m further east (and three times), a1 where a saw it, and an X-junction beyond
B0 = _b_node("b0", "corner", (0.2, 0.0), [0.05, math.pi / 2 - 0.05], detections=3, visits=2)
B1 = _b_node("b1", "dead_end", (10.0, 0.0), [math.pi])
B3 = _b_node("b3", "x_junction", (20.0, 0.0), [0.0, math.pi / 2, math.pi, -math.pi / 2])

MAP_A = RobotMap(
    robot_id="a",
    seq=1,
    heading_reference="odometry",
    nodes=[A0, A1, A2],
    links=[_link(A0, A1), _link(A0, A2)],
)
MAP_B = RobotMap(
    robot_id="b",
    seq=1,
    heading_reference="odometry",
    nodes=[B0, B1, B3],
    links=[_link(B1, B0, traversals=2), _link(B1, B3)],
)


def _fuse(
    pairs: list[tuple[int, int]], max_anchor_distance: float = 2.5
) -> tuple[dict[str, MergedNode], list[MergedLink]]:
    maps = {"a": MAP_A, "b": MAP_B}
    features = {r: map_features(m) for r, m in maps.items()}
    ia = np.array([p[0] for p in pairs], dtype=np.int64)
    ib = np.array([p[1] for p in pairs], dtype=np.int64)
    match = PairMatch(
        "a",
        "b",
        None,
        "fabricated",
        Alignment(B_POSE, ia, ib, np.ones(ia.size), np.zeros(ia.size), 1, 30.0),
    )
    anchoring = Anchoring(
        components=[["a", "b"]],
        roots=["a"],
        poses={"a": (0.0, 0.0, 0.0), "b": B_POSE},
        parent={"a": None, "b": "a"},
        edges={("a", "b"): match},
    )
    nodes, links = fuse_graphs(maps, features, anchoring, TOLERANCE, max_anchor_distance)
    return {n.id: n for n in nodes}, links


def test_matched_nodes_become_one_node_with_summed_counters_and_both_provenances() -> None:
    nodes, _ = _fuse([(0, 0), (1, 1)])
    assert len(nodes) == 4
    corner = nodes["a/a0"]
    assert corner.anchor
    assert corner.kind == "corner"
    assert corner.detections == 5
    assert corner.visits == 3
    assert {(r.robot_id, r.node_id) for r in corner.provenance} == {("a", "a0"), ("b", "b0")}
    # detection-weighted mean: (2 * 0.0 + 3 * 0.2) / 5
    assert corner.x == pytest.approx(0.12)
    assert corner.y == pytest.approx(0.0, abs=1e-9)
    # exits 0.05 rad apart are one exit each
    assert len(corner.exits) == 2
    assert min(abs(e) for e in corner.exits) < 0.05
    assert nodes["a/a1"].anchor
    assert nodes["a/a1"].detections == 2


def test_unmatched_nodes_are_carried_over_through_their_robots_pose() -> None:
    nodes, _ = _fuse([(0, 0), (1, 1)])
    door = nodes["a/a2"]
    assert (door.x, door.y) == (0.0, 10.0)
    assert not door.anchor
    junction = nodes["b/b3"]
    assert junction.x == pytest.approx(20.0)
    assert junction.y == pytest.approx(0.0, abs=1e-9)
    assert junction.kind == "x_junction"
    assert [(r.robot_id, r.node_id) for r in junction.provenance] == [("b", "b3")]
    # exits turned into the merged frame
    np.testing.assert_allclose(
        sorted(junction.exits), [-math.pi / 2, 0.0, math.pi / 2, math.pi], atol=1e-9
    )


def test_links_are_unioned_without_duplicates() -> None:
    _, links = _fuse([(0, 0), (1, 1)])
    by_pair = {(link.source, link.target): link for link in links}
    assert len(links) == 3
    assert set(by_pair) == {("a/a0", "a/a1"), ("a/a0", "a/a2"), ("a/a1", "b/b3")}
    shared = by_pair["a/a0", "a/a1"]
    assert shared.robots == ["a", "b"]
    assert shared.traversals == 3
    assert shared.length == pytest.approx((10.0 + 9.8) / 2)
    assert by_pair["a/a1", "b/b3"].robots == ["b"]
    # the bearing is recomputed in the merged frame: a1 to b3 points east
    assert by_pair["a/a1", "b/b3"].bearing == pytest.approx(0.0, abs=1e-9)


def test_without_matches_every_node_and_link_is_kept_apart() -> None:
    nodes, links = _fuse([])
    assert len(nodes) == 6
    assert not any(n.anchor for n in nodes.values())
    assert len(links) == 4


def test_correspondences_that_the_poses_put_far_apart_are_not_fused() -> None:
    # a0 and b0 are 0.2 m apart, a1 and b1 0 m; a 0.1 m limit keeps only the second
    nodes, _ = _fuse([(0, 0), (1, 1)], max_anchor_distance=0.1)
    assert len(nodes) == 5
    assert not nodes["a/a0"].anchor
    assert "b/b0" in nodes
    assert nodes["a/a1"].anchor


def test_the_fused_kind_is_the_detection_weighted_vote() -> None:
    # a1 (dead end, 1 detection) fused with b3 (X-junction, 1): the tie goes to the more
    # specific kind
    nodes, _ = _fuse([(1, 2)], max_anchor_distance=20.0)
    assert nodes["a/a1"].kind == "x_junction"


def test_cluster_headings_merges_close_headings_into_their_weighted_mean() -> None:
    out = cluster_headings([0.0, 0.1, math.pi / 2], [3.0, 1.0, 1.0], tolerance=0.2)
    assert len(out) == 2
    assert out[0] == pytest.approx(math.atan2(math.sin(0.1), 3.0 + math.cos(0.1)))
    assert out[1] == pytest.approx(math.pi / 2)


def test_cluster_headings_keeps_headings_farther_apart_than_the_tolerance() -> None:
    out = cluster_headings([0.0, 0.5, 1.0], [1.0, 1.0, 1.0], tolerance=0.2)
    assert out == pytest.approx([0.0, 0.5, 1.0])


def test_cluster_headings_joins_headings_across_the_pi_seam() -> None:
    out = cluster_headings([math.pi - 0.05, -math.pi + 0.05], [1.0, 1.0], tolerance=0.2)
    assert len(out) == 1
    assert abs(math.remainder(out[0] - math.pi, 2 * math.pi)) < 1e-9
    assert -math.pi < out[0] <= math.pi


def test_cluster_headings_of_nothing_is_nothing() -> None:
    assert cluster_headings([], [], tolerance=0.2) == []
