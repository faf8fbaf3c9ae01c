"""combine_match: grids add evidence, carry pairs the landmarks refuse, and veto disagreement."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from merging import merge_maps
from merging.combine import combine_match, poses_agree
from merging.grid_registration import GridMatch, GridRefusal, GridRegistrationConfig
from merging.pairwise import PairMatch
from merging.verify import Alignment
from schemas import OccupancyGrid, RefusalCode, RobotMap
from schemas.geometry import compose, invert
from topomerge.bench.grid_pairs import floorplan_pairs, synthetic_world


def _grid_match(
    pose: tuple[float, float, float], accepted: bool = True, evidence: float = 30.0
) -> GridMatch:
    return GridMatch(
        accepted, pose, evidence, 2.0, None, 0.5, 0.9, 0.05, 80.0, None, "grids agree", (1.0, 1.0)
    )


def _landmark(
    pose: tuple[float, float, float], accepted: bool, evidence: float = 20.0
) -> PairMatch:
    idx = np.arange(5, dtype=np.int64)
    best = Alignment(pose, idx, idx, np.ones(5), np.full(5, 0.1), 2, evidence)
    refusal = None if accepted else RefusalCode.TOO_FEW_ANCHORS
    return PairMatch("a", "b", refusal, "landmarks", best, 3.0)


def _dummy_grid() -> OccupancyGrid:
    return OccupancyGrid.from_array(np.zeros((4, 4), dtype=np.int8), 0.05)


def test_agreeing_grid_evidence_is_added_to_an_accepted_landmark_match() -> None:
    config = GridRegistrationConfig()
    match, _ = combine_match(
        _landmark((1.0, 2.0, 0.1), True),
        _dummy_grid(),
        _dummy_grid(),
        config,
        grid_match=_grid_match((1.05, 2.0, 0.1)),
    )
    assert match.accepted
    assert match.best is not None
    assert math.isclose(match.best.evidence, 50.0)


def test_a_grid_accepted_at_a_distinct_transform_refuses_the_landmark_match() -> None:
    config = GridRegistrationConfig()
    match, _ = combine_match(
        _landmark((1.0, 2.0, 0.1), True),
        _dummy_grid(),
        _dummy_grid(),
        config,
        grid_match=_grid_match((9.0, 2.0, 0.1)),
    )
    assert match.refusal is RefusalCode.SOURCES_DISAGREE
    assert "disagree" in match.reason


def test_a_landmark_match_the_grid_path_s_wall_tests_contradict_is_refused() -> None:
    """A refused registration keeps an accepted landmark match only while the grid path's
    own tests at that transform do not put more walls in free space than true pairs do."""
    config = GridRegistrationConfig()
    accepted = _landmark((1.0, 2.0, 0.1), True)
    refused_grid = replace(
        _grid_match((9.0, 2.0, 0.1), accepted=False), refusal=GridRefusal.WEAK, reason="weak"
    )

    def combined(walls: tuple[float, float] | None) -> PairMatch:
        return combine_match(
            accepted,
            _dummy_grid(),
            _dummy_grid(),
            config,
            grid_match=refused_grid,
            landmark_walls=walls,
        )[0]

    enough = config.min_patches + 10.0
    contradicted = combined((config.max_free_share + 0.1, enough))
    assert contradicted.refusal is RefusalCode.GRID_CONTRADICTED
    assert "the grids contradict it" in contradicted.reason
    assert combined((config.max_free_share - 0.01, enough)).accepted
    # too few walls tested to say: the landmark decision stands
    assert combined((config.max_free_share + 0.1, config.min_patches - 1.0)).accepted
    assert combined(None).accepted


def test_the_grid_alone_carries_a_pair_the_landmarks_refused() -> None:
    config = GridRegistrationConfig()
    refused = PairMatch(
        "a", "b", RefusalCode.TOO_FEW_ANCHORS, "only 2 consistent anchor(s); 5 needed", None
    )
    match, _ = combine_match(
        refused, _dummy_grid(), _dummy_grid(), config, grid_match=_grid_match((3.0, -1.0, 0.5))
    )
    assert match.accepted
    assert match.pose == (3.0, -1.0, 0.5)
    assert match.best is not None
    assert match.best.count == 0


def test_a_refused_landmark_match_does_not_veto_an_accepted_grid_match() -> None:
    """Even at a distinct transform with more nats: the two evidences are not on one scale."""
    config = GridRegistrationConfig()
    refused = replace(
        _landmark((20.0, -5.0, 1.0), False, evidence=80.0),
        refusal=RefusalCode.ANCHORS_IN_ONE_CORRIDOR,
    )
    match, _ = combine_match(
        refused, _dummy_grid(), _dummy_grid(), config, grid_match=_grid_match((3.0, -1.0, 0.5))
    )
    assert match.accepted
    assert match.pose == (3.0, -1.0, 0.5)


def test_a_contradicted_registration_at_the_same_transform_adds_no_evidence() -> None:
    """The wall check comes before the agreement test: a registration that refused the
    landmark transform itself as contradicted refuses the pair."""
    config = GridRegistrationConfig()
    same = replace(
        _grid_match((1.05, 2.0, 0.1), accepted=False),
        refusal=GridRefusal.CONTRADICTED,
        reason="66% of the overlapping walls land in the other map's free space",
    )
    match, _ = combine_match(
        _landmark((1.0, 2.0, 0.1), True),
        _dummy_grid(),
        _dummy_grid(),
        config,
        grid_match=same,
        landmark_walls=(0.66, config.min_patches + 17.0),
    )
    assert match.refusal is RefusalCode.GRID_CONTRADICTED


def test_merge_maps_checks_the_landmark_transform_of_grid_only_robots_only(monkeypatch) -> None:
    """merge_maps passes the grid path's wall tests of an accepted landmark match to the
    combination when both robots are grid-only, and not otherwise."""
    import merging.merge

    rng = np.random.default_rng(3)
    pair = floorplan_pairs({"office": (synthetic_world(rng), None)}, 1, rng)[0]
    maps = pair.robot_maps()
    assert all(m.topology_source == "grid" for m in maps)
    truth = pair.truth
    assert truth is not None
    accepted = _landmark(truth, True)
    monkeypatch.setattr(merging.merge, "match_pair", lambda *args, **kwargs: accepted)
    real_prepared = merging.merge.match_prepared

    def refused_registration(*args, **kwargs):  # the search's facts, its decision refused
        found = real_prepared(*args, **kwargs)
        return replace(found, accepted=False, refusal=GridRefusal.WEAK, reason="weak")

    monkeypatch.setattr(merging.merge, "match_prepared", refused_registration)
    seen: list = []
    real_combine = merging.merge.combine_match

    def recorded(*args, **kwargs):
        seen.append(kwargs.get("landmark_walls"))
        return real_combine(*args, **kwargs)

    monkeypatch.setattr(merging.merge, "combine_match", recorded)
    merge_maps(maps)
    assert seen
    assert seen[-1] is not None
    free_share, patches = seen[-1]
    assert 0.0 <= free_share <= GridRegistrationConfig().max_free_share  # the true transform
    assert patches > 0.0
    # robots that sent their own graphs (here: the derived ones, declared as the robot's)
    own = [m.model_copy(update={"topology_source": "auto"}) for m in maps]
    seen.clear()
    merge_maps(own)
    assert seen
    assert seen[-1] is None


def test_without_two_grids_the_landmark_match_stands() -> None:
    refused = PairMatch("a", "b", RefusalCode.NO_LANDMARKS, "no landmarks to match yet", None)
    match, grid = combine_match(refused, None, _dummy_grid(), GridRegistrationConfig())
    assert match is refused
    assert grid is None


def test_poses_agree_compares_rotation_and_the_overlap_centre() -> None:
    config = GridRegistrationConfig()
    assert poses_agree((0.0, 0.0, 0.0), (0.3, 0.0, 0.01), (2.0, 2.0), config)
    assert not poses_agree((0.0, 0.0, 0.0), (0.0, 0.0, 0.5), (2.0, 2.0), config)


def test_grid_only_robots_are_merged_through_merge_maps_and_the_cache_keeps_the_registration() -> (
    None
):
    rng = np.random.default_rng(3)
    pair = floorplan_pairs({"office": (synthetic_world(rng), None)}, 1, rng)[0]
    maps = pair.robot_maps()
    cache: dict = {}
    result = merge_maps(maps, cache=cache)
    entry = cache[("a", "b")]
    assert entry.grid is not None
    robots = {r.robot_id: r for r in result.merged.robots}
    if entry.match.accepted:
        assert robots["a"].component == robots["b"].component
        pa, pb = result.poses["a"], result.poses["b"]
        est = compose(invert((pa.x, pa.y, pa.theta)), (pb.x, pb.y, pb.theta))
        assert pair.truth is not None
        assert abs(math.remainder(est[2] - pair.truth[2], 2 * math.pi)) < math.radians(3)
    again = merge_maps(maps, cache=cache)
    assert cache[("a", "b")].grid is entry.grid  # unchanged maps are not registered again
    assert again.matches[("a", "b")].accepted == entry.match.accepted


def test_when_both_refuse_a_grid_only_pair_reports_the_grid_path_s_code() -> None:
    config = GridRegistrationConfig()
    refused = PairMatch(
        "a", "b", RefusalCode.TOO_FEW_ANCHORS, "only 2 consistent anchor(s); 5 needed", None
    )
    weak = GridMatch(
        False, (0.0, 0.0, 0.0), 5.0, 2.0, None, 0.5, 0.9, 0.05, 80.0, GridRefusal.WEAK, "weak",
        (1.0, 1.0),
    )  # fmt: skip
    match, _ = combine_match(refused, _dummy_grid(), _dummy_grid(), config, grid_match=weak)
    assert match.refusal is RefusalCode.GRID_WEAK_EVIDENCE
    assert "grids: weak" in match.reason
    # a landmark refusal with something to say is kept
    ambiguous = replace(refused, refusal=RefusalCode.AMBIGUOUS)
    match, _ = combine_match(ambiguous, _dummy_grid(), _dummy_grid(), config, grid_match=weak)
    assert match.refusal is RefusalCode.AMBIGUOUS


def test_a_grid_refusal_without_a_pose_still_gives_its_code_and_reason() -> None:
    """A registration that found nothing to compare is still the informative refusal of a
    pair whose landmarks had little to say; an accepted landmark match stands."""
    config = GridRegistrationConfig()
    refused = PairMatch(
        "a", "b", RefusalCode.TOO_FEW_ANCHORS, "only 2 consistent anchor(s); 5 needed", None
    )
    nothing = GridMatch(
        False, None, -math.inf, -math.inf, None, 0.0, 0.0, 0.0, 0.0, GridRefusal.NO_OVERLAP,
        "the grids overlap nowhere enough to compare walls",
    )  # fmt: skip
    match, _ = combine_match(refused, _dummy_grid(), _dummy_grid(), config, grid_match=nothing)
    assert match.refusal is RefusalCode.GRID_NO_OVERLAP
    assert match.reason.endswith("; grids: the grids overlap nowhere enough to compare walls")
    accepted = _landmark((1.0, 2.0, 0.1), True)
    match, _ = combine_match(accepted, _dummy_grid(), _dummy_grid(), config, grid_match=nothing)
    assert match is accepted


def test_a_refused_pair_kept_from_the_cache_is_combined_with_its_grids_once() -> None:
    # two different buildings: refused; then both robots post a slightly different grid
    # (new seqs, nothing grown): the kept landmark refusal meets the new grids afresh
    rng = np.random.default_rng(5)
    first = floorplan_pairs({"one": (synthetic_world(rng), None)}, 1, rng)[0].robot_maps()[0]
    other = floorplan_pairs({"two": (synthetic_world(rng), None)}, 1, rng)[0].robot_maps()[1]
    maps = [first, other]
    cache: dict = {}
    refused = merge_maps(maps, cache=cache).matches[("a", "b")]
    assert not refused.accepted
    assert refused.reason.count("grids:") <= 1

    def touched(robot_map: RobotMap) -> RobotMap:
        old = robot_map.grid
        assert old is not None
        cells = old.to_array().copy()
        cells[0, 0] = 0 if cells[0, 0] != 0 else -1
        grid = OccupancyGrid.from_array(cells, old.resolution, old.origin)
        return robot_map.model_copy(update={"seq": robot_map.seq + 1, "grid": grid})

    for _ in range(2):
        maps = [touched(m) for m in maps]
        again = merge_maps(maps, cache=cache).matches[("a", "b")]
        assert not again.accepted
        assert again.reason.count("grids:") == refused.reason.count("grids:")


def test_a_changed_grid_is_checked_again_at_its_last_pose_until_it_grows(monkeypatch) -> None:
    import merging.merge

    rng = np.random.default_rng(3)
    pair = floorplan_pairs({"office": (synthetic_world(rng), None)}, 1, rng)[0]
    maps = pair.robot_maps()
    cache: dict = {}
    first = merge_maps(maps, cache=cache).matches[("a", "b")]
    entry = cache[("a", "b")]
    if not (entry.grid is not None and entry.grid.accepted):
        pytest.skip("this cut pair's grids were not accepted")
    assert entry.grid_known is not None
    searches, checks = [0], [0]
    search, check = merging.merge.match_prepared, merging.merge.reverify_prepared

    def counted_search(*args, **kwargs):
        searches[0] += 1
        return search(*args, **kwargs)

    def counted_check(*args, **kwargs):
        checks[0] += 1
        return check(*args, **kwargs)

    monkeypatch.setattr(merging.merge, "match_prepared", counted_search)
    monkeypatch.setattr(merging.merge, "reverify_prepared", counted_check)

    def changed(robot_map: RobotMap, fill: bool = False) -> RobotMap:
        old = robot_map.grid
        assert old is not None
        cells = old.to_array().copy()
        if fill:  # every unknown cell seen free: the known area more than a quarter larger
            cells[cells < 0] = 0
        else:  # one cell: the grid's key changes, its known area hardly
            cells[0, 0] = 0 if cells[0, 0] != 0 else -1
        grid = OccupancyGrid.from_array(cells, old.resolution, old.origin)
        return robot_map.model_copy(update={"seq": robot_map.seq + 1, "grid": grid})

    maps = [changed(maps[0]), maps[1]]
    again = merge_maps(maps, cache=cache).matches[("a", "b")]
    assert (searches[0], checks[0]) == (0, 1)  # checked at the last pose, not searched
    assert again.accepted == first.accepted
    assert cache[("a", "b")].grid_known == entry.grid_known  # since the last search
    grown = [changed(maps[0], fill=True), maps[1]]
    merge_maps(grown, cache=cache)
    assert searches[0] == 1  # grown by more than a quarter: searched again
