"""Planning on the region graph versus on the grid (Thrun and Bücken 1996, results)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merging.topology import PathPlanner, TopologyError, plan_path, segment_regions

# three rooms in a row, joined by 0.9 m doors; the middle one is a corridor-like hall
THREE_ROOMS = [
    (1.0, 1.0, 5.9, 5.0),
    (6.1, 1.0, 11.9, 5.0),
    (12.1, 1.0, 17.0, 5.0),
    (5.8, 2.55, 6.2, 3.45),
    (11.8, 1.05, 12.2, 1.95),  # the second door near the bottom wall
]


def test_a_path_through_two_doors_is_as_short_as_the_grid_optimum(make_grid) -> None:
    grid = make_grid(THREE_ROOMS, (18.0, 6.0))
    path = plan_path(grid, (2.0, 4.0), (16.0, 4.0), baseline=True)
    assert path.method == "topological"
    assert path.regions == [1, 2, 3]
    assert path.baseline is not None
    assert path.baseline.method == "grid"
    assert path.length >= path.baseline.length - 1e-9
    assert path.length <= 1.02 * path.baseline.length
    # the topological search settles a handful of nodes, the grid search thousands
    assert path.expansions <= 4
    assert path.baseline.expansions > 1000 * path.expansions
    # the path starts and ends at the requested points and passes both doors
    assert path.points[0] == pytest.approx([2.0, 4.0], abs=0.05)
    assert path.points[-1] == pytest.approx([16.0, 4.0], abs=0.05)
    xs = path.points[:, 0]
    assert xs.min() < 5.8
    assert xs.max() > 12.2


def test_the_path_stays_in_free_space(make_grid) -> None:
    grid = make_grid(THREE_ROOMS, (18.0, 6.0))
    seg = segment_regions(grid)
    path = plan_path(grid, (2.0, 2.0), (16.0, 4.5), segmentation=seg)
    # every straight piece between waypoints runs through cells the robot can occupy
    for a, b in zip(path.points[:-1], path.points[1:], strict=True):
        for t in np.linspace(0.0, 1.0, 50):
            r, c = np.rint(seg.frame.xy_to_cells([a + t * (b - a)])[0]).astype(int)
            assert seg.maps.cspace[r, c]
    segments = np.diff(path.points, axis=0)
    assert path.length >= float(np.hypot(segments[:, 0], segments[:, 1]).sum()) - 1e-6


def test_in_one_region_the_plan_is_the_grid_optimum(make_grid) -> None:
    grid = make_grid(THREE_ROOMS, (18.0, 6.0))
    path = plan_path(grid, (1.5, 1.5), (5.0, 4.5), baseline=True)
    assert path.regions == [1]
    assert path.baseline is not None
    assert path.length == pytest.approx(path.baseline.length)


def test_a_point_near_a_wall_moves_to_the_nearest_reachable_cell(make_grid) -> None:
    grid = make_grid(THREE_ROOMS, (18.0, 6.0))
    path = plan_path(grid, (1.05, 1.05), (3.0, 3.0))  # inside the robot radius of a corner
    assert math.hypot(*(path.points[0] - [1.05, 1.05])) < 0.35


def test_bad_points_are_refused_with_a_reason(make_grid) -> None:
    grid = make_grid(THREE_ROOMS, (18.0, 6.0))
    planner = PathPlanner(segment_regions(grid))
    with pytest.raises(TopologyError, match="outside the grid"):
        planner.topological_path((-5.0, 2.0), (3.0, 3.0))
    with pytest.raises(TopologyError, match="not in free space"):
        planner.topological_path((3.0, 3.0), (9.0, 5.7))  # 0.7 m into a solid wall
    with pytest.raises(TopologyError, match="finite"):
        planner.grid_path((math.nan, 2.0), (3.0, 3.0))


def test_disconnected_spaces_have_no_path(make_grid) -> None:
    grid = make_grid([(1.0, 1.0, 5.0, 5.0), (7.0, 1.0, 11.0, 5.0)], (12.0, 6.0))
    with pytest.raises(TopologyError, match="no path"):
        plan_path(grid, (2.0, 2.0), (9.0, 2.0))


def test_a_segmentation_of_another_grid_is_refused(make_grid) -> None:
    seg = segment_regions(make_grid(THREE_ROOMS, (18.0, 6.0)))
    with pytest.raises(TopologyError, match="segmentation is"):
        plan_path(make_grid(THREE_ROOMS, (12.0, 6.0)), (2.0, 2.0), (3.0, 3.0), segmentation=seg)


def test_crossing_costs_are_grid_distances_inside_each_region(make_grid) -> None:
    planner = PathPlanner(segment_regions(make_grid(THREE_ROOMS, (18.0, 6.0))))
    costs = planner.crossing_costs()
    middle = 2
    lines = planner.region_lines[middle]
    assert len(lines) == 2
    cost = costs[(middle, lines[0], lines[1])] * 0.05
    straight = float(np.hypot(*(planner.line_points[lines[0]] - planner.line_points[lines[1]])))
    assert cost >= straight * 0.05 - 0.1
    assert cost == pytest.approx(math.hypot(6.0, 1.5), abs=0.4)
