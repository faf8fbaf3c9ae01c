"""Anchoring N robots: chained poses, joint refinement, dropping contradicted matches, roots."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest

from merging.anchoring import anchor_robots, edge_residuals
from merging.config import MergeConfig
from merging.features import MapFeatures, map_features
from merging.pairwise import PairMatch
from merging.verify import Alignment
from schemas import Node, RefusalCode, RobotMap
from schemas.geometry import Pose, compose, invert, transform_points
from topomerge.bench.synthetic_buildings import RobotView, oracle_alignment, true_correspondences

RNG = np.random.default_rng(11)
WORLD = RNG.uniform(0.0, 40.0, size=(30, 2))
"""True landmark positions, metres."""
FRAMES: dict[str, Pose] = {
    "a": (2.0, 3.0, 0.4),
    "b": (15.0, -4.0, -2.0),
    "c": (30.0, 20.0, 2.9),
    "d": (-50.0, 0.0, 1.0),
    "e": (20.0, 30.0, -0.7),
}
"""True pose of each robot's frame in the world."""
SEES = {
    "a": list(range(0, 15)),
    "b": list(range(8, 23)),
    "c": [*range(0, 6), *range(16, 30)],
    "d": list(range(0, 30)),
    "e": list(range(16, 30)),
}
"""The landmarks each robot mapped (d's map is used only as a lone robot; e shares
landmarks with b and c but none with a)."""


def _features(robot_id: str) -> MapFeatures:
    local = transform_points(invert(FRAMES[robot_id]), WORLD[SEES[robot_id]])
    nodes = [
        Node(id=f"{robot_id}{k}", kind="corner", x=float(x), y=float(y))
        for k, (x, y) in zip(SEES[robot_id], local, strict=True)
    ]
    return map_features(
        RobotMap(robot_id=robot_id, seq=0, heading_reference="odometry", nodes=nodes)
    )


FEATURES = {r: _features(r) for r in FRAMES}


def _truth(a: str, b: str) -> Pose:
    """True pose of b's frame in a's frame."""
    return compose(invert(FRAMES[a]), FRAMES[b])


def _match(
    a: str,
    b: str,
    *,
    pose: Pose | None = None,
    pairs: list[tuple[int, int]] | None = None,
    evidence: float = 30.0,
    accepted: bool = True,
) -> PairMatch:
    """An accepted match of b into a; by default the true pose and the true landmarks."""
    if pairs is None:
        shared = sorted(set(SEES[a]) & set(SEES[b]))
        pairs = [(SEES[a].index(k), SEES[b].index(k)) for k in shared]
    ia = np.array([p[0] for p in pairs], dtype=np.int64)
    ib = np.array([p[1] for p in pairs], dtype=np.int64)
    alignment = Alignment(
        pose=_truth(a, b) if pose is None else pose,
        a=ia,
        b=ib,
        weights=np.ones(ia.size),
        residuals=np.zeros(ia.size),
        shared_links=0,
        evidence=evidence,
    )
    refusal = None if accepted else RefusalCode.WEAK_EVIDENCE
    return PairMatch(a, b, refusal, "fabricated", alignment, confidence=0.9)


def _close(p: Pose, q: Pose, metres: float = 1e-6, radians: float = 1e-6) -> bool:
    return (
        math.hypot(p[0] - q[0], p[1] - q[1]) <= metres
        and abs(math.remainder(p[2] - q[2], 2 * math.pi)) <= radians
    )


def test_a_chain_of_matches_places_the_last_robot_by_composition() -> None:
    matches = {("a", "b"): _match("a", "b"), ("b", "c"): _match("b", "c")}
    result = anchor_robots(["a", "b", "c"], matches, FEATURES)
    assert result.components == [["a", "b", "c"]]
    assert result.roots == ["a"]
    assert result.poses["a"] == (0.0, 0.0, 0.0)
    assert _close(result.poses["b"], _truth("a", "b"))
    assert _close(result.poses["c"], compose(_truth("a", "b"), _truth("b", "c")))
    assert _close(result.poses["c"], _truth("a", "c"))
    assert result.parent == {"a": None, "b": "a", "c": "b"}
    assert result.dropped == []


def test_a_match_in_either_direction_places_the_robot() -> None:
    # the match is keyed (c, b): c's pose comes from its inverse
    matches = {("a", "b"): _match("a", "b"), ("c", "b"): _match("c", "b")}
    result = anchor_robots(["a", "b", "c"], matches, FEATURES)
    assert _close(result.poses["c"], _truth("a", "c"))


