"""Verifying a transform hypothesis: inliers, refinement, and the evidence for it."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest

from merging.config import MergeConfig
from merging.features import MapFeatures, map_features
from merging.verify import Alignment, evidence, pose_distance, verify
from schemas import Link, Node, NodeKind, RobotMap
from schemas.geometry import Pose, compose, invert, transform_points, wrap_angle
from topomerge.bench.synthetic_buildings import Building, RobotView

CONFIG = MergeConfig()
# B's frame seen from A's: p_A = R(theta) p_B + t
B_IN_A: Pose = (6.0, -3.0, math.radians(75))

ViewPair = tuple[Building, RobotView, RobotView]
"""A building and two robots' views of it (see conftest.py)."""


def _noisy_copy(robot_map: RobotMap, seed: int, drop: float = 0.2) -> tuple[RobotMap, list[int]]:
    """A's map as robot B would post it: in B's frame, noisy, some landmarks missed.

    Returns the copy and, for each of its nodes, the index of the node of A it copies.
    """
    rng = np.random.default_rng(seed)
    to_b = invert(B_IN_A)
    kept = [i for i in range(len(robot_map.nodes)) if rng.uniform() >= drop]
    nodes = []
    for new, i in enumerate(kept):
        n = robot_map.nodes[i]
        x, y = transform_points(to_b, [(n.x, n.y)])[0] + rng.normal(0.0, 0.1, size=2)
        exits = [float(wrap_angle(e + to_b[2] + rng.normal(0.0, 0.03))) for e in n.exits]
        nodes.append(Node(id=f"b{new}", kind=n.kind, x=float(x), y=float(y), exits=exits))
    old_to_new = {f"{robot_map.nodes[i].id}": f"b{new}" for new, i in enumerate(kept)}
    links = [
        link.model_copy(
            update={"source": old_to_new[link.source], "target": old_to_new[link.target]}
        )
        for link in robot_map.links
        if link.source in old_to_new and link.target in old_to_new
    ]
    copy = RobotMap(robot_id="b", seq=1, heading_reference="odometry", nodes=nodes, links=links)
    return copy, kept


def _views(
    overlapping_views: Callable[..., ViewPair],
) -> tuple[MapFeatures, MapFeatures, list[int]]:
    _, view, _ = overlapping_views(7, False)
    copy, kept = _noisy_copy(view.robot_map, seed=3)
    return map_features(view.robot_map), map_features(copy), kept


def _alignment_at(
    fa: MapFeatures, fb: MapFeatures, pose: Pose, a: np.ndarray, b: np.ndarray
) -> Alignment:
    """An alignment with the given pairs, residuals measured under ``pose``."""
    residuals = np.linalg.norm(transform_points(pose, fb.xy[b]) - fa.xy[a], axis=1)
    return Alignment(pose, a, b, np.ones(a.size), residuals, 0)


def test_verify_of_the_true_transform_finds_most_true_inliers(
    overlapping_views: Callable[..., ViewPair],
) -> None:
    fa, fb, kept = _views(overlapping_views)
    found = verify(fa, fb, B_IN_A, None, CONFIG)
    truth = {(kept[j], j) for j in range(fb.size)}
    pairs = set(zip(found.a.tolist(), found.b.tolist(), strict=True))
    assert len(pairs & truth) >= 0.9 * len(truth)
    assert len(pairs - truth) <= 1
    assert found.evidence > CONFIG.decision.min_evidence
    assert found.shared_links > 0
    assert np.all(found.residuals < 0.6)


def test_verify_refines_a_rough_pose_towards_the_truth(
    overlapping_views: Callable[..., ViewPair],
) -> None:
    fa, fb, _ = _views(overlapping_views)
    rough = compose(B_IN_A, (0.5, -0.4, math.radians(2.0)))
    found = verify(fa, fb, rough, 0, CONFIG)
    start_shift, start_turn = pose_distance(rough, B_IN_A, fb.xy)
    shift, turn = pose_distance(found.pose, B_IN_A, fb.xy)
    assert shift < 0.15 < start_shift
    assert turn < math.radians(0.5) < start_turn


