"""Translation search: wall tests of many transforms, the unwrapped correlation, refinement."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from merging.grid_registration import GridRegistrationConfig, prepare_grid
from merging.grid_registration.evidence import background, log_likelihood_ratio
from merging.grid_registration.translation import (
    _unwrapped,
    counts_at,
    counts_many,
    map_pose,
    refine,
    shift_counts,
)
from schemas.geometry import Pose


def _poses(rng: np.random.Generator, n: int) -> list[Pose]:
    turns = rng.uniform(-math.pi, math.pi, n)
    shifts = rng.uniform(-3.0, 3.0, (n, 2))
    out: list[Pose] = [
        (float(x), float(y), float(t)) for (x, y), t in zip(shifts, turns, strict=True)
    ]
    return [*out, (0.0, 0.0, 0.0), (1.0, -0.5, 0.0), (0.2, 0.1, math.pi / 2)]


def test_wall_tests_of_many_transforms_are_those_of_each_one(room_grid) -> None:
    config = GridRegistrationConfig()
    a = prepare_grid(room_grid(0.0), config)
    b = prepare_grid(room_grid(math.radians(35.0), shift=(0.6, -0.4)), config)
    assert a is not None
    assert b is not None
    poses = _poses(np.random.default_rng(5), 60)
    for la, lb in ((a.coarse, b.coarse), (a.fine, b.fine)):
        agree, free, tested = counts_many(la, lb, poses)
        for k, pose in enumerate(poses):
            assert counts_at(la, lb, pose)[:3] == (agree[k], free[k], tested[k])
        assert (tested > 0).sum() > 10  # the poses do overlap the room


def test_evidence_of_many_transforms_is_that_of_each_one(room_grid) -> None:
    base = GridRegistrationConfig()
    a = prepare_grid(room_grid(0.0), base)
    b = prepare_grid(room_grid(math.radians(-20.0)), base)
    assert a is not None
    assert b is not None
    poses = _poses(np.random.default_rng(6), 40)
    agree, free, tested = counts_many(a.coarse, b.coarse, poses)
    for config in (base, replace(base, h1_concentration=20.0)):
        bg = background(shift_counts(a.coarse, b.coarse, np.array([0.0, 0.35])), config)
        assert bg is not None
        many = log_likelihood_ratio(agree, free, tested, a.coarse.resolution, bg, config)
        for k in range(len(poses)):
            one = log_likelihood_ratio(
                agree[k], free[k], tested[k], a.coarse.resolution, bg, config
            )
            assert float(one) == float(many[k])


def test_no_transforms_give_no_wall_tests(room_grid) -> None:
    config = GridRegistrationConfig()
    a = prepare_grid(room_grid(0.0), config)
    assert a is not None
    assert all(v.shape == (0,) for v in counts_many(a.coarse, a.coarse, []))


def test_the_unwrapped_correlation_is_the_rolled_one_clipped_at_zero() -> None:
    rng = np.random.default_rng(7)
    for h, w, pad, ha, wa in ((216, 225, 127, 84, 75), (50, 40, 3, 47, 30)):
        full = rng.normal(size=(h, w)).astype(np.float32)
        rolled = np.roll(full, (pad, pad), axis=(0, 1))[: ha + pad, : wa + pad]
        expected = np.maximum(rolled, 0.0).astype(np.float32)
        got = _unwrapped(full, pad, ha, wa)
        assert got.dtype == np.float32
        assert np.array_equal(got.view(np.int32), expected.view(np.int32))  # bit for bit


@pytest.mark.parametrize("shift", [(0.0, 0.0), (-1.2, 0.8), (1.0, -1.4)])
def test_the_best_shift_undoes_a_shift_of_the_room_either_way(
    room_grid, shift: tuple[float, float]
) -> None:
    config = GridRegistrationConfig()
    a = prepare_grid(room_grid(0.0), config)
    b = prepare_grid(room_grid(0.0, shift=shift), config)
    assert a is not None
    assert b is not None
    (counts,) = shift_counts(a.coarse, b.coarse, np.array([0.0]))
    row, col = np.unravel_index(int(np.argmax(counts.agree)), counts.agree.shape)
    local = (*counts.translation(np.array([row]), np.array([col]))[0], 0.0)
    pose = map_pose(a.coarse, b.coarse, (float(local[0]), float(local[1]), 0.0))
    # B's map frame shows the room ``shift`` further along: B into A moves it back
    assert math.hypot(pose[0] + shift[0], pose[1] + shift[1]) <= a.coarse.resolution


def test_refinement_recovers_a_small_shift_of_a_room(room_grid) -> None:
    config = GridRegistrationConfig()
    a = prepare_grid(room_grid(0.0), config)
    b = prepare_grid(room_grid(0.0, shift=(0.12, -0.08)), config)
    assert a is not None
    assert b is not None
    pose = refine(a.fine, b.fine, (0.0, 0.0, 0.0), 0.5, config)
    assert math.hypot(pose[0] + 0.12, pose[1] - 0.08) < 0.03
    assert abs(pose[2]) < math.radians(0.5)
