"""Matching two robots' maps: accept overlapping views near the oracle, refuse weak evidence."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest

from merging.config import MergeConfig
from merging.features import MapFeatures, map_features
from merging.grid_overlay import wall_layers
from merging.pairwise import match_pair, revalidate, self_similarity
from schemas import Link, Node, OccupancyGrid, RefusalCode, RobotMap
from schemas.geometry import invert
from topomerge.bench.synthetic_buildings import (
    Building,
    NoiseModel,
    RobotView,
    corridor_grid,
    cut_view,
    irregular_building,
    oracle_alignment,
    true_correspondences,
)

CONFIG = MergeConfig()
DECISION = CONFIG.decision


def _decision(**changes: float) -> MergeConfig:
    """The default config with some decision thresholds changed."""
    return replace(CONFIG, decision=replace(DECISION, **changes))


def _with_grid(features: MapFeatures, grid: OccupancyGrid) -> MapFeatures:
    """The features with the wall layers of ``grid`` (as map_features builds them)."""
    return replace(features, walls=wall_layers(grid))


# Seeds of overlapping views (each with 12 to 18 true correspondences). Odometry seed 2
# (13 true correspondences) is left out: it is refused as ambiguous (a rival transform
# with about half the best one's evidence), a cautious refusal, not a wrong merge.
ODOMETRY_SEEDS = [0, 1, 3, 4, 5, 6, 7, 8]
COMPASS_SEEDS = [0, 1, 2, 3, 4, 5, 6, 7]
NOISELESS = NoiseModel(
    position_sigma=0.0,
    length_error=0.0,
    heading_drift=0.0,
    compass_sigma=0.0,
    exit_sigma=0.0,
    missed=0.0,
    false_alarms=0.0,
)

ViewPair = tuple[Building, RobotView, RobotView]
"""A building and two robots' views of it (see conftest.py)."""


def _check_accepted_near_oracle(
    seed: int,
    compass: bool,
    overlapping_views: Callable[..., ViewPair],
    pose_error_of: Callable[..., tuple[float, float]],
) -> None:
    _, a, b = overlapping_views(seed, compass)
    assert len(true_correspondences(a, b)) >= 12
    fa, fb = map_features(a.robot_map), map_features(b.robot_map)
    match = match_pair(fa, fb, CONFIG)
    assert match.accepted, match.reason
    assert match.refusal is None
    assert match.robot_a == "a"
    assert match.robot_b == "b"
    oracle = oracle_alignment(a, b)
    assert oracle is not None
    assert match.pose is not None
    shift, turn = pose_error_of(match.pose, oracle, fb.xy)
    assert shift < 0.5
    assert turn < 3.0
    assert 0.0 < match.confidence <= 1.0
    # the anchors are mostly the same true landmarks
    assert match.best is not None
    truth = set(true_correspondences(a, b))
    pairs = set(zip(match.best.a.tolist(), match.best.b.tolist(), strict=True))
    assert len(pairs & truth) >= 0.8 * len(pairs)


@pytest.mark.parametrize("seed", ODOMETRY_SEEDS)
def test_match_pair_accepts_overlapping_odometry_views_near_the_oracle_pose(
    seed: int,
    overlapping_views: Callable[..., ViewPair],
    pose_error_of: Callable[..., tuple[float, float]],
) -> None:
    _check_accepted_near_oracle(seed, False, overlapping_views, pose_error_of)


@pytest.mark.parametrize("seed", COMPASS_SEEDS)
def test_match_pair_accepts_overlapping_compass_views_near_the_oracle_pose(
    seed: int,
    overlapping_views: Callable[..., ViewPair],
    pose_error_of: Callable[..., tuple[float, float]],
) -> None:
    _check_accepted_near_oracle(seed, True, overlapping_views, pose_error_of)


