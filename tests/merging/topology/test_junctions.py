"""The CRS report's virtual rangefinder and fuzzy junction types on hand-made corridors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merging.topology.errors import TopologyError
from merging.topology.junctions import (
    ARCS,
    JUNCTION_TYPES,
    classify_junction,
    junction_confidences,
    type_exits,
    virtual_rangefinder,
    wall_memberships,
)

EAST, NORTH, WEST, SOUTH = 0.0, math.pi / 2, math.pi, -math.pi / 2


def _corridors(arms: str, width: int = 10) -> np.ndarray:
    """Obstacles of corridors from the centre (49.5, 49.5) to the named sides (N, S, E, W)."""
    free = np.zeros((100, 100), dtype=bool)
    lo, hi = 50 - width // 2, 50 + width // 2
    free[lo:hi, lo:hi] = True
    if "N" in arms:
        free[lo:, lo:hi] = True
    if "S" in arms:
        free[:hi, lo:hi] = True
    if "E" in arms:
        free[lo:hi, lo:] = True
    if "W" in arms:
        free[lo:hi, :hi] = True
    return ~free


def test_the_rangefinder_has_60_arcs_over_180_degrees_and_finds_the_walls() -> None:
    obstacles = _corridors("NS")  # walls at columns 44 and 55
    ranges, angles = virtual_rangefinder(obstacles, (49.5, 49.5), NORTH, 30.0)
    assert len(ranges) == ARCS == 60
    assert angles[0] == pytest.approx(-math.pi / 2 + math.pi / 120)
    assert angles[-1] == pytest.approx(math.pi / 2 - math.pi / 120)
    # straight ahead the corridor is open; to either side the wall is 5 cells away
    assert ranges[29] == pytest.approx(30.0)
    assert ranges[0] == pytest.approx(5.0, abs=0.6)
    assert ranges[-1] == pytest.approx(5.0, abs=0.6)


def test_cells_outside_the_grid_are_obstacles_for_the_rangefinder() -> None:
    ranges, _ = virtual_rangefinder(np.zeros((20, 20), dtype=bool), (10.0, 10.0), EAST, 50.0)
    assert ranges.max() < 15.0


def test_the_rangefinder_refuses_nonsense() -> None:
    with pytest.raises(TopologyError, match="arcs"):
        virtual_rangefinder(np.zeros((5, 5), dtype=bool), (2, 2), 0.0, 10.0, arcs=1)


def test_memberships_see_side_walls_in_a_straight_corridor() -> None:
    ranges, angles = virtual_rangefinder(_corridors("NS"), (49.5, 49.5), NORTH, 30.0)
    walls = wall_memberships(ranges, angles, half_width=5.0)
    assert walls["left"] == 1.0
    assert walls["right"] == 1.0
    assert walls["front"] == 0.0
    confidences = junction_confidences(walls)
    assert max(confidences, key=confidences.__getitem__) == "S"
    assert set(confidences) == set(JUNCTION_TYPES)


@pytest.mark.parametrize(
    ("arms", "entry", "kind", "junction_type"),
    [
        ("NSEW", SOUTH, "x_junction", "X"),
        ("SEW", SOUTH, "t_junction", "T"),  # from the stem: the corridor ends in a T
        ("NSE", SOUTH, "t_junction", "Tl"),  # going north: open ahead and right, wall left
        ("NSW", SOUTH, "t_junction", "Tr"),  # open ahead and left: the bar is on the right
        ("SE", SOUTH, "corner", "R"),
        ("SW", SOUTH, "corner", "L"),
        ("S", SOUTH, "dead_end", "D"),
    ],
)
def test_each_junction_reads_as_its_type_from_one_entry(
    arms: str, entry: float, kind: str, junction_type: str
) -> None:
    reading = classify_junction(_corridors(arms), (49.5, 49.5), [entry], [5.0])
    assert reading.kind == kind
    assert reading.junction_type == junction_type
    assert reading.confidence > 0.6


def test_all_entries_of_a_tee_agree_it_is_a_t_junction() -> None:
    reading = classify_junction(_corridors("SEW"), (49.5, 49.5), [SOUTH, EAST, WEST], [5.0] * 3)
    assert reading.kind == "t_junction"
    assert reading.confidence == pytest.approx(1.0)


def test_a_straight_corridor_is_no_landmark() -> None:
    reading = classify_junction(_corridors("NS"), (49.5, 49.5), [SOUTH, NORTH], [5.0, 5.0])
    assert reading.kind is None


def test_an_open_area_reads_b() -> None:
    obstacles = np.zeros((200, 200), dtype=bool)
    obstacles[:, :2] = True
    reading = classify_junction(obstacles, (100.0, 60.0), [WEST], [5.0])
    assert reading.junction_type == "B"
    assert reading.kind == "opening"


def test_type_exits_are_relative_to_the_entry() -> None:
    # came in from the south (entry heading south), T: exits south, west and east
    exits = sorted(round(math.degrees(a)) % 360 for a in type_exits("T", SOUTH))
    assert exits == [0, 180, 270]
    assert [round(math.degrees(a)) % 360 for a in type_exits("R", SOUTH)] == [270, 0]
    assert len(type_exits("X", EAST)) == 4
    with pytest.raises(TopologyError, match="unknown junction type"):
        type_exits("Q", 0.0)


def test_classify_needs_a_half_width_per_entry() -> None:
    with pytest.raises(TopologyError, match="half-width"):
        classify_junction(_corridors("S"), (49.5, 49.5), [SOUTH], [])
