"""Dedeoglu et al.'s (1999) detectors on hand-made walls: buffers, corridor, opening, dead end."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robots.detectors import (
    WallBuffer,
    detect_corridor,
    detect_end_of_corridor,
    detect_opening,
)
from robots.lines import LineSegment, angle_between_lines, fit_line


def _segment(x0: float, x1: float, y: float, n: int = 20) -> LineSegment:
    xs = np.linspace(x0, x1, n)
    return fit_line(np.column_stack([xs, np.full(n, y)]), heading_hint=0.0)


def test_wall_buffer_fits_when_full_and_when_the_range_jumps() -> None:
    buf = WallBuffer()
    made = []
    # left wall at y = 1 seen by a beam pointing +y (beam direction pi/2)
    for k in range(30):
        seg = buf.add((0.04 * k, 1.0), math.pi / 2, 1.0, 0.1 * k)
        if seg is not None:
            made.append(seg)
    assert len(made) == 1  # capacity 20
    assert angle_between_lines(made[0].direction, 0.0) == pytest.approx(0.0, abs=1e-6)
    # a jump in range ends the buffer: the 10 points so far become a segment
    seg = buf.add((1.3, 2.0), math.pi / 2, 2.0, 3.1)
    assert seg is not None
    assert seg.count == 10
    assert len(buf.recent(3.1)) == 2
    assert buf.recent(100.0) == []  # expired


def test_wall_buffer_ignores_poor_fits_and_oblique_walls() -> None:
    rng = np.random.default_rng(2)
    buf = WallBuffer()
    for k in range(19):
        buf.add((0.04 * k, 1.0 + rng.normal(0, 0.2)), math.pi / 2, 1.0, 0.0)
    assert buf.flush() is None  # rms far above 4 cm
    # a wall seen along the beams (beams parallel to the wall) fails the weak orthogonality
    for k in range(19):
        buf.add((0.04 * k, 1.0), 0.0, 1.0, 0.0)
    assert buf.flush() is None


def test_corridor_detector_reports_heading_width_and_centre() -> None:
    left, right = _segment(0.0, 2.0, 1.1), _segment(0.5, 2.5, -0.9)
    corridor = detect_corridor(left, right)
    assert corridor is not None
    assert corridor.heading == pytest.approx(0.0, abs=1e-6)
    assert corridor.width == pytest.approx(2.0)
    assert corridor.centre[1] == pytest.approx(0.1)


def test_corridor_detector_needs_long_overlapping_parallel_walls() -> None:
    assert detect_corridor(_segment(0.0, 0.3, 1.0), _segment(0.0, 2.0, -1.0)) is None
    assert detect_corridor(_segment(0.0, 2.0, 1.0), _segment(2.5, 4.5, -1.0)) is None
    tilted = fit_line(np.array([[0.0, -1.0], [2.0, -0.6]]))
    assert detect_corridor(_segment(0.0, 2.0, 1.0), tilted) is None


def test_opening_detector_finds_a_door_sized_gap() -> None:
    opening = detect_opening(_segment(0.0, 3.0, 1.0), _segment(3.9, 6.0, 1.0))
    assert opening is not None
    assert opening.width == pytest.approx(0.9)
    assert opening.centre == pytest.approx(np.array([3.45, 1.0]))


def test_opening_detector_needs_matching_collinear_walls() -> None:
    assert detect_opening(_segment(0.0, 3.0, 1.0), _segment(3.9, 6.0, 1.6)) is None
    oblique = fit_line(np.array([[3.9, 1.0], [6.0, 2.0]]))
    assert detect_opening(_segment(0.0, 3.0, 1.0), oblique) is None
    assert detect_opening(_segment(0.0, 3.0, 1.0), _segment(2.0, 6.0, 1.0)) is None  # no gap


def test_end_of_corridor_detector_wants_a_frontal_wall_across_the_corridor() -> None:
    across = np.array([[3.0, -0.5], [3.0, 0.0], [3.02, 0.5], [2.99, 0.2]])
    wall = detect_end_of_corridor(across, np.zeros(2), 0.0)
    assert wall is not None
    assert wall.distance == pytest.approx(3.0, abs=0.02)
    assert wall.orthogonality < math.radians(3)
    along = np.array([[1.0, 0.9], [2.0, 0.9], [3.0, 0.9], [4.0, 0.9]])  # a side wall
    assert detect_end_of_corridor(along, np.zeros(2), 0.0) is None
    bunched = np.array([[2.0, 0.01], [2.02, -0.01], [2.01, 0.0]])  # driving straight at it
    wall = detect_end_of_corridor(bunched, np.zeros(2), 0.0)
    assert wall is not None
    assert wall.distance == pytest.approx(2.01, abs=0.02)
    behind = np.array([[-1.0, 0.0], [-1.0, 0.5], [-1.0, -0.5]])
    assert detect_end_of_corridor(behind, np.zeros(2), 0.0) is None