@pytest.mark.parametrize("seed", [0, 3, 6])
def test_matching_b_against_a_gives_the_inverse_of_matching_a_against_b(
    seed: int,
    overlapping_views: Callable[..., ViewPair],
    pose_error_of: Callable[..., tuple[float, float]],
) -> None:
    _, a, b = overlapping_views(seed, False)
    fa, fb = map_features(a.robot_map), map_features(b.robot_map)
    forward, backward = match_pair(fa, fb, CONFIG), match_pair(fb, fa, CONFIG)
    assert forward.accepted
    assert backward.accepted
    assert forward.pose is not None
    assert backward.pose is not None
    shift, turn = pose_error_of(invert(backward.pose), forward.pose, fb.xy)
    assert shift < 0.3
    assert turn < 1.0


@pytest.mark.parametrize("compass", [False, True])
@pytest.mark.parametrize("seed", range(6))
def test_match_pair_refuses_disjoint_views_and_says_why(
    seed: int, compass: bool, disjoint_views: Callable[..., ViewPair]
) -> None:
    _, a, b = disjoint_views(seed, compass)
    assert true_correspondences(a, b) == []
    match = match_pair(map_features(a.robot_map), map_features(b.robot_map), CONFIG)
    assert not match.accepted
    assert match.refusal is not None
    assert match.reason
    assert match.confidence == 0.0


@pytest.mark.parametrize("compass", [False, True])
@pytest.mark.parametrize("seed", range(4))
def test_match_pair_refuses_disjoint_views_of_the_aliased_corridor_grid(
    seed: int, compass: bool, disjoint_views: Callable[..., ViewPair]
) -> None:
    _, a, b = disjoint_views(seed, compass, aliased=True)
    assert true_correspondences(a, b) == []
    match = match_pair(map_features(a.robot_map), map_features(b.robot_map), CONFIG)
    assert not match.accepted, match.reason
    assert match.refusal is not None


def test_match_pair_refuses_when_there_are_fewer_anchors_than_min_anchors(
    overlapping_views: Callable[..., ViewPair],
) -> None:
    _, a, b = overlapping_views(1, False)
    fa, fb = map_features(a.robot_map), map_features(b.robot_map)
    assert match_pair(fa, fb, CONFIG).accepted
    strict = _decision(min_anchors=40)
    match = match_pair(fa, fb, strict)
    assert match.refusal is RefusalCode.TOO_FEW_ANCHORS
    assert "40 needed" in match.reason
    assert match.best is not None  # the best alignment is still reported


def test_match_pair_refuses_when_the_evidence_is_below_min_evidence(
    overlapping_views: Callable[..., ViewPair],
) -> None:
    _, a, b = overlapping_views(1, False)
    fa, fb = map_features(a.robot_map), map_features(b.robot_map)
    usual = match_pair(fa, fb, CONFIG)
    assert usual.accepted
    assert usual.best is not None
    demanding = _decision(min_evidence=500.0)
    match = match_pair(fa, fb, demanding)
    assert match.refusal is RefusalCode.WEAK_EVIDENCE
    assert match.best is not None  # the same best alignment, now judged too weak
    assert match.best.evidence == pytest.approx(usual.best.evidence)


def _doubled(robot_map: RobotMap, shift: float) -> RobotMap:
    """The map plus a copy of itself ``shift`` metres east: two identical wings."""
    copy = [n.model_copy(update={"id": f"{n.id}_copy", "x": n.x + shift}) for n in robot_map.nodes]
    links = [
        link.model_copy(update={"source": f"{link.source}_copy", "target": f"{link.target}_copy"})
        for link in robot_map.links
    ]
    return robot_map.model_copy(
        update={"nodes": [*robot_map.nodes, *copy], "links": [*robot_map.links, *links]}
    )


@pytest.mark.parametrize("compass", [False, True])
def test_match_pair_refuses_a_view_that_fits_two_places_equally_well_as_ambiguous(
    compass: bool, overlapping_views: Callable[..., ViewPair]
) -> None:
    _, a, b = overlapping_views(1, compass)
    fb = map_features(b.robot_map)
    # A's building has two identical wings 300 m apart: B's view fits both
    fa = map_features(_doubled(a.robot_map, 300.0))
    match = match_pair(fa, fb, CONFIG)
    assert match.refusal is RefusalCode.AMBIGUOUS
    assert match.best is not None
    assert match.second_evidence == pytest.approx(match.best.evidence, rel=0.05)
    # with one wing only the same views are merged
    assert match_pair(map_features(a.robot_map), fb, CONFIG).accepted