def test_verify_of_a_far_off_pose_finds_little(overlapping_views: Callable[..., ViewPair]) -> None:
    fa, fb, kept = _views(overlapping_views)
    wrong = compose(B_IN_A, (0.0, 0.0, math.radians(90)))
    found = verify(fa, fb, wrong, None, CONFIG)
    truth = {(kept[j], j) for j in range(fb.size)}
    pairs = set(zip(found.a.tolist(), found.b.tolist(), strict=True))
    assert len(pairs & truth) <= 2
    assert found.evidence < verify(fa, fb, B_IN_A, None, CONFIG).evidence - 10


def test_verify_of_an_empty_map_returns_no_inliers() -> None:
    empty = map_features(RobotMap(robot_id="e", seq=0, heading_reference="odometry"))
    one = map_features(
        RobotMap(
            robot_id="o",
            seq=0,
            heading_reference="odometry",
            nodes=[Node(id="n", kind="corner", x=0.0, y=0.0)],
        )
    )
    assert verify(empty, one, B_IN_A, None, CONFIG).count == 0
    assert verify(one, empty, B_IN_A, None, CONFIG).count == 0


def test_evidence_is_higher_for_the_true_transform_than_for_a_shifted_one(
    overlapping_views: Callable[..., ViewPair],
) -> None:
    fa, fb, kept = _views(overlapping_views)
    a = np.asarray(kept, dtype=np.int64)
    b = np.arange(fb.size, dtype=np.int64)
    centre = fa.xy[a].mean(axis=0)
    right = evidence(fa, fb, _alignment_at(fa, fb, B_IN_A, a, b), centre, CONFIG)
    for shift in ((1.0, 0.0), (0.0, -2.0)):
        moved = compose((shift[0], shift[1], 0.0), B_IN_A)
        wrong = evidence(fa, fb, _alignment_at(fa, fb, moved, a, b), centre, CONFIG)
        assert wrong < right - 5.0


def _with_extra_landmark(robot_map: RobotMap, x: float, y: float) -> RobotMap:
    extra = Node(id="extra", kind="x_junction", x=x, y=y)
    return robot_map.model_copy(update={"nodes": [*robot_map.nodes, extra]})


def test_a_landmark_left_unmatched_inside_the_other_robots_area_lowers_the_evidence() -> None:
    # A: one long corridor with landmarks 10 m apart; B: the same landmarks, in B's frame
    xs = [0.0, 10.0, 20.0, 30.0]
    kinds: list[NodeKind] = ["dead_end", "t_junction", "corner", "door"]
    a_nodes = [
        Node(id=f"a{i}", kind=k, x=x, y=0.0) for i, (k, x) in enumerate(zip(kinds, xs, strict=True))
    ]
    a_map = RobotMap(robot_id="a", seq=0, heading_reference="odometry", nodes=a_nodes)
    to_b = invert(B_IN_A)
    b_xy = transform_points(to_b, [(x, 0.0) for x in xs])
    b_map = RobotMap(
        robot_id="b",
        seq=0,
        heading_reference="odometry",
        nodes=[
            Node(id=f"b{i}", kind=k, x=float(p[0]), y=float(p[1]))
            for i, (k, p) in enumerate(zip(kinds, b_xy, strict=True))
        ],
    )
    a_map = a_map.model_copy(update={"links": _chain_links(a_map)})
    b_map = b_map.model_copy(update={"links": _chain_links(b_map)})
    fa = map_features(a_map)
    pairs = np.arange(4, dtype=np.int64)
    centre = fa.xy.mean(axis=0)

    def score(robot_map: RobotMap) -> float:
        fb = map_features(robot_map)
        return evidence(fa, fb, _alignment_at(fa, fb, B_IN_A, pairs, pairs), centre, CONFIG)

    base = score(b_map)
    # B reports an X-junction half-way along A's explored corridor, which A never saw
    inside = transform_points(to_b, [(15.0, 0.0)])[0]
    # ... or far from anywhere A went
    outside = transform_points(to_b, [(15.0, 40.0)])[0]
    with_inside = score(_with_extra_landmark(b_map, float(inside[0]), float(inside[1])))
    with_outside = score(_with_extra_landmark(b_map, float(outside[0]), float(outside[1])))
    assert with_inside < base - 0.5
    assert with_outside == pytest.approx(base)


