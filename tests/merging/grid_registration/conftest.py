"""Self-made grids for the grid registration tests: rooms, corridors, cuts with ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from schemas import OccupancyGrid, Pose2D
from schemas.geometry import Pose, rotation_matrix
from topomerge.bench.grid_pairs import GridPair, floorplan_pairs, synthetic_world

RES = 0.05
ROOM_CENTRE = (4.0, 3.5)
ROOM_OFFSET = (4.0, 4.5)


def _room_grid(theta: float = 0.0, shift: tuple[float, float] = (0.0, 0.0)) -> OccupancyGrid:
    """An L-shaped room with a pillar and a short wall, turned by ``theta`` about its centre.

    Room point ``p`` lands at ``R(theta) (p - ROOM_CENTRE) + ROOM_CENTRE + ROOM_OFFSET +
    shift - 8`` in the grid's map frame (the grid's origin is at (-8, -8)).

    Walls are rasterised from points along segments (metres) so that any rotation is exact
    up to the cell size; inside the outline is free, outside unknown.
    """
    outline = [(0.0, 0.0), (8.0, 0.0), (8.0, 3.0), (3.5, 3.0), (3.5, 7.0), (0.0, 7.0)]
    extras = [((5.0, 1.0), (5.0, 2.2)), ((1.0, 5.0), (2.4, 5.0)), ((0.8, 1.0), (1.4, 1.0))]
    segments = list(zip(outline, outline[1:] + outline[:1], strict=True)) + extras
    side = 320
    cells = np.full((side, side), -1, dtype=np.int8)
    rot = rotation_matrix(theta)
    centre = np.asarray(ROOM_CENTRE)
    offset = centre + np.asarray(ROOM_OFFSET) + np.asarray(shift)
    # free: the outline's interior (two rectangles), sampled densely and turned
    xs, ys = np.meshgrid(np.arange(0.05, 8.0, 0.02), np.arange(0.05, 7.0, 0.02))
    pts = np.column_stack([xs.ravel(), ys.ravel()])
    inside = (pts[:, 1] < 3.0) | (pts[:, 0] < 3.5)
    free = (pts[inside] - centre) @ rot.T + offset
    cells[(free[:, 1] / RES).astype(int), (free[:, 0] / RES).astype(int)] = 0
    for (x0, y0), (x1, y1) in segments:
        n = int(math.hypot(x1 - x0, y1 - y0) / 0.01) + 1
        t = np.linspace(0.0, 1.0, n)
        seg = (np.column_stack([x0 + t * (x1 - x0), y0 + t * (y1 - y0)]) - centre) @ rot.T + offset
        cells[(seg[:, 1] / RES).astype(int), (seg[:, 0] / RES).astype(int)] = 100
    return OccupancyGrid.from_array(cells, RES, Pose2D(x=-8.0, y=-8.0))


def _cut_pair(seed: int) -> GridPair:
    """Two overlapping, turned, noisy cuts of a self-made office floor, with the truth."""
    rng = np.random.default_rng(seed)
    world = synthetic_world(rng)
    return floorplan_pairs({"office": (world, None)}, 1, rng)[0]


def _corridor_world(rooms: int = 14, period: int = 80) -> np.ndarray:
    """A long corridor with identical rooms on one side, ``period`` cells apart (0 free)."""
    h, w = 200, rooms * period + 80
    cells = np.full((h, w), 100, dtype=np.int8)
    cells[40:70, 40 : w - 40] = 0  # the corridor
    for k in range(rooms):
        x = 40 + k * period
        cells[70:150, x + 3 : x + period] = 0  # a room
        cells[68:72, x + 30 : x + 50] = 0  # its door
    return cells


def _pose_error(est: Pose, truth: Pose, centre: tuple[float, float]) -> tuple[float, float]:
    """Translation error at ``centre`` (m) and rotation error (degrees)."""
    c = np.asarray(centre)
    pe = rotation_matrix(est[2]) @ c + np.asarray(est[:2])
    pt = rotation_matrix(truth[2]) @ c + np.asarray(truth[:2])
    return float(np.hypot(*(pe - pt))), abs(
        math.degrees(math.remainder(est[2] - truth[2], 2 * math.pi))
    )


@pytest.fixture
def room_grid() -> object:
    """:func:`_room_grid`."""
    return _room_grid


@pytest.fixture
def cut_pair() -> object:
    """:func:`_cut_pair`."""
    return _cut_pair


@pytest.fixture
def corridor_world() -> object:
    """:func:`_corridor_world`."""
    return _corridor_world


@pytest.fixture
def pose_error() -> object:
    """:func:`_pose_error`."""
    return _pose_error
