"""Bahrman et al.'s filtering: threshold, gap closing, small-blob removal, robot-radius dilation."""

from __future__ import annotations

import numpy as np
import pytest

from merging.topology.binarize import (
    binarize,
    close_gaps,
    dilate_obstacles,
    disk,
    remove_small_blobs,
    threshold_free,
)
from merging.topology.config import TopologyConfig
from merging.topology.errors import TopologyError


def test_threshold_keeps_known_cells_below_the_threshold_and_never_unknown() -> None:
    cells = np.array([[-1, 0, 44, 45, 100]], dtype=np.int8)
    assert threshold_free(cells, 45).tolist() == [[False, True, True, False, False]]


def test_threshold_refuses_a_1d_array() -> None:
    with pytest.raises(TopologyError, match="2-D"):
        threshold_free(np.zeros(5, dtype=np.int8), 45)


def test_disk_has_the_cells_within_the_radius() -> None:
    assert disk(1.0).sum() == 5
    assert disk(1.5).sum() == 9
    assert disk(0.0).tolist() == [[True]]


def test_closing_fills_a_one_cell_gap_in_a_wall_but_not_a_door() -> None:
    occupied = np.zeros((20, 40), dtype=bool)
    occupied[10, :] = True
    occupied[10, 5] = False  # a mapping gap, 1 cell
    occupied[10, 20:30] = False  # a door, 10 cells
    closed = close_gaps(occupied, 2.0)
    assert closed[10, 5]
    assert not closed[10, 22:28].any()
    assert (closed | ~occupied).all()  # closing never frees a cell


def test_small_blobs_go_and_walls_stay() -> None:
    occupied = np.zeros((30, 30), dtype=bool)
    occupied[0, :] = True  # a wall, 30 cells
    occupied[15, 15] = True  # a chair leg
    occupied[20:22, 5:7] = True  # a table leg, 4 cells (8-connected)
    cleaned = remove_small_blobs(occupied, 5)
    assert cleaned[0].all()
    assert not cleaned[15, 15]
    assert not cleaned[20:22, 5:7].any()


def test_dilation_grows_obstacles_by_the_radius() -> None:
    occupied = np.zeros((21, 21), dtype=bool)
    occupied[10, 10] = True
    grown = dilate_obstacles(occupied, 3.0)
    assert grown.sum() == disk(3.0).sum()
    assert grown[10, 13]
    assert not grown[10, 14]


def test_binarize_chains_the_stages() -> None:
    cells = np.full((40, 60), 100, dtype=np.int8)
    cells[5:35, 5:55] = 0
    cells[20, 30] = 100  # a chair leg in the middle
    maps = binarize(cells, 0.05, TopologyConfig(robot_radius=0.2))
    assert not maps.thresholded[20, 30]
    assert maps.free[20, 30]  # removed as a small blob
    # the configuration space keeps 4 cells (0.2 m) away from the walls
    assert maps.cspace[9, 30]
    assert not maps.cspace[8, 30]
    assert not (maps.cspace & ~maps.free).any()


def test_binarize_refuses_a_bad_resolution() -> None:
    with pytest.raises(TopologyError, match="resolution"):
        binarize(np.zeros((3, 3), dtype=np.int8), 0.0)
