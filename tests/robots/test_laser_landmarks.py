import math

import numpy as np

from robots.laser_landmarks import LaserLandmarkTracker, detect_landmarks
from robots.raycast import raycast_segments
from robots.replay import laser_spec


def scan(walls, pose, spec):
    ranges, _ = raycast_segments(
        walls, np.tile(pose[:2], (spec.count, 1)), pose[2] + spec.angles, spec.max_range
    )
    return np.where(np.isfinite(ranges), ranges, spec.max_range)


SPEC = laser_spec(360, 20.0)  # half a degree over the front 180 degrees


def kinds_near(dets, x, y, radius=0.35):
    return {d.kind for d in dets if math.hypot(d.x - x, d.y - y) <= radius}


def test_corners_of_a_room_are_found_where_the_walls_meet():
    room = [(-1, -3, 5, -3), (5, -3, 5, 3), (5, 3, -1, 3), (-1, 3, -1, -3)]
    dets = detect_landmarks(scan(room, np.zeros(3), SPEC), SPEC)
    assert "corner" in kinds_near(dets, 5, -3)
    assert "corner" in kinds_near(dets, 5, 3)


def test_a_door_is_a_narrow_gap_in_a_wall_seen_through():
    # wall at y = 2 with a 0.9 m gap at x = 1, a room behind it
    walls = [(-4, 2, 0.55, 2), (1.45, 2, 6, 2), (-4, 5, 6, 5), (-4, -1, 6, -1)]
    dets = detect_landmarks(scan(walls, np.array([0.0, 0.0, 0.0]), SPEC), SPEC)
    assert "door" in kinds_near(dets, 1.0, 2.0)


def test_a_closed_gap_is_no_door():
    walls = [(-4, 2, 0.55, 2), (1.45, 2, 6, 2), (0.55, 2.05, 1.45, 2.05), (-4, -1, 6, -1)]
    dets = detect_landmarks(scan(walls, np.zeros(3), SPEC), SPEC)
    assert "door" not in kinds_near(dets, 1.0, 2.0)


def corridor(side_left: bool, side_right: bool, end: float | None = None):
    """Corridor along x between y = -1 and y = 1; side corridors at x in [3, 5]."""
    far = 12.0 if end is None else end
    walls = []
    if side_left:
        walls += [(-3, 1, 3, 1), (5, 1, far, 1), (3, 1, 3, 8), (5, 1, 5, 8)]
    else:
        walls += [(-3, 1, far, 1)]
    if side_right:
        walls += [(-3, -1, 3, -1), (5, -1, far, -1), (3, -1, 3, -8), (5, -1, 5, -8)]
    else:
        walls += [(-3, -1, far, -1)]
    if end is not None:
        walls += [(end, -1, end, 1)]
    return walls


def test_a_side_corridor_makes_a_t_junction_and_two_make_an_x_junction():
    pose = np.array([1.0, 0.0, 0.0])  # detections are in the robot frame: x - 1
    t_dets = detect_landmarks(scan(corridor(True, False), pose, SPEC), SPEC)
    assert "t_junction" in kinds_near(t_dets, 3.0, 1.0, 0.5)
    assert "x_junction" not in {d.kind for d in t_dets}
    x_dets = detect_landmarks(scan(corridor(True, True), pose, SPEC), SPEC)
    assert "x_junction" in kinds_near(x_dets, 3.0, 0.0, 0.6)


def test_a_corridor_that_ends_is_a_dead_end():
    dets = detect_landmarks(scan(corridor(False, False, end=4.0), np.zeros(3), SPEC), SPEC)
    assert "dead_end" in kinds_near(dets, 4.0, 0.0, 0.4)


def test_tracker_decides_a_landmark_after_three_sightings_in_the_map_frame():
    walls = corridor(True, False)
    tracker = LaserLandmarkTracker(SPEC)
    decided = []
    for k in range(6):
        pose = np.array([0.5 + 0.1 * k, 0.0, 0.0])
        decided += tracker.update(0.1 * k, pose, scan(walls, pose, SPEC))
    juncs = [o for o in decided if o.kind == "t_junction"]
    assert len(juncs) == 1
    assert math.hypot(juncs[0].x - 4.0, juncs[0].y - 1.0) < 0.4
    assert len(juncs[0].exits) == 3
