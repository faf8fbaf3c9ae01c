import math

import numpy as np

from robots.raycast import raycast_segments
from robots.replay import laser_spec
from robots.scan_matching import ScanMatcher, scan_normals, scan_points
from schemas.geometry import compose, relative

# an L-shaped room with a pillar: enough structure to fix x, y and heading
WALLS = [
    (0, 0, 10, 0),
    (10, 0, 10, 4),
    (10, 4, 4, 4),
    (4, 4, 4, 8),
    (4, 8, 0, 8),
    (0, 8, 0, 0),
    (6, 1.5, 7, 1.5),
    (7, 1.5, 7, 2.5),
    (7, 2.5, 6, 2.5),
    (6, 2.5, 6, 1.5),
]
SPEC = laser_spec(180, 20.0)


def scan(pose):
    ranges, _ = raycast_segments(
        WALLS, np.tile(pose[:2], (SPEC.count, 1)), pose[2] + SPEC.angles, SPEC.max_range
    )
    return np.where(np.isfinite(ranges), ranges, SPEC.max_range)


def test_matcher_recovers_a_known_offset_from_a_wrong_prediction():
    p0 = np.array([2.0, 2.0, 0.2])
    p1 = np.array(compose(p0, [0.4, 0.1, math.radians(6.0)]))
    matcher = ScanMatcher()
    first = matcher.match(scan(p0), SPEC, p0)
    assert not first.ok  # nothing to match against yet: the prediction stands
    # the odometry says the robot did not move at all
    out = matcher.match(scan(p1), SPEC, p0)
    assert out.ok
    err = np.array(relative(p1, out.pose))
    assert math.hypot(err[0], err[1]) < 0.03
    assert abs(math.degrees(err[2])) < 0.5


def test_matcher_without_the_search_cannot_recover_a_large_offset():
    from dataclasses import replace

    from robots.scan_matching import ScanMatcherConfig

    p0 = np.array([2.0, 2.0, 0.2])
    p1 = np.array(compose(p0, [0.4, 0.1, math.radians(20.0)]))
    cfg = replace(ScanMatcherConfig(), search_xy=0.0, search_theta=0.0, icp_iterations=1)
    matcher = ScanMatcher(cfg)
    matcher.match(scan(p0), SPEC, p0)
    out = matcher.match(scan(p1), SPEC, p0)
    err = np.array(relative(p1, out.pose))
    assert math.hypot(err[0], err[1]) > 0.1 or abs(math.degrees(err[2])) > 2.0


def test_matcher_tracks_a_drifting_odometry_along_a_path():
    rng = np.random.default_rng(7)
    matcher = ScanMatcher()
    true = np.array([1.5, 1.5, 0.0])
    est = true.copy()
    for _ in range(20):
        step = np.array([0.2, 0.0, math.radians(1.0)])
        true = np.array(compose(true, step))
        noisy = step + np.array([0.03, 0.02, math.radians(2.0)]) * rng.standard_normal(3)
        est = matcher.match(scan(true), SPEC, np.array(compose(est, noisy))).pose
    err = np.array(relative(true, est))
    assert math.hypot(err[0], err[1]) < 0.1
    assert abs(math.degrees(err[2])) < 1.0


def test_scan_points_drop_no_return_beams_and_normals_face_across_a_wall():
    z = np.full(SPEC.count, SPEC.max_range)
    z[80:100] = 2.0  # a wall piece ahead
    pts, beams = scan_points(z, SPEC, min_range=0.1, max_range=20.0)
    assert beams.tolist() == list(range(80, 100))
    normals, ok = scan_normals(pts, beams)
    assert ok.all()
    assert np.allclose(np.abs(normals[5:-5, 0]), 1.0, atol=0.05)
