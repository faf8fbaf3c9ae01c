import itertools
import math

import numpy as np

from robots.mapper import MapperConfig, RobotMapper, is_laser
from robots.raycast import raycast_segments
from robots.replay import laser_spec
from robots.synthetic import ring_spec
from robots.types import SensorFrame
from schemas.geometry import compose, relative

# a ring corridor 2 m wide around a 8 x 4 m block, with a door into the block
OUTER = [(0, 0, 12, 0), (12, 0, 12, 8), (12, 8, 0, 8), (0, 8, 0, 0)]
INNER = [(2, 2, 5.5, 2), (6.5, 2, 10, 2), (10, 2, 10, 6), (10, 6, 2, 6), (2, 6, 2, 2)]
WALLS = OUTER + INNER
SPEC = laser_spec(180, 20.0)


def loop_poses(step=0.2, turn_steps=6):
    poses = []
    pose = np.array([1.0, 1.0, 0.0])
    for length in (10.0, 6.0, 10.0, 6.0):
        for _ in range(round(length / step)):
            pose = np.array(compose(pose, [step, 0.0, 0.0]))
            poses.append(pose.copy())
        for _ in range(turn_steps):
            pose = np.array(compose(pose, [0.0, 0.0, math.pi / 2 / turn_steps]))
            poses.append(pose.copy())
    return np.array(poses)


def drifted(poses, rng, bias_deg=0.4):
    out = [poses[0].copy()]
    for a, b in itertools.pairwise(poses):
        step = np.array(relative(a, b))
        step[0] *= 1.03
        step[2] += math.radians(bias_deg) + math.radians(0.3) * rng.standard_normal()
        out.append(np.array(compose(out[-1], step)))
    return np.array(out)


def scan(pose):
    ranges, _ = raycast_segments(
        WALLS, np.tile(pose[:2], (SPEC.count, 1)), pose[2] + SPEC.angles, SPEC.max_range
    )
    return np.where(np.isfinite(ranges), ranges, SPEC.max_range)


def frames(rng):
    true = loop_poses()
    odom = drifted(true, rng)
    return [
        SensorFrame(
            t=0.5 * k, odom_pose=odom[k], ranges=scan(true[k]), sonar=SPEC, true_pose=true[k]
        )
        for k in range(true.shape[0])
    ]


def test_is_laser_tells_a_laser_from_a_sonar_ring():
    assert is_laser(laser_spec(180))
    assert is_laser(laser_spec(1080))
    assert not is_laser(ring_spec(16))


def test_mapper_with_a_laser_corrects_drifting_odometry_by_scan_matching():
    mapper = RobotMapper("laser")
    for f in frames(np.random.default_rng(3)):
        mapper.process(f)
    assert mapper.laser
    assert mapper.matcher is not None
    raw, corrected, distance = mapper.truth.position_errors()
    assert distance > 30.0
    assert raw > 1.5  # the odometry alone is far off after one loop
    assert corrected < 0.3


def test_mapper_with_a_laser_builds_a_sensible_grid_and_landmark_map():
    mapper = RobotMapper("laser")
    for f in frames(np.random.default_rng(3)):
        mapper.process(f)
    snap = mapper.snapshot(seq=1)
    assert snap.grid is not None
    assert snap.nodes
    kinds = {n.kind for n in snap.nodes}
    assert "corner" in kinds
    # map frame = the first pose; the walls in it, by the true first pose
    world_from_map = mapper.truth.world_from_map
    assert world_from_map is not None
    p = mapper.grid.probability()

    def at(wx, wy, reach=0):
        local = np.array(relative(world_from_map, [wx, wy, 0.0]))
        i, j = mapper.grid.cell_of(float(local[0]), float(local[1]))
        return np.nanmax(p[i - reach : i + reach + 1, j - reach : j + reach + 1])

    assert at(6.0, 0.0, reach=1) > 0.7  # the outer wall (on a cell border: the 3x3 cells)
    assert at(6.0, 1.0) < 0.3  # the corridor's middle
    assert at(11.0, 4.0) < 0.3


def test_mapper_without_correction_keeps_the_raw_odometry():
    mapper = RobotMapper("laser", MapperConfig(correct_odometry=False))
    for f in frames(np.random.default_rng(3)):
        mapper.process(f)
    raw, corrected, _ = mapper.truth.position_errors()
    assert mapper.matcher is None
    assert abs(raw - corrected) < 1e-6


def test_revisit_matching_pulls_the_pose_back_onto_the_walls_mapped_first():
    from dataclasses import replace

    from robots.scan_matching import ScanMatcherConfig

    errors = {}
    for radius in (0.0, 6.0):
        cfg = MapperConfig(scan_matcher=replace(ScanMatcherConfig(), revisit_radius=radius))
        mapper = RobotMapper("laser", cfg)
        for f in frames(np.random.default_rng(8)):
            mapper.process(f)
        errors[radius] = mapper.truth.position_errors()[1]
    # back at the start after one loop (33 m): the old scans close the loop
    assert errors[6.0] < 0.5 * errors[0.0]