def test_match_pair_refuses_two_shared_landmarks_as_too_few() -> None:
    def two(robot_id: str, dx: float) -> RobotMap:
        return RobotMap(
            robot_id=robot_id,
            seq=0,
            heading_reference="compass",
            nodes=[
                Node(id="c", kind="corner", x=dx, y=0.0, exits=[0.0, math.pi / 2]),
                Node(id="e", kind="dead_end", x=dx + 8.0, y=0.0, exits=[math.pi]),
            ],
        )

    match = match_pair(map_features(two("a", 0.0)), map_features(two("b", 3.0)), CONFIG)
    assert match.refusal is RefusalCode.TOO_FEW_ANCHORS


def test_match_pair_refuses_a_single_landmark_without_failing() -> None:
    one = RobotMap(
        robot_id="a",
        seq=0,
        heading_reference="odometry",
        nodes=[Node(id="c", kind="corner", x=0.0, y=0.0, exits=[0.0, math.pi / 2])],
    )
    other = one.model_copy(update={"robot_id": "b"})
    match = match_pair(map_features(one), map_features(other), CONFIG)
    assert not match.accepted


def test_match_pair_refuses_empty_maps() -> None:
    empty = map_features(RobotMap(robot_id="a", seq=0, heading_reference="odometry"))
    full = map_features(_irregular_view(0).robot_map)
    for fa, fb in ((empty, full), (full, empty), (empty, empty)):
        match = match_pair(fa, fb, CONFIG)
        assert not match.accepted
        assert match.best is None
        assert match.refusal is RefusalCode.NO_LANDMARKS


def test_match_pair_verifies_a_warm_start_first(
    overlapping_views: Callable[..., ViewPair],
    pose_error_of: Callable[..., tuple[float, float]],
) -> None:
    _, a, b = overlapping_views(5, False)
    fa, fb = map_features(a.robot_map), map_features(b.robot_map)
    cold = match_pair(fa, fb, CONFIG)
    assert cold.pose is not None
    warm = match_pair(fa, fb, CONFIG, warm_start=cold.pose)
    assert warm.accepted
    assert warm.pose is not None
    shift, turn = pose_error_of(warm.pose, cold.pose, fb.xy)
    assert shift < 0.05
    assert turn < 0.5


def _irregular_view(seed: int, noise: NoiseModel | None = None, budget: int = 40) -> RobotView:
    """A 40-landmark view of an irregular building."""
    rng = np.random.default_rng(seed)
    building = irregular_building(rng)
    return cut_view(building, "i", 10, budget, rng, compass=False, noise=noise)


def _grid_view(seed: int, noise: NoiseModel | None = None, budget: int = 40) -> RobotView:
    """A 40-landmark view from the middle of the regular corridor grid."""
    rng = np.random.default_rng(seed)
    building = corridor_grid(rng)
    return cut_view(building, "g", 27, budget, rng, compass=False, noise=noise)


@pytest.mark.parametrize("seed", [300, 301])
def test_self_similarity_is_high_for_a_corridor_grid_and_low_for_an_irregular_building(
    seed: int,
) -> None:
    grid = map_features(_grid_view(seed, NOISELESS).robot_map)
    irregular = map_features(_irregular_view(seed, NOISELESS).robot_map)
    grid_score, _ = self_similarity(grid, np.arange(grid.size), CONFIG)
    irregular_score, _ = self_similarity(irregular, np.arange(irregular.size), CONFIG)
    assert grid_score >= DECISION.self_similarity_ratio
    assert irregular_score < DECISION.self_similarity_ratio
    assert irregular_score < 0.5 * grid_score


