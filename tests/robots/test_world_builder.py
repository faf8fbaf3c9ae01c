"""World builder: corridors from a centreline graph, rooms and doors, true landmarks."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from robots.errors import RobotsError
from robots.world_builder import BuildingPlan, RoomSpec, build_world, rooms_along
from robots.world_json import SHIPPED_WORLDS, generate_world, load_world

ROOT = Path(__file__).resolve().parents[2]


def _t_plan(rooms: tuple[RoomSpec, ...] = ()) -> BuildingPlan:
    """A 2 m corridor from W(0,0) to E(10,0) with a branch from M(5,0) north to N(5,6)."""
    return BuildingPlan(
        name="tee",
        description="a T",
        corridor_width=2.0,
        nodes={"W": (0.0, 0.0), "M": (5.0, 0.0), "E": (10.0, 0.0), "N": (5.0, 6.0)},
        corridors=[("W", "M"), ("M", "E"), ("M", "N")],
        rooms=rooms,
        start_poses={"s": (2.0, 0.0, 0.0)},
    )


def _landmark(world, lid):  # type: ignore[no-untyped-def]
    return next(lm for lm in world.landmarks if lm.id == lid)


def test_centreline_degree_gives_junction_kinds_and_exits() -> None:
    world = build_world(_t_plan())
    kinds = {lm.id: lm.kind for lm in world.landmarks}
    assert kinds == {
        "dead_end:W": "dead_end",
        "dead_end:E": "dead_end",
        "dead_end:N": "dead_end",
        "t_junction:M": "t_junction",
    }
    tee = _landmark(world, "t_junction:M")
    assert (tee.x, tee.y) == (5.0, 0.0)
    assert sorted(tee.exits) == pytest.approx([0.0, 0.5 * math.pi, math.pi])
    west = _landmark(world, "dead_end:W")
    assert west.exits == pytest.approx((0.0,))  # back along the corridor, east


def test_walls_follow_the_corridor_strips() -> None:
    world = build_world(_t_plan())
    # from the T's centre: 1 m to the south wall; the branch goes north to y = 7
    ranges, incidence = world.raycast([[5.0, 0.0]] * 2, [-0.5 * math.pi, 0.5 * math.pi], 10.0)
    assert ranges == pytest.approx([1.0, 7.0])
    assert incidence == pytest.approx([0.0, 0.0], abs=1e-9)


def test_dead_ends_sit_half_a_width_before_the_end_wall() -> None:
    world = build_world(_t_plan())
    for lid in ("dead_end:W", "dead_end:E", "dead_end:N"):
        lm = _landmark(world, lid)
        back = lm.exits[0] + math.pi
        ranges, _ = world.raycast([[lm.x, lm.y]], [back], 5.0)
        assert ranges[0] == pytest.approx(1.0), lid  # corridor_width / 2


def test_rooms_get_doors_open_as_gaps_closed_as_walls() -> None:
    rooms = (
        RoomSpec(1.2, 1.0, 4.0, 4.0, "s", 2.6, door_open=True, name="a"),
        RoomSpec(1.2, -4.0, 4.0, -1.0, "n", 2.6, door_open=False, name="b"),
    )
    world = build_world(_t_plan(rooms))
    ranges, _ = world.raycast([[2.6, 0.0], [2.6, 0.0]], [0.5 * math.pi, -0.5 * math.pi], 10.0)
    assert ranges[0] == pytest.approx(4.0)  # through the open door to the room's far wall
    assert ranges[1] == pytest.approx(1.0)  # the closed door
    door_a = _landmark(world, "door:a")
    assert (door_a.x, door_a.y) == (2.6, 1.0)
    assert door_a.exits[0] == pytest.approx(0.5 * math.pi)  # first exit: into the room
    assert door_a.attributes == {"state": "open", "detectable": True, "room": "a"}
    door_b = _landmark(world, "door:b")
    assert door_b.exits[0] == pytest.approx(-0.5 * math.pi)
    assert door_b.attributes["state"] == "closed"
    assert not door_b.detectable
    assert [d.open for d in world.doors] == [True, False]
    # the room behind the closed door is free space, but not where poses are drawn
    assert world.is_free([[2.6, -2.5]])[0]


def test_rooms_along_skips_side_corridors_and_repeats_door_states() -> None:
    rooms = rooms_along("r", 1.0, 0.0, 12.0, 3.0, 3.0, "n", (True, False), skip=[(4.0, 6.0)])
    assert [(r.x0, r.x1) for r in rooms] == [(0.0, 3.0), (6.0, 9.0), (9.0, 12.0)]
    assert [r.door_open for r in rooms] == [True, False, True]
    assert all(r.door_side == "s" and r.y0 == 1.0 and r.y1 == 4.0 for r in rooms)


def test_bad_plans_are_refused_with_a_reason() -> None:
    with pytest.raises(RobotsError, match="overlaps a corridor"):
        build_world(_t_plan((RoomSpec(4.0, -0.5, 6.0, 3.0, "s", 5.0, name="x"),)))
    with pytest.raises(RobotsError, match="does not open onto a corridor"):
        build_world(_t_plan((RoomSpec(0.0, 5.0, 3.0, 8.0, "s", 1.5, name="far"),)))
    diagonal = BuildingPlan("d", "", 2.0, {"a": (0.0, 0.0), "b": (3.0, 4.0)}, [("a", "b")])
    with pytest.raises(RobotsError, match="neither horizontal nor vertical"):
        build_world(diagonal)
    with pytest.raises(RobotsError, match="does not fit"):
        build_world(_t_plan((RoomSpec(1.2, 1.0, 4.0, 4.0, "s", 1.3, name="tight"),)))
    with pytest.raises(RobotsError, match="plain stretch of corridor"):
        build_world(_t_plan((RoomSpec(1.2, 1.0, 4.0, 4.0, "s", 3.5, name="by_the_tee"),)))


def test_shipped_worlds_are_what_the_build_script_makes() -> None:
    spec = importlib.util.spec_from_file_location(
        "build_worlds", ROOT / "scripts" / "build_worlds.py"
    )
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    built = module.build_all()
    assert sorted(built) == sorted(SHIPPED_WORLDS)
    for name, world in built.items():
        assert generate_world(world) == generate_world(load_world(name)), name


def test_shipped_world_landmarks_sit_on_free_centrelines() -> None:
    for name in SHIPPED_WORLDS:
        world = load_world(name)
        junctions = [lm for lm in world.landmarks if lm.kind != "door"]
        points = np.array([[lm.x, lm.y] for lm in junctions])
        assert world.is_free(points, clearance=0.7).all(), name
