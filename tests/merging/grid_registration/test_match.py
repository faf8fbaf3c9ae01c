"""match_grids: poses recovered, disjoint and periodic pairs refused, large grids stay 2-D."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merging.grid_registration import (
    GridRefusal,
    GridRegistrationConfig,
    match_grids,
    match_prepared,
    prepare_grid,
    walls_at,
)
from merging.grid_registration.evidence import uniqueness
from merging.grid_registration.translation import shift_counts
from schemas import OccupancyGrid, Pose2D
from schemas.geometry import invert, transform_points
from topomerge.bench.grid_pairs import seen_world, synthetic_world


def test_a_turned_and_shifted_room_is_registered_to_sub_cell_accuracy(
    room_grid, pose_error
) -> None:
    turn = math.radians(-58.0)
    a = room_grid(0.0)
    b = room_grid(turn, shift=(1.3, -0.7))
    match = match_grids(a, b, GridRegistrationConfig())
    assert match.pose is not None
    # room point p: A at (p - c) + k_a, B at R(p - c) + k_b, so B into A is R^T, k_a - R^T k_b
    c = np.array([4.0, 3.5])
    k_a = c + np.array([4.0, 4.5]) - 8.0
    k_b = k_a + np.array([1.3, -0.7])
    back = np.array([[math.cos(turn), math.sin(turn)], [-math.sin(turn), math.cos(turn)]])
    shift = k_a - back @ k_b
    truth = (float(shift[0]), float(shift[1]), -turn)
    t_err, r_err = pose_error(match.pose, truth, (4.0, 2.0))
    assert t_err < 0.1
    assert r_err < 0.5


@pytest.mark.parametrize("seed", [3, 4])
def test_two_cuts_of_one_floor_merge_near_the_truth(cut_pair, pose_error, seed: int) -> None:
    pair = cut_pair(seed)
    match = match_grids(pair.grid_a, pair.grid_b, GridRegistrationConfig())
    assert match.accepted, match.reason
    assert match.pose is not None
    assert pair.truth is not None
    assert pair.centre_b is not None
    t_err, r_err = pose_error(match.pose, pair.truth, pair.centre_b)
    assert t_err < 0.3
    assert r_err < 1.5
    assert match.evidence > match.rival_evidence + GridRegistrationConfig().min_margin


def test_cuts_of_two_different_buildings_are_refused(cut_pair) -> None:
    first, second = cut_pair(3), cut_pair(8)
    match = match_grids(first.grid_a, second.grid_b, GridRegistrationConfig())
    assert not match.accepted
    assert match.refusal is not None


def test_a_periodic_corridor_is_refused_as_ambiguous(corridor_world) -> None:
    world = seen_world(corridor_world())
    a = OccupancyGrid.from_array(world[:, :1000], 0.05)
    # B sees rooms 4-7 only, from its own origin: shifting it by a room or two fits as well
    b_cells = world[:, 360:680]
    b = OccupancyGrid.from_array(b_cells, 0.05, Pose2D(x=0.0, y=0.0))
    match = match_grids(a, b, GridRegistrationConfig())
    assert not match.accepted
    assert match.refusal is GridRefusal.AMBIGUOUS, match.reason


def test_compass_maps_are_matched_at_small_rotations_only(room_grid) -> None:
    a = room_grid(0.0)
    b = room_grid(math.radians(90.0))
    config = GridRegistrationConfig()
    match = match_grids(a, b, config, compass=True)
    # the right rotation (a quarter turn) is outside the compass window: the best pose
    # searched is near zero, and it is refused
    assert match.pose is not None
    assert abs(match.pose[2]) <= config.compass_tolerance + 0.05
    assert not match.accepted
    # without the compass the quarter turn is found
    free = match_grids(a, b, config)
    assert free.pose is not None
    assert abs(abs(free.pose[2]) - math.pi / 2) < math.radians(3.0)


def test_a_large_mostly_unknown_grid_is_cropped_and_searched_in_two_dimensions(room_grid) -> None:
    small = room_grid(0.0).to_array()
    big = np.full((1600, 1600), -1, dtype=np.int8)
    big[600 : 600 + small.shape[0], 700 : 700 + small.shape[1]] = small
    grid = OccupancyGrid.from_array(big, 0.05, Pose2D(x=-10.0, y=-10.0))
    config = GridRegistrationConfig()
    prepared = prepare_grid(grid, config)
    assert prepared is not None
    assert max(prepared.fine.shape) <= small.shape[0]  # cropped to the known cells
    other = prepare_grid(room_grid(math.radians(20.0)), config)
    assert other is not None
    counts = shift_counts(prepared.coarse, other.coarse, np.array([0.0, 0.3]))
    assert all(c.agree.ndim == 2 for c in counts)
    match = match_grids(grid, room_grid(math.radians(20.0)), config)
    assert match.pose is not None


def test_a_grid_without_walls_is_no_overlap() -> None:
    empty = OccupancyGrid.from_array(np.zeros((50, 50), dtype=np.int8), 0.05)
    other = OccupancyGrid.from_array(seen_world(synthetic_world(np.random.default_rng(1))), 0.05)
    match = match_grids(empty, other)
    assert not match.accepted
    assert match.refusal is GridRefusal.NO_OVERLAP


def test_an_accepted_match_is_checked_again_at_its_pose_and_a_distant_pose_fails(
    cut_pair,
) -> None:
    from dataclasses import replace

    from merging.grid_registration import match_prepared, reverify_prepared

    pair = cut_pair(3)
    config = GridRegistrationConfig()
    pa, pb = prepare_grid(pair.grid_a, config), prepare_grid(pair.grid_b, config)
    assert pa is not None
    assert pb is not None
    full = match_prepared(pa, pb, config)
    assert full.accepted, full.reason
    assert full.pose is not None
    again = reverify_prepared(pa, pb, full, config)
    assert again is not None
    assert again.accepted
    assert again.pose is not None
    # the overlap centre placed by both poses (a pose's translation is at B's origin)
    assert full.centre is not None
    centre_b = transform_points(invert(full.pose), np.array([full.centre]))
    moved = transform_points(again.pose, centre_b) - np.array([full.centre])
    assert float(np.hypot(*moved[0])) < 0.1
    assert abs(again.pose[2] - full.pose[2]) < math.radians(1.0)
    assert abs(again.evidence - full.evidence) < 1.0
    assert again.rival_evidence == full.rival_evidence  # the last search's rival
    assert "checked again" in again.reason
    # a pose far from any agreement fails a rule: the caller searches again
    far = replace(full, pose=(full.pose[0] + 4.0, full.pose[1] - 3.0, full.pose[2] + 0.4))
    assert reverify_prepared(pa, pb, far, config) is None
    refused = replace(full, accepted=False, refusal=GridRefusal.WEAK)
    assert reverify_prepared(pa, pb, refused, config) is None


def test_walls_at_counts_the_grid_path_s_wall_tests_of_any_transform(room_grid) -> None:
    """At the right transform no wall lands in free space; shifted by a metre many do."""
    config = GridRegistrationConfig()
    a = prepare_grid(room_grid(0.0), config)
    b = prepare_grid(room_grid(0.0), config)
    assert a is not None
    assert b is not None
    background = match_prepared(a, b, config).background
    assert background is not None
    right_free, right_patches = walls_at(a, b, (0.0, 0.0, 0.0), background, config)
    off_free, _ = walls_at(a, b, (1.0, 0.0, 0.0), background, config)
    assert right_free < 0.02
    assert right_patches > 5.0
    assert off_free > 0.1


def test_the_search_decides_with_the_uniqueness_of_its_lead(room_grid, monkeypatch) -> None:
    """The contested rule's relief reads the lead's uniqueness from the search's tail."""
    import merging.grid_registration.match as match_module

    seen: list[float] = []
    real = match_module.grid_decision

    def recorded(*args, **kwargs):
        seen.append(kwargs["uniqueness"])
        return real(*args, **kwargs)

    monkeypatch.setattr(match_module, "grid_decision", recorded)
    found = match_grids(room_grid(0.0), room_grid(0.3, (0.5, -0.4)), GridRegistrationConfig())
    assert seen
    assert found.tail is not None
    assert seen[-1] == uniqueness(found.evidence - found.rival_evidence, found.tail)