def test_with_a_loop_the_joint_refinement_keeps_all_matches_and_fixes_chained_errors() -> None:
    off: Pose = (0.4, -0.3, math.radians(2.0))
    matches = {
        ("a", "b"): _match("a", "b", pose=compose(_truth("a", "b"), off), evidence=40.0),
        ("b", "c"): _match("b", "c", pose=compose(_truth("b", "c"), off), evidence=40.0),
        ("a", "c"): _match("a", "c", evidence=20.0),
    }
    chained = compose(matches["a", "b"].pose, matches["b", "c"].pose)  # type: ignore[arg-type]
    assert not _close(chained, _truth("a", "c"), metres=0.3)
    result = anchor_robots(["a", "b", "c"], matches, FEATURES)
    assert result.dropped == []
    assert set(result.edges) == set(matches)
    # the anchors are exact, so the joint solution is the truth
    assert _close(result.poses["b"], _truth("a", "b"), metres=1e-3, radians=1e-4)
    assert _close(result.poses["c"], _truth("a", "c"), metres=1e-3, radians=1e-4)


def _wrong_a_c_match(evidence: float) -> PairMatch:
    """A fabricated a-c match: a's landmarks 0..5 paired with the wrong ones of c."""
    shared = list(range(6))
    rolled = shared[2:] + shared[:2]
    pairs = [(SEES["a"].index(i), SEES["c"].index(j)) for i, j in zip(shared, rolled, strict=True)]
    bad_pose = compose(_truth("a", "c"), (6.0, -4.0, math.radians(35)))
    return _match("a", "c", pose=bad_pose, pairs=pairs, evidence=evidence)


def test_a_wrong_accepted_match_is_dropped_by_the_consistency_check() -> None:
    matches = {
        ("a", "b"): _match("a", "b", evidence=40.0),
        ("b", "c"): _match("b", "c", evidence=40.0),
        ("a", "c"): _wrong_a_c_match(evidence=20.0),
    }
    result = anchor_robots(["a", "b", "c"], matches, FEATURES)
    assert result.dropped == [("a", "c")]
    assert result.edges.get(("a", "c")) is not matches["a", "c"]
    assert result.components == [["a", "b", "c"]]
    assert _close(result.poses["c"], _truth("a", "c"), metres=1e-3, radians=1e-4)


def test_a_wrong_match_is_dropped_even_when_it_has_the_most_evidence() -> None:
    matches = {
        ("a", "b"): _match("a", "b", evidence=30.0),
        ("b", "c"): _match("b", "c", evidence=25.0),
        ("a", "c"): _wrong_a_c_match(evidence=60.0),
    }
    result = anchor_robots(["a", "b", "c"], matches, FEATURES)
    assert ("a", "c") in result.dropped
    assert result.components == [["a", "b", "c"]]
    assert _close(result.poses["b"], _truth("a", "b"), metres=0.05, radians=1e-3)
    assert _close(result.poses["c"], _truth("a", "c"), metres=0.05, radians=1e-3)


def test_previous_roots_stay_roots() -> None:
    matches = {("a", "b"): _match("a", "b"), ("b", "c"): _match("b", "c")}
    result = anchor_robots(["a", "b", "c"], matches, FEATURES, previous_roots=["b"])
    assert result.roots == ["b"]
    assert result.poses["b"] == (0.0, 0.0, 0.0)
    assert result.parent["b"] is None
    assert _close(result.poses["a"], _truth("b", "a"))
    assert _close(result.poses["c"], _truth("b", "c"))


def test_a_previous_root_of_a_missing_robot_is_ignored() -> None:
    matches = {("a", "b"): _match("a", "b")}
    result = anchor_robots(["a", "b"], matches, FEATURES, previous_roots=["gone"])
    assert result.roots == ["a"]


def test_refused_matches_do_not_join_robots_and_loners_get_their_own_component() -> None:
    matches = {
        ("a", "b"): _match("a", "b"),
        ("b", "c"): _match("b", "c", accepted=False),
        ("a", "d"): _match("a", "d", pairs=[(0, 0), (1, 1)], accepted=False),
    }
    result = anchor_robots(["d", "c", "b", "a"], matches, FEATURES)
    assert result.components == [["a", "b"], ["c"], ["d"]]
    assert result.roots == ["a", "c", "d"]
    assert result.poses["c"] == (0.0, 0.0, 0.0)
    assert result.poses["d"] == (0.0, 0.0, 0.0)
    assert result.component_of("d") == 2
    with pytest.raises(KeyError):
        result.component_of("nobody")


