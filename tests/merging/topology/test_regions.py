"""Regions between critical lines, the region graph (Thrun and Bücken 1996; Bahrman et al.)."""

from __future__ import annotations

import numpy as np
import pytest

from merging.topology.config import TopologyConfig
from merging.topology.errors import TopologyError
from merging.topology.regions import region_borders, segment_regions, segment_window
from schemas import OccupancyGrid, Pose2D

# a corridor 2 m wide and 16 m long, closed in the middle by a 0.2 m wall with a 0.9 m door
CORRIDOR_WITH_DOOR = [(1.0, 1.0, 8.9, 3.0), (9.1, 1.0, 17.0, 3.0), (8.8, 1.55, 9.2, 2.45)]


@pytest.mark.parametrize("method", ["thrun", "bahrman"])
def test_a_corridor_with_one_door_gives_two_regions_and_one_critical_line(
    make_grid, method: str
) -> None:
    grid = make_grid(CORRIDOR_WITH_DOOR, (18.0, 4.0))
    seg = segment_regions(grid, method=method)
    assert len(seg.regions) == 2
    assert len(seg.lines) == 1
    line = seg.lines[0]
    assert line.regions == (1, 2)
    assert line.point[0] == pytest.approx(9.0, abs=0.15)
    assert line.width == pytest.approx(0.9, abs=0.15)
    # the line runs across the corridor, wall to wall
    assert abs(line.segment[0, 0] - line.segment[1, 0]) < 0.2
    assert sorted(line.segment[:, 1]) == pytest.approx([1.55, 2.45], abs=0.15)
    assert list(seg.graph.edges) == [(1, 2)]
    assert seg.graph.edges[1, 2]["lines"] == [0]
    assert [r.area for r in seg.regions] == pytest.approx([15.9, 15.9], abs=0.4)


def test_every_free_cell_is_in_a_region_and_nothing_else_is(make_grid, shapes) -> None:
    grid = make_grid(shapes["rooms"], (12.0, 6.0))
    seg = segment_regions(grid)
    free = grid.to_array() == 0
    assert ((seg.labels > 0) == free).all()
    assert seg.labels.dtype == np.int32
    assert seg.labels.shape == (grid.height, grid.width)


def test_two_rooms_and_a_door_give_two_regions_with_centres_inside(make_grid, shapes) -> None:
    seg = segment_regions(make_grid(shapes["rooms"], (12.0, 6.0)))
    assert len(seg.regions) == 2
    left, right = sorted(seg.regions, key=lambda r: r.centre[0])
    assert 1.0 < left.centre[0] < 5.9
    assert 6.1 < right.centre[0] < 11.0
    for region in seg.regions:
        r, c = region.centre_cell
        assert seg.labels[r, c] == region.id
        assert seg.skeleton[r, c]  # Bahrman et al.: the centre lies on the skeleton
    assert seg.graph.number_of_edges() == 1


def test_a_wide_opening_is_not_a_border(make_grid) -> None:
    # two 4 m halls joined by a 3.6 m opening: not narrow compared with them
    grid = make_grid([(1.0, 1.0, 5.0, 5.0), (5.0, 1.2, 9.0, 4.8)], (10.0, 6.0))
    assert len(segment_regions(grid).regions) == 1


def test_pockets_smaller_than_the_minimum_area_belong_to_no_region(make_grid) -> None:
    grid = make_grid([(1.0, 1.0, 5.0, 5.0), (6.0, 1.0, 6.5, 1.5)], (8.0, 6.0))
    seg = segment_regions(grid, TopologyConfig(min_region_area=1.0))
    assert len(seg.regions) == 1
    assert seg.labels[round(1.25 / 0.05), round(6.25 / 0.05)] == 0


def test_translating_the_grid_moves_the_regions_with_it(make_grid) -> None:
    a = segment_regions(make_grid(CORRIDOR_WITH_DOOR, (18.0, 4.0)))
    shifted = a.maps.free.shape
    cells = make_grid(CORRIDOR_WITH_DOOR, (18.0, 4.0)).to_array()
    padded = np.pad(cells, ((7, 3), (11, 5)), constant_values=-1)
    b = segment_regions(OccupancyGrid.from_array(padded, 0.05, Pose2D(x=-0.55, y=-0.35)))
    assert (b.labels[7 : 7 + shifted[0], 11 : 11 + shifted[1]] == a.labels).all()
    assert b.lines[0].point == pytest.approx(a.lines[0].point, abs=1e-9)


def test_region_borders_count_shared_cell_sides() -> None:
    labels = np.array([[1, 1, 2], [1, 3, 2], [0, 3, 3]], dtype=np.int32)
    assert region_borders(labels) == {(1, 2): 1, (1, 3): 2, (2, 3): 2}


def test_a_grid_without_free_cells_is_refused() -> None:
    grid = OccupancyGrid.from_array(np.full((5, 5), 100, dtype=np.int8), 0.05)
    with pytest.raises(TopologyError, match="no free cell"):
        segment_regions(grid)


def test_an_unknown_method_is_refused(make_grid, shapes) -> None:
    with pytest.raises(TopologyError, match="method"):
        segment_regions(make_grid(shapes["rooms"], (12.0, 6.0)), method="magic")  # type: ignore[arg-type]


def test_a_ros_map_server_map_segments_like_its_grid(make_grid, tmp_path) -> None:
    from schemas.ros_map import read_ros_map, write_ros_map

    grid = make_grid(CORRIDOR_WITH_DOOR, (18.0, 4.0))
    write_ros_map(grid, tmp_path / "map.yaml")
    loaded = read_ros_map(tmp_path / "map.yaml")
    a, b = segment_regions(grid), segment_regions(loaded)
    assert (a.labels == b.labels).all()
    assert len(b.lines) == 1


def test_the_window_holds_every_region_and_pastes_back_into_the_grid(make_grid) -> None:
    cells = make_grid(CORRIDOR_WITH_DOOR, (18.0, 4.0)).to_array()
    padded = np.pad(cells, ((120, 40), (75, 300)), constant_values=-1)
    grid = OccupancyGrid.from_array(padded, 0.05, Pose2D(x=-3.75, y=-6.0))
    windowed = segment_window(grid)
    window, (row, col) = windowed.window, windowed.offset
    h, w = window.labels.shape
    assert h <= cells.shape[0]  # the known part, not the canvas
    assert w <= cells.shape[1]
    full = segment_regions(grid)
    assert (full.labels[row : row + h, col : col + w] == window.labels).all()
    assert (full.labels > 0).sum() == (window.labels > 0).sum()
    assert [r.centre for r in full.regions] == [r.centre for r in window.regions]
    assert [r.centre_cell for r in full.regions] == [
        (r.centre_cell[0] + row, r.centre_cell[1] + col) for r in window.regions
    ]
    for a, b in zip(full.lines, window.lines, strict=True):
        assert a.point_cell == (b.point_cell[0] + row, b.point_cell[1] + col)
        assert a.segment == pytest.approx(b.segment)