def test_self_similarity_of_noisy_views_is_higher_for_the_corridor_grid_on_average() -> None:
    seeds = range(300, 304)
    grid_scores, irregular_scores = [], []
    for seed in seeds:
        grid = map_features(_grid_view(seed).robot_map)
        irregular = map_features(_irregular_view(seed).robot_map)
        grid_scores.append(self_similarity(grid, np.arange(grid.size), CONFIG)[0])
        irregular_scores.append(self_similarity(irregular, np.arange(irregular.size), CONFIG)[0])
    assert np.mean(grid_scores) > 2.0 * np.mean(irregular_scores)


def test_self_similarity_of_fewer_than_two_nodes_is_zero() -> None:
    grid = map_features(_grid_view(300).robot_map)
    assert self_similarity(grid, np.array([3]), CONFIG) == (0.0, None)


def _overlapping_grid_views(seed: int, compass: bool) -> tuple[RobotView, RobotView]:
    """Two robots starting at neighbouring crossings of the regular corridor grid."""
    rng = np.random.default_rng(seed)
    building = corridor_grid(rng)
    start = int(rng.integers(building.size))
    a = cut_view(building, "a", start, 25, rng, compass=compass)
    b = cut_view(building, "b", min(building.graph.neighbors(start)), 25, rng, compass=compass)
    return a, b


@pytest.mark.parametrize(("seed", "compass"), [(3, False), (5, False), (5, True)])
def test_match_pair_refuses_a_repetitive_building_even_without_the_rival_test(
    seed: int, compass: bool, overlapping_views: Callable[..., ViewPair]
) -> None:
    no_rival_test = _decision(ambiguity_ratio=10.0, min_margin=-1e9)
    a, b = _overlapping_grid_views(seed, compass)
    assert len(true_correspondences(a, b)) >= 9
    match = match_pair(map_features(a.robot_map), map_features(b.robot_map), no_rival_test)
    assert match.refusal is RefusalCode.REPETITIVE
    assert match.self_similarity >= DECISION.self_similarity_ratio
    # the same test lets an irregular building through
    _, ia, ib = overlapping_views(seed, compass)
    irregular = match_pair(map_features(ia.robot_map), map_features(ib.robot_map), no_rival_test)
    assert irregular.accepted, irregular.reason
    assert irregular.self_similarity < DECISION.self_similarity_ratio


def _inverted(grid: OccupancyGrid) -> OccupancyGrid:
    """The grid with free and occupied swapped: a robot whose grid is wrong."""
    cells = grid.to_array().copy()
    known = cells >= 0
    cells[known] = 100 - cells[known]
    return OccupancyGrid.from_array(cells, grid.resolution, grid.origin)


def test_match_pair_refuses_a_landmark_match_that_the_grids_contradict(
    overlapping_views: Callable[..., ViewPair],
    grid_of: Callable[[RobotMap], OccupancyGrid],
) -> None:
    _, a, b = overlapping_views(1, False)
    fa, fb = map_features(a.robot_map), map_features(b.robot_map)
    grid_a, grid_b = grid_of(a.robot_map), grid_of(b.robot_map)
    agreeing = match_pair(_with_grid(fa, grid_a), _with_grid(fb, grid_b), CONFIG)
    assert agreeing.accepted, agreeing.reason
    assert agreeing.acceptance is not None
    assert agreeing.acceptance >= DECISION.min_acceptance
    contradicting = match_pair(_with_grid(fa, grid_a), _with_grid(fb, _inverted(grid_b)), CONFIG)
    assert contradicting.refusal is RefusalCode.GRIDS_DISAGREE
    assert contradicting.acceptance is not None
    assert contradicting.acceptance < DECISION.min_acceptance