def _chain_links(robot_map: RobotMap) -> list[Link]:
    """Links joining consecutive nodes, as a robot walking a corridor would record them."""
    out = []
    for u, v in zip(robot_map.nodes, robot_map.nodes[1:], strict=False):
        dx, dy = v.x - u.x, v.y - u.y
        out.append(
            Link(source=u.id, target=v.id, length=math.hypot(dx, dy), bearing=math.atan2(dy, dx))
        )
    return out


def test_exits_that_agree_under_the_transform_add_evidence(
    overlapping_views: Callable[..., ViewPair],
) -> None:
    _, view, _ = overlapping_views(7, False)
    copy, kept = _noisy_copy(view.robot_map, seed=3)
    bare = copy.model_copy(
        update={"nodes": [n.model_copy(update={"exits": []}) for n in copy.nodes]}
    )
    fa = map_features(view.robot_map)
    a = np.asarray(kept, dtype=np.int64)
    centre = fa.xy[a].mean(axis=0)
    scores = []
    for robot_map in (copy, bare):
        fb = map_features(robot_map)
        b = np.arange(fb.size, dtype=np.int64)
        scores.append(evidence(fa, fb, _alignment_at(fa, fb, B_IN_A, a, b), centre, CONFIG))
    with_exits, without_exits = scores
    assert with_exits > without_exits + 5.0


def _long_map(robot_id: str, xy: np.ndarray, kinds: list[str]) -> RobotMap:
    nodes = [
        Node(id=f"{robot_id}{i}", kind=k, x=float(x), y=float(y))  # type: ignore[arg-type]
        for i, ((x, y), k) in enumerate(zip(xy, kinds, strict=True))
    ]
    links = [
        Link(
            source=nodes[i].id,
            target=nodes[i + 1].id,
            length=float(np.linalg.norm(xy[i + 1] - xy[i])),
            bearing=float(math.atan2(*(xy[i + 1] - xy[i])[::-1])),
        )
        for i in range(len(nodes) - 1)
    ]
    return RobotMap(
        robot_id=robot_id, seq=1, heading_reference="odometry", nodes=nodes, links=links
    )


def test_local_fits_keep_the_far_landmarks_of_a_bent_map_that_one_rigid_fit_loses() -> None:
    rng = np.random.default_rng(11)
    # Two parallel corridors 7 m apart, about 90 m long, landmarks every 2.5-6 m.
    x = np.cumsum(rng.uniform(2.5, 6.0, 40))
    x = x[x < 100.0]
    xy = np.vstack(
        [
            np.column_stack([x, rng.uniform(-0.5, 0.5, x.size)]),
            np.column_stack([x[::-1] + 1.0, 7.0 + rng.uniform(-0.5, 0.5, x.size)]),
        ]
    )
    choices = ["t_junction", "door", "corner", "x_junction", "dead_end", "opening"]
    kinds = [str(k) for k in rng.choice(choices, len(xy))]
    # B saw the same building, its map bent by heading drift into an arc of 0.25 degrees
    # per metre (about 25 degrees end to end), and posted it in its own frame.
    rate = math.radians(0.25)
    r = 1.0 / rate - xy[:, 1]
    bent = np.column_stack([r * np.sin(xy[:, 0] * rate), 1.0 / rate - r * np.cos(xy[:, 0] * rate)])
    in_b = transform_points(invert(B_IN_A), bent) + rng.normal(0.0, 0.1, bent.shape)
    fa = map_features(_long_map("a", xy, kinds))
    fb = map_features(_long_map("b", in_b, kinds))
    rigid = verify(fa, fb, B_IN_A, None, CONFIG)
    bending = replace(CONFIG, verification=replace(CONFIG.verification, bend_length=10.0))
    local = verify(fa, fb, B_IN_A, None, bending)

    def right(m: Alignment) -> int:
        return int(np.sum(m.a == m.b))  # node i of A is node i of B

    assert right(rigid) < 0.8 * len(xy)
    assert right(local) >= 0.95 * len(xy)
    assert right(local) == local.count  # no wrong pair gained
    assert local.evidence > rigid.evidence
