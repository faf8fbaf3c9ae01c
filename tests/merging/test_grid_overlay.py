"""Grid overlay: log-odds, fusing grids in one frame, and the acceptance index."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from merging.grid_overlay import (
    acceptance_index,
    fuse_grids,
    fuse_grids_with_layers,
    log_odds,
    probability_percent,
    wall_agreement,
    wall_layers,
)
from schemas import MAX_GRID_SIDE, OccupancyGrid, Pose2D
from schemas.geometry import Pose, compose, transform_points

RES = 0.1


def _room(seed: int = 0) -> np.ndarray:
    """An irregular 60 x 80 cell room: free inside, walls around and a few pillars, unknown
    outside, so that a shifted or turned copy does not fit it."""
    rng = np.random.default_rng(seed)
    cells = np.full((60, 80), -1, dtype=np.int8)
    cells[5:55, 5:75] = 100
    cells[7:53, 7:73] = 0
    for _ in range(6):
        r, c = rng.integers(10, 48), rng.integers(10, 68)
        cells[r : r + 3, c : c + 3] = 100
    cells[40:53, 50:73] = -1  # a corner never seen
    return cells


def _corridors() -> np.ndarray:
    """An F of 1.2 m corridors (80 x 100 cells): free, walled, unknown elsewhere."""
    free = np.zeros((80, 100), dtype=bool)
    free[10:22, 10:90] = True
    free[10:70, 10:22] = True
    free[40:52, 10:60] = True
    free[58:70, 10:40] = True
    walls = ndimage.binary_dilation(free, iterations=2) & ~free
    cells = np.full(free.shape, -1, dtype=np.int8)
    cells[free] = 0
    cells[walls] = 100
    return cells


def _value_at(grid: OccupancyGrid, points: np.ndarray) -> np.ndarray:
    """The cell value of ``grid`` under each point of its frame (-2 outside the grid)."""
    assert grid.origin.theta == 0.0  # fused grids are axis-aligned
    col = np.floor((points[:, 0] - grid.origin.x) / grid.resolution).astype(int)
    row = np.floor((points[:, 1] - grid.origin.y) / grid.resolution).astype(int)
    inside = (col >= 0) & (col < grid.width) & (row >= 0) & (row < grid.height)
    out = np.full(points.shape[0], -2, dtype=np.int64)
    out[inside] = grid.to_array()[row[inside], col[inside]]
    return out


def _centres(cells: np.ndarray, grid_pose: Pose) -> np.ndarray:
    """Centres of every cell of an array placed with its (0, 0) corner at ``grid_pose``."""
    rows, cols = np.indices(cells.shape)
    local = np.column_stack([(cols.ravel() + 0.5) * RES, (rows.ravel() + 0.5) * RES])
    return transform_points(grid_pose, local)


def test_log_odds_and_probability_percent_round_trip() -> None:
    cells = np.arange(2, 99, dtype=np.int8)
    assert probability_percent(log_odds(cells)).tolist() == cells.tolist()


def test_log_odds_of_unknown_is_even_odds_and_certainties_are_clipped() -> None:
    lo = log_odds(np.array([-1, 50, 0, 100], dtype=np.int8))
    assert lo[0] == 0.0
    assert lo[1] == pytest.approx(0.0)
    assert np.all(np.isfinite(lo))
    assert lo[2] < -3.0 < 3.0 < lo[3]
    assert lo[2] == pytest.approx(-lo[3])


def test_fusing_one_grid_with_the_identity_reproduces_it() -> None:
    cells = _room()
    origin = Pose2D(x=1.3, y=-2.7, theta=0.0)
    grid = OccupancyGrid.from_array(cells, RES, origin)
    fused = fuse_grids([(grid, (0.0, 0.0, 0.0))])
    assert fused is not None
    assert fused.resolution == pytest.approx(RES)
    assert fused.width <= grid.width + 1
    assert fused.height <= grid.height + 1
    got = _value_at(fused, _centres(cells, (1.3, -2.7, 0.0))).reshape(cells.shape)
    known = cells >= 0
    assert np.array_equal(got < 0, ~known)  # unknown stays -1, known stays known
    assert np.all(np.abs(got[known].astype(int) - cells[known]) <= 2)  # 0 -> 2, 100 -> 98


def test_fusing_nothing_gives_none() -> None:
    assert fuse_grids([]) is None


def test_two_agreeing_grids_stay_agreeing_and_grow_more_certain() -> None:
    cells = _room()
    grid = OccupancyGrid.from_array(cells, RES)
    fused = fuse_grids([(grid, (0.0, 0.0, 0.0)), (grid, (0.0, 0.0, 0.0))])
    assert fused is not None
    got = _value_at(fused, _centres(cells, (0.0, 0.0, 0.0))).reshape(cells.shape)
    assert np.all(got[cells == 100] == 100)
    assert np.all(got[cells == 0] == 0)
    assert np.all(got[cells == -1] == -1)


def test_a_free_and_an_occupied_observation_cancel_out() -> None:
    free = OccupancyGrid.from_array(np.zeros((4, 4), dtype=np.int8), RES)
    occupied = OccupancyGrid.from_array(np.full((4, 4), 100, dtype=np.int8), RES)
    fused = fuse_grids([(free, (0.0, 0.0, 0.0)), (occupied, (0.0, 0.0, 0.0))])
    assert fused is not None
    assert np.all(fused.to_array() == 50)


def test_a_moved_grid_lands_where_its_pose_puts_it() -> None:
    cells = np.zeros((20, 30), dtype=np.int8)
    cells[2:5, 3:6] = 100  # one occupied block near the grid's corner
    grid = OccupancyGrid.from_array(cells, RES)
    pose: Pose = (4.0, 1.0, math.pi / 2)
    fused = fuse_grids([(grid, pose)])
    assert fused is not None
    block_centre = np.array([[(3 + 1.5) * RES, (2 + 1.5) * RES]])
    expected = transform_points(pose, block_centre)
    assert _value_at(fused, expected)[0] == 98
    # a quarter turn: the grid now spans x in [2, 4] and y in [1, 4]
    assert fused.origin.x == pytest.approx(2.0, abs=RES)
    assert fused.origin.y == pytest.approx(1.0, abs=RES)
    assert fused.width == pytest.approx(20, abs=1)
    assert fused.height == pytest.approx(30, abs=1)
    # where the block would be without the pose is not in the fused grid
    assert _value_at(fused, block_centre)[0] == -2
    # the rest of the moved grid is free
    free_spot = transform_points(pose, np.array([[2.0, 1.5]]))
    assert _value_at(fused, free_spot)[0] == 2


def test_grids_of_different_robots_overlay_in_one_frame_with_unknown_between() -> None:
    left = OccupancyGrid.from_array(np.zeros((10, 10), dtype=np.int8), RES)
    right = OccupancyGrid.from_array(np.full((10, 10), 100, dtype=np.int8), RES)
    fused = fuse_grids([(left, (0.0, 0.0, 0.0)), (right, (3.0, 0.0, 0.0))])
    assert fused is not None
    values = _value_at(fused, np.array([[0.5, 0.5], [2.0, 0.5], [3.5, 0.5]]))
    assert values.tolist() == [2, -1, 98]


def test_fuse_grids_coarsens_the_resolution_to_respect_max_cells() -> None:
    grid = OccupancyGrid.from_array(np.zeros((100, 100), dtype=np.int8), RES)
    fused = fuse_grids([(grid, (0.0, 0.0, 0.0))], max_cells=2_500)
    assert fused is not None
    assert fused.width * fused.height <= 2_500
    assert fused.resolution > RES


def test_fuse_grids_never_exceeds_max_cells() -> None:
    grid = OccupancyGrid.from_array(np.zeros((100, 100), dtype=np.int8), RES)
    fused = fuse_grids([(grid, (0.0, 0.0, 0.0))], max_cells=2_000)
    assert fused is not None
    assert fused.width * fused.height <= 2_000  # actual: 45 x 45 = 2025 cells


def test_a_long_overlay_is_coarsened_to_the_wire_limit_on_grid_sides() -> None:
    # two robots' 300 m corridors end to end at 5 cm: 12,000 cells along x, only 240,000
    # cells in all, far below max_cells
    corridor = OccupancyGrid.from_array(np.zeros((20, 6000), dtype=np.int8), 0.05)
    fused = fuse_grids([(corridor, (0.0, 0.0, 0.0)), (corridor, (300.0, 0.0, 0.0))])
    assert fused is not None
    assert fused.width <= MAX_GRID_SIDE
    assert fused.height <= MAX_GRID_SIDE
    assert fused.width * fused.resolution == pytest.approx(600.0, rel=0.01)


def test_a_grid_with_a_turned_origin_is_placed_through_its_origin() -> None:
    cells = np.zeros((10, 20), dtype=np.int8)
    cells[1, 2] = 100  # one occupied cell near the corner
    # the grid's corner sits at (5, 0) and its x axis points along the frame's y axis
    grid = OccupancyGrid.from_array(cells, RES, Pose2D(x=5.0, y=0.0, theta=math.pi / 2))
    fused = fuse_grids([(grid, (0.0, 0.0, 0.0))])
    assert fused is not None
    cell_centre = np.array([[(2 + 0.5) * RES, (1 + 0.5) * RES]])
    where = transform_points((5.0, 0.0, math.pi / 2), cell_centre)
    assert _value_at(fused, where)[0] == 98
    assert fused.width == pytest.approx(10, abs=1)
    assert fused.height == pytest.approx(20, abs=1)


def _turned_copy(cells: np.ndarray) -> tuple[OccupancyGrid, Pose]:
    """The room as a robot turned by 90 degrees maps it, and that robot's pose in A's frame."""
    turned = np.rot90(cells)  # turned[i, j] = cells[j, W - 1 - i]
    width = cells.shape[1]
    return OccupancyGrid.from_array(turned, RES), (width * RES, 0.0, math.pi / 2)


def test_acceptance_index_is_near_one_for_the_right_transform() -> None:
    cells = _corridors()
    a = OccupancyGrid.from_array(cells, RES)
    b, b_in_a = _turned_copy(cells)
    index = acceptance_index(a, b, b_in_a)
    assert index is not None
    assert index > 0.97


def test_acceptance_index_is_lower_for_a_wrong_transform() -> None:
    # Cells unknown in either grid do not count, so a corridor slid along itself still
    # agrees; the wrong transforms here move corridors across their width or turn them.
    cells = _corridors()
    a = OccupancyGrid.from_array(cells, RES)
    b, b_in_a = _turned_copy(cells)
    right = acceptance_index(a, b, b_in_a)
    assert right is not None
    for wrong in ((0.8, 0.8, 0.0), (0.0, -0.8, 0.0), (0.0, 0.0, math.radians(-15))):
        index = acceptance_index(a, b, compose(wrong, b_in_a))
        assert index is not None
        assert index < min(0.9, right - 0.1)


def test_acceptance_index_tolerates_a_small_misalignment() -> None:
    cells = _corridors()
    a = OccupancyGrid.from_array(cells, RES)
    b, b_in_a = _turned_copy(cells)
    index = acceptance_index(a, b, compose((0.2, -0.2, 0.0), b_in_a))
    assert index is not None
    assert index > 0.95


def test_acceptance_index_is_none_without_overlap() -> None:
    cells = _corridors()
    a = OccupancyGrid.from_array(cells, RES)
    b, b_in_a = _turned_copy(cells)
    assert acceptance_index(a, b, compose((50.0, 0.0, 0.0), b_in_a)) is None
    unknown = OccupancyGrid.from_array(np.full(cells.shape, -1, dtype=np.int8), RES)
    assert acceptance_index(a, unknown, (0.0, 0.0, 0.0)) is None


def test_wall_agreement_is_high_for_the_right_transform_and_low_for_a_shift() -> None:
    # a corridor along x with walls at y = +-1.2 m and one cross corridor at x = 6 m
    cells = np.full((60, 120), -1, dtype=np.int8)
    cells[24:36, :] = 0
    cells[22:24, :] = 100
    cells[36:38, :] = 100
    cells[:, 58:62][cells[:, 58:62] != 0] = 0
    grid = OccupancyGrid.from_array(cells, 0.1)
    layers = wall_layers(grid)
    assert wall_agreement(layers, layers, (0.0, 0.0, 0.0)) == pytest.approx(1.0)
    across = wall_agreement(layers, layers, (0.0, 0.6, 0.0))  # walls into the corridor
    assert across is not None
    assert across < 0.5
    assert wall_agreement(layers, layers, (40.0, 0.0, 0.0)) is None  # no overlap


def _embedded(cells: np.ndarray, rows: int, cols: int) -> tuple[OccupancyGrid, OccupancyGrid]:
    """The cells as a bare grid and inside a large unknown canvas (a big ROS map), both
    placed so that every known cell sits at the same point of the map frame."""
    canvas = np.full((cells.shape[0] + 2 * rows, cells.shape[1] + 2 * cols), -1, dtype=np.int8)
    canvas[rows : rows + cells.shape[0], cols : cols + cells.shape[1]] = cells
    bare = OccupancyGrid.from_array(cells, RES)
    big = OccupancyGrid.from_array(canvas, RES, Pose2D(x=-cols * RES, y=-rows * RES))
    return bare, big


def test_a_grid_in_a_large_unknown_canvas_fuses_to_the_cells_of_the_bare_grid() -> None:
    bare_a, big_a = _embedded(_room(1), 90, 70)
    bare_b, big_b = _embedded(_corridors(), 40, 120)
    pose: Pose = (1.37, -0.81, 0.4321)
    small = fuse_grids([(bare_a, (0.0, 0.0, 0.0)), (bare_b, pose)])
    large = fuse_grids([(big_a, (0.0, 0.0, 0.0)), (big_b, pose)])
    assert small is not None
    assert large is not None
    assert large.width * large.height > 4 * small.width * small.height
    # every cell of the large overlay: what the small one has under its centre, else -1
    rows, cols = np.indices((large.height, large.width))
    centres = np.column_stack(
        [
            large.origin.x + (cols.ravel() + 0.5) * RES,
            large.origin.y + (rows.ravel() + 0.5) * RES,
        ]
    )
    expected = np.maximum(_value_at(small, centres), -1).reshape(rows.shape)
    assert np.array_equal(large.to_array(), expected)


def test_the_overlay_layers_of_a_canvas_cover_only_its_known_cells() -> None:
    _, big = _embedded(_room(2), 100, 100)
    _, layers = fuse_grids_with_layers([(big, (0.0, 0.0, 0.0))])
    assert layers[0] is not None
    # the room's rows 5:55 and columns 5:75 are known, the canvas's 100 cells around not
    assert layers[0].logodds.shape == (50, 70)
    assert (layers[0].row0, layers[0].col0) == (5, 5)


def test_wall_agreement_of_grids_in_unknown_canvases_is_that_of_the_bare_grids() -> None:
    bare_a, big_a = _embedded(_room(3), 50, 60)
    turned, pose = _turned_copy(_room(3))
    bare_b, big_b = _embedded(turned.to_array(), 70, 30)
    for shift in ((0.0, 0.0), (0.3, 0.0), (0.0, -1.1)):
        moved: Pose = (pose[0] + shift[0], pose[1] + shift[1], pose[2])
        small = wall_agreement(wall_layers(bare_a), wall_layers(bare_b), moved)
        large = wall_agreement(wall_layers(big_a), wall_layers(big_b), moved)
        assert small is not None
        assert large == small