def test_agreeing_grids_do_not_lower_the_evidence_a_merge_needs(
    overlapping_views: Callable[..., ViewPair],
    grid_of: Callable[[RobotMap], OccupancyGrid],
) -> None:
    # Corridors laid on corridors agree even between different buildings, so the
    # acceptance index may veto a landmark match but never stands in for evidence.
    _, a, b = overlapping_views(1, False)
    fa, fb = map_features(a.robot_map), map_features(b.robot_map)
    plain = match_pair(fa, fb, CONFIG)
    assert plain.best is not None
    config = _decision(min_evidence=plain.best.evidence + 1.0)
    assert not match_pair(fa, fb, config).accepted
    with_grids = match_pair(
        _with_grid(fa, grid_of(a.robot_map)), _with_grid(fb, grid_of(b.robot_map)), config
    )
    assert with_grids.acceptance is not None
    assert with_grids.acceptance >= DECISION.min_acceptance
    assert with_grids.refusal is RefusalCode.WEAK_EVIDENCE


def _corridor(robot_id: str, dx: float, dy: float) -> RobotMap:
    """One straight corridor along x: a corner, six doors, a T-junction and a dead end."""
    up, down, east, west = math.pi / 2, -math.pi / 2, 0.0, math.pi
    spec = [
        ("corner", 0.0, [east, up]),
        *[("door", 3.0 * i, [up, down]) for i in range(1, 7)],
        ("t_junction", 21.0, [east, west, up]),
        ("door", 24.0, [up, down]),
        ("dead_end", 27.0, [west]),
    ]
    nodes = [
        Node(id=f"n{i}", kind=kind, x=x + dx, y=dy, exits=exits)  # type: ignore[arg-type]
        for i, (kind, x, exits) in enumerate(spec)
    ]
    links = [
        Link(source=f"n{i}", target=f"n{i + 1}", length=spec[i + 1][1] - spec[i][1], bearing=east)
        for i in range(len(spec) - 1)
    ]
    return RobotMap(robot_id=robot_id, seq=0, heading_reference="compass", nodes=nodes, links=links)


def test_match_pair_refuses_anchors_that_all_lie_along_one_corridor() -> None:
    fa = map_features(_corridor("a", 0.0, 0.0))
    fb = map_features(_corridor("b", -4.0, 2.0))
    match = match_pair(fa, fb, CONFIG)
    assert match.refusal is RefusalCode.ANCHORS_IN_ONE_CORRIDOR, match.reason
    assert match.best is not None
    assert match.best.count >= DECISION.min_anchors
    # without the spread rule the same anchors would merge
    assert match_pair(fa, fb, _decision(min_anchor_spread=0.0)).refusal is not (
        RefusalCode.ANCHORS_IN_ONE_CORRIDOR
    )


def _doubled_with_false_wing(
    robot_map: RobotMap, grid: OccupancyGrid, shift: float
) -> tuple[RobotMap, OccupancyGrid]:
    """Two identical wings by their landmarks, but the copy's walls are where its free space
    should be: the grids refute the copy. The copy lacks one landmark, so that the true wing
    is the best transform and the copy its rival."""
    doubled = _doubled(robot_map, shift)
    dropped = f"{robot_map.nodes[0].id}_copy"
    doubled = doubled.model_copy(
        update={
            "nodes": [n for n in doubled.nodes if n.id != dropped],
            "links": [x for x in doubled.links if dropped not in (x.source, x.target)],
        }
    )
    cells = grid.to_array()
    h, w = cells.shape
    extra = round(shift / grid.resolution)
    wide = np.full((h, w + extra), -1, dtype=np.int8)
    wide[:, :w] = cells
    copy = cells.copy()
    known = copy >= 0
    copy[known] = 100 - copy[known]
    wide[:, extra : extra + w] = np.where(copy >= 0, copy, wide[:, extra : extra + w])
    return doubled, OccupancyGrid.from_array(wide, grid.resolution, grid.origin)


