"""Shared builders for the merging tests: synthetic robot views with ground truth."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy import ndimage

from schemas import OccupancyGrid, Pose2D, RobotMap
from schemas.geometry import Pose, compose, invert, transform_points
from topomerge.bench.synthetic_buildings import (
    Building,
    RobotView,
    corridor_grid,
    cut_view,
    irregular_building,
)

ViewPair = tuple[Building, RobotView, RobotView]


def make_overlapping_views(seed: int, compass: bool, budget: int = 25) -> ViewPair:
    """Two robots of one irregular building, starting at neighbouring landmarks."""
    rng = np.random.default_rng(seed)
    building = irregular_building(rng)
    start = int(rng.integers(building.size))
    a = cut_view(building, "a", start, budget, rng, compass=compass)
    neighbour = min(building.graph.neighbors(start))
    b = cut_view(building, "b", neighbour, budget, rng, compass=compass)
    return building, a, b


def make_disjoint_views(
    seed: int, compass: bool, *, aliased: bool = False, budget: int = 20
) -> ViewPair:
    """Two robots that share no landmark: B starts far from A and may not enter A's part.

    ``aliased`` uses the regular corridor grid, where B's part looks like A's.
    """
    rng = np.random.default_rng(seed)
    building = corridor_grid(rng) if aliased else irregular_building(rng)
    a = cut_view(building, "a", int(rng.integers(building.size)), budget, rng, compass=compass)
    centre = building.xy[sorted(a.visited)].mean(axis=0)
    far = np.argsort(-np.linalg.norm(building.xy - centre, axis=1))
    start = next(int(i) for i in far if int(i) not in a.visited)
    b = cut_view(building, "b", start, budget, rng, compass=compass, forbidden=a.visited)
    return building, a, b


def make_three_views(seed: int, budget: int = 25) -> list[RobotView]:
    """Robots a, b, c starting at a landmark, its neighbour, and the neighbour's neighbour."""
    rng = np.random.default_rng(seed)
    building = irregular_building(rng)
    start = int(rng.integers(building.size))
    first = min(building.graph.neighbors(start))
    second = min(n for n in building.graph.neighbors(first) if n != start)
    return [
        cut_view(building, robot, at, budget, rng, compass=False)
        for robot, at in (("a", start), ("b", first), ("c", second))
    ]


def pose_error(estimate: Pose, reference: Pose, points: np.ndarray) -> tuple[float, float]:
    """Mean displacement (m) of ``points`` between two transforms, and |dtheta| (degrees)."""
    moved = transform_points(estimate, points) - transform_points(reference, points)
    turn = abs(math.remainder(estimate[2] - reference[2], 2 * math.pi))
    return float(np.linalg.norm(moved, axis=1).mean()), math.degrees(turn)


def true_relative_pose(a: RobotView, b: RobotView) -> Pose:
    """The true pose of B's frame in A's frame (from the simulator's frame poses)."""
    return compose(invert(a.frame_pose), b.frame_pose)


def grid_along_links(robot_map: RobotMap, resolution: float = 0.2) -> OccupancyGrid:
    """The occupancy grid a robot would have built along its own links, in its own frame:
    free within 1 m of a link, walls 1 to 1.4 m away, unknown beyond."""
    where = {n.id: np.array([n.x, n.y]) for n in robot_map.nodes}
    points = np.array(list(where.values()))
    lo = points.min(axis=0) - 3.0
    width, height = np.ceil((points.max(axis=0) + 3.0 - lo) / resolution).astype(int)
    centre = np.zeros((height, width), dtype=bool)
    for link in robot_map.links:
        a, b = where[link.source], where[link.target]
        steps = int(np.linalg.norm(b - a) / (0.5 * resolution)) + 2
        for f in np.linspace(0.0, 1.0, steps):
            col, row = ((a + f * (b - a)) - lo) / resolution
            centre[int(row), int(col)] = True
    distance = ndimage.distance_transform_edt(~centre) * resolution
    cells = np.full((height, width), -1, dtype=np.int8)
    cells[distance <= 1.4] = 100
    cells[distance <= 1.0] = 0
    return OccupancyGrid.from_array(cells, resolution, Pose2D(x=float(lo[0]), y=float(lo[1])))


@pytest.fixture(scope="session")
def grid_of() -> Callable[[RobotMap], OccupancyGrid]:
    """``grid_of(robot_map)``: a grid drawn along the map's own links (see grid_along_links)."""
    return grid_along_links


@pytest.fixture
def overlapping_views() -> Callable[..., ViewPair]:
    """Builder of two overlapping views: ``overlapping_views(seed, compass)``."""
    return make_overlapping_views


@pytest.fixture
def three_views() -> Callable[..., list[RobotView]]:
    """Builder of three chained odometry views a, b, c: ``three_views(seed)``."""
    return make_three_views


@pytest.fixture
def disjoint_views() -> Callable[..., ViewPair]:
    """Builder of two disjoint views: ``disjoint_views(seed, compass, aliased=False)``."""
    return make_disjoint_views


@pytest.fixture
def pose_error_of() -> Callable[[Pose, Pose, np.ndarray], tuple[float, float]]:
    """``pose_error_of(estimate, reference, points)`` -> (metres, degrees)."""
    return pose_error