def test_the_previous_main_root_wins_a_tie_between_equal_components() -> None:
    result = anchor_robots(["a", "b", "c", "d"], {}, FEATURES, previous_roots=["c"])
    assert result.components[0] == ["c"]
    assert result.roots[0] == "c"


def test_edge_residuals_are_zero_under_the_true_poses_and_large_under_wrong_ones() -> None:
    edges = {("a", "b"): _match("a", "b")}
    truth = {"a": (0.0, 0.0, 0.0), "b": _truth("a", "b")}
    assert edge_residuals(truth, edges, FEATURES)[("a", "b")] == pytest.approx(0.0, abs=1e-9)
    wrong = {"a": (0.0, 0.0, 0.0), "b": compose(_truth("a", "b"), (3.0, 0.0, 0.0))}
    assert edge_residuals(wrong, edges, FEATURES)[("a", "b")] == pytest.approx(3.0)


def test_a_robot_joined_through_another_is_not_linked_to_a_robot_it_never_overlaps() -> None:
    matches = {("a", "b"): _match("a", "b"), ("b", "e"): _match("b", "e")}
    result = anchor_robots(["a", "b", "e"], matches, FEATURES)
    assert result.components == [["a", "b", "e"]]
    assert set(result.edges) == {("a", "b"), ("b", "e")}
    assert _close(result.poses["e"], _truth("a", "e"))


def _truth_match(u: RobotView, v: RobotView) -> PairMatch:
    """The match a perfect matcher would accept: the true landmarks, the oracle pose."""
    pairs = true_correspondences(u, v)
    pose = oracle_alignment(u, v)
    assert pose is not None
    ia = np.array([p[0] for p in pairs], dtype=np.int64)
    ib = np.array([p[1] for p in pairs], dtype=np.int64)
    alignment = Alignment(pose, ia, ib, np.ones(ia.size), np.zeros(ia.size), 0, 30.0)
    return PairMatch(u.robot_map.robot_id, v.robot_map.robot_id, None, "oracle", alignment)


@pytest.mark.parametrize("seed", [0, 3])
def test_two_robots_joined_through_a_third_that_overlap_are_confirmed_at_the_chained_pose(
    seed: int, three_views: Callable[..., list[RobotView]]
) -> None:
    a, b, c = three_views(seed)
    assert len(true_correspondences(a, c)) >= 12
    features = {v.robot_map.robot_id: map_features(v.robot_map) for v in (a, b, c)}
    matches = {("a", "b"): _truth_match(a, b), ("b", "c"): _truth_match(b, c)}
    result = anchor_robots(["a", "b", "c"], matches, features)
    assert result.dropped == []
    assert ("a", "c") in result.edges
    confirmed = result.edges["a", "c"]
    assert confirmed.best is not None
    truth = set(true_correspondences(a, c))
    pairs = set(zip(confirmed.best.a.tolist(), confirmed.best.b.tolist(), strict=True))
    assert len(pairs & truth) >= 0.8 * len(truth)
    assert len(pairs - truth) <= 2


def test_a_chained_pair_is_confirmed_only_with_min_evidence_chained(
    three_views: Callable[..., list[RobotView]],
) -> None:
    a, b, c = three_views(0)
    features = {v.robot_map.robot_id: map_features(v.robot_map) for v in (a, b, c)}
    matches = {("a", "b"): _truth_match(a, b), ("b", "c"): _truth_match(b, c)}
    confirmed = anchor_robots(["a", "b", "c"], matches, features).edges["a", "c"]
    assert confirmed.best is not None
    evidence = confirmed.best.evidence
    # just above the evidence the chained pose has: no confirmation
    config = MergeConfig()
    demanding = replace(
        config, anchoring=replace(config.anchoring, min_evidence_chained=evidence + 0.1)
    )
    result = anchor_robots(["a", "b", "c"], matches, features, config=demanding)
    assert ("a", "c") not in result.edges
    assert result.components == [["a", "b", "c"]]  # still placed through b
    just = replace(config, anchoring=replace(config.anchoring, min_evidence_chained=evidence - 0.1))
    assert ("a", "c") in anchor_robots(["a", "b", "c"], matches, features, config=just).edges
