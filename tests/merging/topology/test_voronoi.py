"""Thrun and Bücken's (1996) Voronoi diagram, critical points and lines on hand-made spaces."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merging.topology.voronoi import (
    clearance_transform,
    critical_lines,
    critical_points,
    voronoi_diagram,
)


def _narrowing() -> np.ndarray:
    """Two 20-cell-wide halls joined by a 6-cell-wide, 4-cell-long passage at col 50."""
    free = np.zeros((40, 100), dtype=bool)
    free[10:30, 2:48] = True
    free[10:30, 52:98] = True
    free[17:23, 48:52] = True
    return free


def test_clearance_and_basis_points_of_a_corridor() -> None:
    free = np.zeros((11, 30), dtype=bool)
    free[3:8, :] = True  # rows 3..7; walls at rows 2 and 8
    clearance, basis = clearance_transform(free)
    assert clearance[5, 10] == pytest.approx(3.0)
    assert clearance[3, 10] == pytest.approx(1.0)
    assert clearance[2, 10] == 0.0
    assert tuple(basis[:, 3, 10]) == (2, 10)


def test_cells_outside_the_grid_count_as_obstacles() -> None:
    clearance, basis = clearance_transform(np.ones((5, 5), dtype=bool))
    assert clearance[0, 2] == pytest.approx(1.0)
    assert tuple(basis[:, 0, 2]) == (-1, 2)


def test_the_narrowest_point_is_the_one_critical_point() -> None:
    free = _narrowing()
    clearance, _ = clearance_transform(free)
    points = critical_points(voronoi_diagram(free), clearance, neighbourhood=10.0)
    assert len(points) == 1
    r, c = points[0]
    assert 17 <= r <= 22
    assert 48 <= c <= 51


def test_a_corridor_of_constant_width_has_no_critical_point() -> None:
    free = np.zeros((20, 100), dtype=bool)
    free[5:15, :] = True
    clearance, _ = clearance_transform(free)
    assert len(critical_points(voronoi_diagram(free), clearance, neighbourhood=10.0)) == 0


def test_the_critical_line_joins_two_opposite_basis_points_across_the_passage() -> None:
    free = _narrowing()
    clearance, basis = clearance_transform(free)
    points = critical_points(voronoi_diagram(free), clearance, neighbourhood=10.0)
    lines = critical_lines(points, clearance, basis, min_basis_angle=math.radians(150))
    assert len(lines) == 1
    line = lines[0]
    assert line.width == pytest.approx(6.0, abs=1.0)
    ends = line.ends
    # across the passage (along rows), on both sides of it
    assert abs(ends[0][1] - ends[1][1]) <= 2.0
    assert min(ends[:, 0]) <= 17
    assert max(ends[:, 0]) >= 22


def test_a_point_whose_basis_points_are_not_opposite_gives_no_line() -> None:
    free = _narrowing()
    clearance, basis = clearance_transform(free)
    # a corner of a hall: both walls are near, at a right angle
    corner = np.array([[12, 4]], dtype=np.intp)
    assert critical_lines(corner, clearance, basis, min_basis_angle=math.radians(110)) == []


def test_lines_wider_than_the_limit_are_dropped() -> None:
    free = _narrowing()
    clearance, basis = clearance_transform(free)
    points = critical_points(voronoi_diagram(free), clearance, neighbourhood=10.0)
    assert critical_lines(points, clearance, basis, min_basis_angle=2.0, max_width=4.0) == []
