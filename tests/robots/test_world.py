"""Worlds: JSON round trip, loading by name and path, bitmaps, doors, free space, poses."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from robots.errors import RobotsError
from robots.types import GroundTruthLandmark
from robots.world import Door, World
from robots.world_bitmap import world_from_floorplan
from robots.world_json import (
    SHIPPED_WORLDS,
    generate_world,
    load_world,
    parse_world,
    read_world,
    world_json_schema,
    write_world,
)
from schemas import NODE_KINDS

FLOORPLANS = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "floorplans"


def _room_with_door(open_door: bool) -> World:
    """A 4 x 3 m room (x 0..4, y 0..3) split at x = 2 by a wall with a 1 m door."""
    walls = [
        [0, 0, 4, 0],
        [4, 0, 4, 3],
        [4, 3, 0, 3],
        [0, 3, 0, 0],
        [2, 0, 2, 1],
        [2, 2, 2, 3],
    ]
    door = Door("door:a", (2.0, 1.0, 2.0, 2.0), open=open_door)
    landmark = GroundTruthLandmark(
        "door:a",
        "door",
        2.0,
        1.5,
        (0.0, 0.5 * math.pi, -0.5 * math.pi),
        {"state": "open" if open_door else "closed", "detectable": open_door},
    )
    return World(
        walls,
        doors=[door],
        start_poses={"left": (1.0, 1.5, 0.0), "right": (3.0, 1.5, math.pi)},
        landmarks=[landmark],
        name="two_rooms",
        description="two rooms and a door",
        metadata={"corridor_width": 1.0},
    )


def test_world_json_round_trips() -> None:
    world = _room_with_door(open_door=False)
    text = generate_world(world)
    again = parse_world(text)
    assert generate_world(again) == text
    np.testing.assert_allclose(again.walls, world.walls)
    assert again.doors == world.doors
    assert again.landmarks == world.landmarks
    assert again.landmarks[0].attributes == {"state": "closed", "detectable": False}
    assert not again.landmarks[0].detectable
    assert set(again.start_poses) == {"left", "right"}
    np.testing.assert_allclose(again.start_poses["right"], [3.0, 1.5, math.pi])
    assert again.metadata == {"corridor_width": 1.0}


def test_read_and_write_world_files(tmp_path: Path) -> None:
    path = tmp_path / "w.json"
    write_world(_room_with_door(True), path)
    assert read_world(path).name == "two_rooms"
    assert load_world(str(path)).doors[0].open


def test_open_doors_are_gaps_and_closed_doors_are_walls() -> None:
    ray = ([[1.0, 1.5]], [0.0], 5.0)
    open_world, closed_world = _room_with_door(True), _room_with_door(False)
    assert open_world.raycast(*ray)[0][0] == pytest.approx(3.0)  # through to x = 4
    assert closed_world.raycast(*ray)[0][0] == pytest.approx(1.0)  # the door at x = 2


def test_closed_rooms_count_as_free_space_but_not_for_sampling() -> None:
    world = _room_with_door(False)
    assert world.is_free([[1.0, 1.5], [3.0, 1.5]]).tolist() == [True, True]
    assert world.is_free([[5.0, 1.5], [2.0, 0.5]]).tolist() == [False, False]
    grid = world.true_occupancy(0.1).to_array()
    assert (grid == 0).sum() > 0
    assert (grid == 100).sum() > 0
    assert (grid == -1).sum() > 0


def test_true_occupancy_marks_walls_free_inside_and_unknown_outside() -> None:
    world = _room_with_door(True)
    grid = world.true_occupancy(0.1)
    cells = grid.to_array()

    def at(x: float, y: float) -> int:
        c = int((x - grid.origin.x) / grid.resolution)
        r = int((y - grid.origin.y) / grid.resolution)
        return int(cells[r, c])

    assert at(1.0, 1.5) == 0
    assert at(3.0, 1.5) == 0
    assert at(2.0, 0.5) == 100  # the dividing wall
    assert at(0.0, 1.5) == 100  # the outer wall
    assert cells[0, 0] == -1  # the margin outside the building


def test_solid_blocks_between_walls_are_not_free() -> None:
    # a corridor ring around a solid 2 x 2 block; the start pose is in the ring
    outer = [[0, 0, 6, 0], [6, 0, 6, 6], [6, 6, 0, 6], [0, 6, 0, 0]]
    inner = [[2, 2, 4, 2], [4, 2, 4, 4], [4, 4, 2, 4], [2, 4, 2, 2]]
    world = World(outer + inner, start_poses={"s": (1.0, 1.0, 0.0)})
    assert world.is_free([[1.0, 3.0], [3.0, 3.0]]).tolist() == [True, False]


def test_random_free_poses_are_deterministic_clear_and_inside() -> None:
    world = load_world("office_loop")
    a = world.random_free_pose(5, clearance=0.6)
    b = world.random_free_pose(5, clearance=0.6)
    np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(11)
    poses = np.array([world.random_free_pose(rng, clearance=0.6) for _ in range(30)])
    assert world.is_free(poses[:, :2], clearance=0.6).all()
    assert np.all(np.abs(poses[:, 2]) <= math.pi)


def test_free_pose_near_a_point_stays_within_the_radius() -> None:
    world = load_world("hospital")
    centre = (-20.0, 0.0)
    pose = world.free_pose_near(centre, rng=1, radius=1.5, clearance=0.5)
    assert math.hypot(pose[0] - centre[0], pose[1] - centre[1]) <= 1.5 + 0.05
    with pytest.raises(RobotsError, match="no free position within"):
        world.free_pose_near((500.0, 500.0), rng=1, radius=1.0)


def test_every_shipped_world_loads_with_starts_and_valid_landmarks() -> None:
    for name in SHIPPED_WORLDS:
        world = load_world(name)
        assert world.name == name
        assert len(world.start_poses) >= 4
        starts = np.array([p[:2] for p in world.start_poses.values()])
        assert world.is_free(starts, clearance=0.4).all()
        assert world.landmarks
        for lm in world.landmarks:
            assert lm.kind in NODE_KINDS
            assert all(-math.pi < e <= math.pi for e in lm.exits)
        xmin, ymin, xmax, ymax = world.bounds
        assert 20.0 <= max(xmax - xmin, ymax - ymin) <= 80.0


def test_hospital_starts_follow_seed_001() -> None:
    world = load_world("hospital")
    west, east = world.start_pose("west"), world.start_pose("east")
    assert west[0] < -8.0  # in the west wing
    assert east[0] > 8.0
    assert abs(abs(east[2]) - math.pi) < 1e-9


def test_unknown_start_pose_names_the_choices() -> None:
    with pytest.raises(RobotsError, match=r"has no start pose 'attic'.*east"):
        load_world("hospital").start_pose("attic")


def test_load_world_refuses_unknown_names_and_missing_files(tmp_path: Path) -> None:
    with pytest.raises(RobotsError, match="unknown world 'castle'"):
        load_world("castle")
    with pytest.raises(RobotsError, match="does not exist"):
        load_world(str(tmp_path / "nope.json"))
    with pytest.raises(RobotsError, match="does not exist"):
        load_world(str(tmp_path / "nope.png"))


def test_parse_world_names_what_is_wrong() -> None:
    good = json.loads(generate_world(_room_with_door(True)))
    with pytest.raises(RobotsError, match="not valid JSON"):
        parse_world("{")
    with pytest.raises(RobotsError, match="format"):
        parse_world(json.dumps({**good, "format": "other"}))
    with pytest.raises(RobotsError, match=r"walls\[1\] must be a list of 4 finite numbers"):
        parse_world(json.dumps({**good, "walls": [[0, 0, 1, 0], [0, 0, 1]]}))
    bad_kind = {**good, "landmarks": [{**good["landmarks"][0], "kind": "staircase"}]}
    with pytest.raises(RobotsError, match=r"landmarks\[0\]\.kind is 'staircase'"):
        parse_world(json.dumps(bad_kind))
    with pytest.raises(RobotsError, match=r"start_poses.left must be a list of 3"):
        parse_world(json.dumps({**good, "start_poses": {"left": [1, 2]}}))


def test_bitmap_worlds_are_refused_by_the_json_writer() -> None:
    world = world_from_floorplan(_png_room())
    with pytest.raises(RobotsError, match="bitmap worlds have no JSON form"):
        generate_world(world)


def _png_room() -> bytes:
    """A 40 x 20 pixel image (2 x 1 m at 0.05 m/px) of a room with one-pixel walls."""
    pixels = np.full((20, 40), 255, dtype=np.uint8)
    pixels[0, :] = pixels[-1, :] = 0
    pixels[:, 0] = pixels[:, -1] = 0
    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, format="PNG")
    return buffer.getvalue()


def test_bitmap_world_walls_sit_on_pixel_edges() -> None:
    world = world_from_floorplan(_png_room(), resolution=0.05, name="room")
    assert world.is_bitmap
    assert world.landmarks == ()
    # free pixels span x in [0.05, 1.95] and y in [0.05, 0.95]
    ranges, incidence = world.raycast(
        [[1.0, 0.5]] * 4, [0.0, 0.5 * math.pi, math.pi, -0.5 * math.pi], 5.0
    )
    assert ranges == pytest.approx([0.95, 0.45, 0.95, 0.45], abs=1e-9)
    assert incidence == pytest.approx([0.0] * 4, abs=1e-9)
    oblique, inc = world.raycast([[1.0, 0.5]], [math.radians(30.0)], 5.0)
    assert oblique[0] == pytest.approx(0.45 / math.sin(math.radians(30.0)), abs=1e-9)
    assert inc[0] == pytest.approx(math.radians(60.0), abs=1e-9)
    assert world.is_free([[1.0, 0.5], [0.02, 0.5]]).tolist() == [True, False]
    pose = world.random_free_pose(0, clearance=0.3)
    assert world.is_free(pose[None, :2], clearance=0.3)[0]


def test_bitmap_true_occupancy_resamples_the_plan() -> None:
    world = world_from_floorplan(_png_room(), resolution=0.05)
    native = world.true_occupancy(0.05)
    assert native.width == 40
    assert native.height == 20
    coarse = world.true_occupancy(0.1).to_array()
    assert coarse.shape == (10, 20)
    assert coarse[0, 5] == 100
    assert coarse[5, 5] == 0


def test_a_garbage_image_is_a_robots_error() -> None:
    with pytest.raises(RobotsError, match="cannot be decoded"):
        world_from_floorplan(b"not an image")


@pytest.mark.skipif(not FLOORPLANS.is_dir(), reason="../shared/data/floorplans is absent")
def test_real_floor_plans_load_as_worlds() -> None:
    world = _assert_loads_as_a_world(FLOORPLANS / "lab_intel.png")
    assert world.obstacles.shape[0] > 100


def test_parse_world_names_a_missing_key_and_a_wrong_type() -> None:
    good = json.loads(generate_world(_room_with_door(True)))
    del good["walls"]
    with pytest.raises(RobotsError, match="walls: missing"):
        parse_world(json.dumps(good))
    good = json.loads(generate_world(_room_with_door(True)))
    good["doors"][0]["open"] = "yes"
    with pytest.raises(RobotsError, match=r"doors\[0\]\.open is 'yes'"):
        parse_world(json.dumps(good))
    good = json.loads(generate_world(_room_with_door(True)))
    good["walls"][0][2] = True  # a boolean is not a number
    with pytest.raises(RobotsError, match=r"walls\[0\] must be a list of 4 finite numbers"):
        parse_world(json.dumps(good))


def test_world_json_schema_describes_the_file_format() -> None:
    schema = world_json_schema()
    assert set(schema["required"]) == {"name", "walls"}
    assert schema["properties"]["format"]["const"] == "topomerge.world"
    landmark = schema["$defs"]["LandmarkDocument"]
    assert "staircase" not in landmark["properties"]["kind"]["enum"]
    assert set(landmark["properties"]["kind"]["enum"]) == set(NODE_KINDS)


def test_shipped_world_files_are_what_the_writer_writes() -> None:
    from importlib import resources

    for name in SHIPPED_WORLDS:
        text = resources.files("robots").joinpath("worlds", f"{name}.json").read_text("utf-8")
        assert generate_world(parse_world(text)) == text, name


def _assert_loads_as_a_world(path: Path) -> World:
    """A floor plan loads as a bitmap world whose free poses see walls, none too close."""
    world = load_world(str(path))
    assert world.is_bitmap
    assert world.obstacles.shape[0] > 20
    pose = world.random_free_pose(3, clearance=0.6)
    ranges, _ = world.raycast(np.tile(pose[:2], (36, 1)), np.linspace(-3.1, 3.1, 36), 5.0)
    assert np.isfinite(ranges).any()
    assert (ranges[np.isfinite(ranges)] >= 0.6 - 1e-9).all()
    return world


def test_a_drawn_floor_plan_loads_as_a_world(drawn_floorplans: Path) -> None:
    world = _assert_loads_as_a_world(drawn_floorplans / "office_drawn.png")
    # from the corridor's middle, the corridor walls are 1 m to either side
    ranges, _ = world.raycast([[10.0, 6.0]] * 2, [0.5 * math.pi, -0.5 * math.pi], 5.0)
    assert ranges.tolist() == pytest.approx([1.0, 1.0], abs=0.06)
