"""Floor plans against their ground-truth rooms: a drawn office on every clone, the real
plans of ../shared/data when present."""

from __future__ import annotations

from pathlib import Path

import pytest

from merging.topology import graph_from_grid, segment_regions
from schemas import OccupancyGrid
from schemas.floorplan import floorplan_pixels, read_floorplan
from topomerge.bench.metrics.rooms import RoomScores, ground_truth_rooms, room_scores

FLOORPLANS = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "floorplans"
real_data = pytest.mark.skipif(
    not FLOORPLANS.is_dir(), reason="../shared/data/floorplans is absent"
)


def _scores(folder: Path, name: str) -> tuple[OccupancyGrid, RoomScores]:
    grid = read_floorplan(folder / f"{name}.png")
    truth_pixels = floorplan_pixels((folder / f"{name}_gt_segmentation.png").read_bytes())
    truth = ground_truth_rooms(truth_pixels[::-1])  # grid row 0 is the image's bottom row
    return grid, room_scores(segment_regions(grid).labels, truth)


def _assert_connected_graph_with_doors(grid: OccupancyGrid) -> None:
    nodes, links = graph_from_grid(grid)
    ids = {n.id for n in nodes}
    assert len(ids) == len(nodes) > 5
    assert any(n.kind == "door" for n in nodes)
    assert all(link.source in ids and link.target in ids for link in links)


def test_the_drawn_office_rooms_are_found(drawn_floorplans: Path) -> None:
    _, scores = _scores(drawn_floorplans, "office_drawn")
    assert scores.rooms == 9  # the corridor and eight offices
    assert scores.regions == 9
    assert scores.recall > 0.95
    assert scores.precision > 0.95


def test_the_drawn_office_gives_a_landmark_graph_with_its_doors(drawn_floorplans: Path) -> None:
    grid = read_floorplan(drawn_floorplans / "office_drawn.png")
    _assert_connected_graph_with_doors(grid)
    nodes, _ = graph_from_grid(grid)
    assert sum(n.kind == "door" for n in nodes) == 8


@real_data
def test_freiburg52_rooms_are_found() -> None:
    _, scores = _scores(FLOORPLANS, "Freiburg52_scan")
    assert scores.rooms == 10
    assert scores.recall > 0.9
    assert scores.precision > 0.85


@real_data
def test_a_real_map_gives_a_connected_landmark_graph() -> None:
    _assert_connected_graph_with_doors(read_floorplan(FLOORPLANS / "Freiburg52_scan.png"))
