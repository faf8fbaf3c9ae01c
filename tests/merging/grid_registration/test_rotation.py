"""Rotation hypotheses from Hough spectra: the true turn is among them; compass keeps zero."""

from __future__ import annotations

import math

import numpy as np

from merging.grid_registration import GridRegistrationConfig, prepare_grid
from merging.grid_registration.rotation import hough_spectrum, rotation_hypotheses
from schemas.geometry import angle_diff


def test_the_spectrum_peaks_at_the_direction_of_long_walls() -> None:
    t = np.linspace(0.0, 10.0, 400)
    wall = np.column_stack([t, np.full_like(t, 2.0)])  # along x: normal at 90 degrees
    spectrum = hough_spectrum(wall, 0.05, 180)
    assert abs(int(np.argmax(spectrum)) - 90) <= 1


def test_a_turned_room_gives_its_turn_among_the_hypotheses(room_grid) -> None:
    config = GridRegistrationConfig()
    turn = math.radians(37.0)
    a = prepare_grid(room_grid(0.0), config)
    b = prepare_grid(room_grid(turn), config)
    assert a is not None
    assert b is not None
    # B's map frame is A's turned by -turn: B's walls are A's turned by +turn, so B into A is -turn
    hyps = rotation_hypotheses(a.fine.walls, b.fine.walls, 0.05, config)
    errors = np.abs(np.asarray(angle_diff(hyps, -turn)))
    assert errors.min() <= 2 * config.rotation_step
    # the half-turn alternative is kept as a hypothesis of its own
    assert np.abs(np.asarray(angle_diff(hyps, -turn + math.pi))).min() <= 2 * config.rotation_step


def test_compass_maps_keep_only_rotations_near_zero(room_grid) -> None:
    config = GridRegistrationConfig()
    a = prepare_grid(room_grid(0.0), config)
    b = prepare_grid(room_grid(math.radians(90.0)), config)
    assert a is not None
    assert b is not None
    hyps = rotation_hypotheses(a.fine.walls, b.fine.walls, 0.05, config, compass=True)
    assert np.all(np.abs(hyps) <= config.compass_tolerance + 1e-9)
    assert np.abs(hyps).min() == 0.0
