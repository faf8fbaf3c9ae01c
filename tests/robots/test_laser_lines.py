import math

import numpy as np

from robots.laser_lines import LaserLinesConfig, extract_lines, scan_lines, split_clusters
from robots.raycast import raycast_segments
from robots.types import SonarRingSpec

ROOM = [(0, 0, 6, 0), (6, 0, 6, 4), (6, 4, 0, 4), (0, 4, 0, 0)]


def laser(beams: int, fov_deg: float, max_range: float = 20.0) -> SonarRingSpec:
    step = math.radians(fov_deg) / beams
    angles = -math.radians(fov_deg) / 2 + step * (np.arange(beams) + 0.5)
    return SonarRingSpec(angles, np.zeros((beams, 2)), step, 0.02, max_range)


def scan(walls, pose, spec):
    ranges, _ = raycast_segments(
        walls, np.tile(pose[:2], (spec.count, 1)), pose[2] + spec.angles, spec.max_range
    )
    return np.where(np.isfinite(ranges), ranges, spec.max_range)


def test_scan_lines_finds_the_four_walls_of_a_room_with_a_full_circle_laser():
    spec = laser(360, 360.0)
    pose = np.array([2.0, 1.5, 0.3])
    segs = scan_lines(scan(ROOM, pose, spec), spec)
    assert len(segs) == 4
    headings = sorted(round(math.degrees((s.direction + pose[2]) % math.pi)) % 180 for s in segs)
    assert headings == [0, 0, 90, 90]
    assert all(s.rms < 0.01 and s.length > 3.0 for s in segs)


def test_lines_work_for_1080_beams_over_270_degrees_and_noise():
    spec = laser(1080, 270.0)
    pose = np.array([3.0, 2.0, 0.0])
    rng = np.random.default_rng(4)
    z = scan(ROOM, pose, spec) + rng.normal(0.0, 0.01, spec.count)
    segs = scan_lines(z, spec)
    # the wall behind the robot is outside the field of view; the three others are seen
    assert 3 <= len(segs) <= 5
    assert sum(s.length for s in segs) > 9.0


def test_split_clusters_cuts_at_range_jumps():
    pts = np.array([[1.0, 0.0], [1.0, 0.05], [1.0, 0.1], [3.0, 0.2], [3.0, 0.3]])
    clusters = split_clusters(pts, np.arange(5), LaserLinesConfig())
    assert [c.tolist() for c in clusters] == [[0, 1, 2], [3, 4]]


def test_extract_lines_splits_an_l_shape_into_two_segments():
    a = np.column_stack([np.linspace(0, 2, 40), np.zeros(40)])
    b = np.column_stack([np.full(40, 2.0), np.linspace(0.05, 2, 40)])
    pts = np.vstack([a, b])
    segs = extract_lines(pts, np.arange(pts.shape[0]))
    assert len(segs) == 2
    assert {round(math.degrees(s.direction % math.pi)) for s in segs} == {0, 90}