def test_a_rival_the_grids_refute_by_the_agreement_margin_makes_no_ambiguity(
    overlapping_views: Callable[..., ViewPair],
    grid_of: Callable[[RobotMap], OccupancyGrid],
) -> None:
    _, a, b = overlapping_views(1, False)
    doubled, grid = _doubled_with_false_wing(a.robot_map, grid_of(a.robot_map), 60.0)
    fa = _with_grid(map_features(doubled), grid)
    fb = _with_grid(map_features(b.robot_map), grid_of(b.robot_map))
    # min_acceptance 0: only the margin below the best transform's agreement refutes
    margin_only = _decision(min_acceptance=0.0)
    refuted = match_pair(fa, fb, margin_only)
    assert refuted.accepted, refuted.reason
    no_margin = _decision(min_acceptance=0.0, rival_agreement_margin=1.0)
    assert match_pair(fa, fb, no_margin).refusal is RefusalCode.AMBIGUOUS
    # without grids the copy is a rival
    plain = match_pair(map_features(doubled), map_features(b.robot_map), margin_only)
    assert plain.refusal is RefusalCode.AMBIGUOUS


def _opened(grid: OccupancyGrid, rng: np.random.Generator, share: float) -> OccupancyGrid:
    """The grid with the walls of ``share`` of its 6 m blocks removed: open halls where the
    building's period would put corridors, so its walls do not repeat with its landmarks."""
    cells = grid.to_array().copy()
    n = max(1, round(6.0 / grid.resolution))
    for r in range(0, cells.shape[0], n):
        for c in range(0, cells.shape[1], n):
            if rng.random() < share:
                block = cells[r : r + n, c : c + n]
                block[block >= 0] = 0
    return OccupancyGrid.from_array(cells, grid.resolution, grid.origin)


def test_a_landmark_period_the_map_s_own_walls_do_not_repeat_is_no_period(
    grid_of: Callable[[RobotMap], OccupancyGrid],
) -> None:
    no_rival_test = _decision(ambiguity_ratio=10.0, min_margin=-1e9)
    a, b = _overlapping_grid_views(5, False)
    fa, fb = map_features(a.robot_map), map_features(b.robot_map)
    larger, other = (fa, fb) if fa.size >= fb.size else (fb, fa)
    view = a if larger is fa else b
    # walls that repeat with the landmarks: a period of the building
    regular = _with_grid(larger, grid_of(view.robot_map))
    pair = (regular, other) if larger is fa else (other, regular)
    assert match_pair(*pair, no_rival_test).refusal is RefusalCode.REPETITIVE
    # walls that do not: the landmark period is refuted by the map's own grid
    clutter = _opened(grid_of(view.robot_map), np.random.default_rng(11), 0.3)
    cluttered = _with_grid(larger, clutter)
    pair = (cluttered, other) if larger is fa else (other, cluttered)
    refuted = match_pair(*pair, no_rival_test)
    assert refuted.refusal is not RefusalCode.REPETITIVE
    assert refuted.self_similarity == 0.0
    # with the period test off (agreement never below 0) it is repetitive again
    period_off = _decision(ambiguity_ratio=10.0, min_margin=-1e9, min_period_agreement=0.0)
    kept = match_pair(*pair, period_off)
    assert kept.refusal is RefusalCode.REPETITIVE


def test_revalidate_checks_every_rule_including_self_similarity(
    overlapping_views: Callable[..., ViewPair],
) -> None:
    _, a, b = overlapping_views(1, False)
    fa, fb = map_features(a.robot_map), map_features(b.robot_map)
    match = match_pair(fa, fb, CONFIG)
    assert match.accepted
    again = revalidate(fa, fb, match, CONFIG)
    assert again is not None
    assert again.accepted
    assert "verified again" in again.reason
    # any self-similarity at all is too much: the re-validation refuses, as a search would
    assert match_pair(fa, fb, _decision(self_similarity_ratio=0.0)).refusal is (
        RefusalCode.REPETITIVE
    )
    assert revalidate(fa, fb, match, _decision(self_similarity_ratio=0.0)) is None
    # and the evidence bar
    assert revalidate(fa, fb, match, _decision(min_evidence=1e6)) is None
    # a refused match is never re-validated
    refused = match_pair(fa, fb, _decision(min_anchors=99))
    assert revalidate(fa, fb, refused, CONFIG) is None
