"""CARMEN logs: parse/generate round trip, malformed lines, replay as frames, time windows."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from robots.replay import (
    CarmenLog,
    CarmenLogError,
    LaserRecord,
    OdomRecord,
    RobotLaserInfo,
    carmen_frames,
    generate_carmen_log,
    laser_spec,
    parse_carmen_log,
    read_carmen_log,
    time_windows,
    write_carmen_log,
)

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "logs" / "intel.gfs.log"


def _log() -> CarmenLog:
    rng = np.random.default_rng(3)
    odometry = [
        OdomRecord(0.1 * k, 0.0, 0.01 * k, 0.3, 0.01, 0.0, 0.25 * k, "pippo", 0.25 * k)
        for k in range(12)
    ]
    lasers = [
        LaserRecord(
            ranges=np.round(rng.uniform(0.5, 5.0, 180), 2),
            x=0.2 * k,
            y=0.05 * k,
            theta=0.02 * k,
            odom_x=0.1 * k,
            odom_y=0.0,
            odom_theta=0.01 * k,
            timestamp=0.5 * k + 0.01,
            host="pippo",
            logger_timestamp=0.5 * k + 0.01,
        )
        for k in range(6)
    ]
    return CarmenLog(odometry=odometry, lasers=lasers)


def test_generate_then_parse_round_trips() -> None:
    log = _log()
    text = generate_carmen_log(log)
    again = parse_carmen_log(text)
    assert again.odometry == log.odometry
    assert len(again.lasers) == len(log.lasers)
    for a, b in zip(again.lasers, log.lasers, strict=True):
        np.testing.assert_allclose(a.ranges, b.ranges)
        assert (a.x, a.y, a.theta, a.odom_x, a.timestamp, a.host) == (
            b.x,
            b.y,
            b.theta,
            b.odom_x,
            b.timestamp,
            b.host,
        )
    assert generate_carmen_log(again) == text


def test_write_and_read_wrappers(tmp_path: Path) -> None:
    path = tmp_path / "run.log"
    write_carmen_log(_log(), path)
    assert len(read_carmen_log(path).lasers) == 6


def test_other_records_and_comments_are_skipped() -> None:
    text = "# comment\nNEFF 15\nPARAM robot_x 1\nODOM 0 0 0 0 0 0 0.5 host 0.5\n"
    log = parse_carmen_log(text)
    assert len(log.odometry) == 1
    assert log.skipped == 3


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("ODOM 0 0 0 0 0 0 host 0.5", "line 1: ODOM needs 9 fields"),
        ("ODOM 0 0 x 0 0 0 0.5 host 0.5", "line 1: ODOM"),
        ("FLASER 3 1 2 0 0 0 0 0 0 0 host 0", "needs 14 fields"),
        ("FLASER three 1 2 3", "beam count"),
        ("ODOM 0 0 nan 0 0 0 0.5 host 0.5", "not finite"),
    ],
)
def test_malformed_lines_name_the_line(line: str, message: str) -> None:
    with pytest.raises(CarmenLogError, match=message):
        parse_carmen_log(line + "\n")


def test_frames_use_flaser_odometry_relative_to_the_first_scan() -> None:
    frames = list(carmen_frames(_log(), odometry="flaser"))
    assert len(frames) == 6
    np.testing.assert_allclose(frames[0].odom_pose, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(frames[3].odom_pose, [0.3, 0.0, 0.03], atol=1e-9)
    np.testing.assert_allclose(frames[3].true_pose, [0.6, 0.15, 0.06])
    assert frames[3].t == pytest.approx(1.5)
    assert frames[0].sonar.count == 180
    assert frames[0].sonar.angles[0] == pytest.approx(-math.pi / 2)


def test_auto_odometry_prefers_odom_records_when_flaser_repeats_the_corrected_pose() -> None:
    log = _log()
    log.lasers = [
        LaserRecord(s.ranges, s.x, s.y, s.theta, s.x, s.y, s.theta, s.timestamp) for s in log.lasers
    ]
    frames = list(carmen_frames(log))
    # ODOM moves 0.1 m and 0.01 rad per 0.25 s: between scans 0 and 2 (1 s apart) 0.4 m.
    rel = frames[2].odom_pose
    assert math.hypot(rel[0], rel[1]) == pytest.approx(0.4, abs=0.01)
    assert rel[2] == pytest.approx(0.04, abs=1e-6)


def test_no_return_becomes_no_echo_and_windows_split_the_scans() -> None:
    log = _log()
    log.lasers[0].ranges[5] = 81.83
    frame = next(carmen_frames(log, max_range=4.0))
    assert frame.ranges[5] == 4.0
    assert frame.ranges.max() <= 4.0
    windows = time_windows(log, 3)
    assert len(windows) == 3
    counts = [len(list(carmen_frames(log, start=a, end=b))) for a, b in windows]
    assert sum(counts) == 6
    with pytest.raises(CarmenLogError, match="count"):
        time_windows(log, 0)


def test_laser_spec_beams_one_degree_apart() -> None:
    spec = laser_spec()
    assert np.diff(spec.angles) == pytest.approx(np.full(179, math.pi / 180))


@pytest.mark.skipif(not DATA.exists(), reason=f"real log not found at {DATA}")
def test_real_intel_log_parses() -> None:
    log = read_carmen_log(DATA)
    assert len(log.odometry) == 14541
    assert len(log.lasers) == 910
    assert log.lasers[0].ranges.shape == (180,)


@pytest.mark.skipif(not DATA.exists(), reason=f"real log not found at {DATA}")
def test_real_log_round_trips_line_for_line() -> None:
    text = DATA.read_text(encoding="utf-8")
    wanted = sorted(line for line in text.splitlines() if line.startswith(("ODOM", "FLASER")))
    assert sorted(generate_carmen_log(parse_carmen_log(text)).splitlines()) == wanted


def _assert_sensible_grid(log: CarmenLog, frames: int, min_known: int, max_occupied: float) -> None:
    """The mapper on the first ``frames`` scans of ``log`` builds a building's grid: mostly
    free space with thin walls, the robot's own path on free cells, every node inside."""
    from robots.mapper import RobotMapper
    from schemas import RobotMap

    mapper = RobotMapper("replay")
    for frame in list(carmen_frames(log))[:frames]:
        mapper.process(frame)
    snap = RobotMap.model_validate_json(mapper.snapshot(0).model_dump_json())
    assert snap.heading_reference == "odometry"
    grid = snap.grid
    assert grid is not None
    cells = grid.to_array()
    known = cells >= 0
    assert known.sum() > min_known
    # mostly free space with thin walls, as a building's map should be
    occupied = (cells > 65).sum() / known.sum()
    assert 0.01 < occupied < max_occupied
    # the robot drove through free space: its own path lies on free cells
    assert snap.trajectory is not None
    on_free = 0
    for pose in snap.trajectory:
        i = int((pose.y - grid.origin.y) / grid.resolution)
        j = int((pose.x - grid.origin.x) / grid.resolution)
        on_free += bool(0 <= i < grid.height and 0 <= j < grid.width and 0 <= cells[i, j] < 50)
    assert on_free >= 0.95 * len(snap.trajectory)
    # every node sits inside the mapped area
    for node in snap.nodes:
        assert grid.origin.x <= node.x <= grid.origin.x + grid.width * grid.resolution
        assert grid.origin.y <= node.y <= grid.origin.y + grid.height * grid.resolution


def _robotlaser_log() -> CarmenLog:
    rng = np.random.default_rng(5)
    lasers = []
    for k in range(4):
        x, y, th = 0.3 * k, 0.1 * k, 0.05 * k
        info = RobotLaserInfo(
            laser_type=99,
            start_angle=-2.0,
            field_of_view=4.0,
            angular_resolution=0.5,
            max_range=30.0,
            accuracy=0.01,
            remission_mode=0,
            remissions=(0.5,) * 9 if k % 2 else (),
            # the laser 0.2 m ahead of the robot, looking the same way
            laser_x=x + 0.2 * math.cos(th),
            laser_y=y + 0.2 * math.sin(th),
            laser_theta=th,
            tv=0.3,
            rv=0.01,
            forward_safety_dist=0.5,
            side_safety_dist=0.2,
            turn_axis=1e5,
        )
        ranges = np.round(rng.uniform(0.5, 5.0, 9), 3)
        lasers.append(LaserRecord(ranges, x, y, th, x, y, th, 10.0 + k, "h", 10.0 + k, info))
    return CarmenLog(lasers=lasers)


def test_robotlaser1_round_trips_through_text() -> None:
    log = _robotlaser_log()
    text = generate_carmen_log(log)
    assert text.startswith("ROBOTLASER1 99 -2 4 0.5 30 0.01 0 9 ")
    again = parse_carmen_log(text)
    for a, b in zip(again.lasers, log.lasers, strict=True):
        np.testing.assert_array_equal(a.ranges, b.ranges)
        assert a.robotlaser == b.robotlaser
        assert (a.x, a.y, a.theta, a.odom_x, a.timestamp, a.host) == (
            b.x,
            b.y,
            b.theta,
            b.odom_x,
            b.timestamp,
            b.host,
        )
    assert generate_carmen_log(again) == text


def test_robotlaser1_frames_take_the_lasers_geometry_and_mounting() -> None:
    frames = list(carmen_frames(_robotlaser_log(), max_range=8.0))
    spec = frames[0].sonar
    np.testing.assert_allclose(spec.angles, -2.0 + 0.5 * np.arange(9))
    np.testing.assert_allclose(spec.offsets, np.tile([0.2, 0.0], (9, 1)), atol=1e-12)
    assert spec.max_range == 8.0
    # no ODOM records: the pose the log has is the odometry, relative to the first scan
    np.testing.assert_allclose(frames[0].odom_pose, [0.0, 0.0, 0.0])
    assert frames[3].odom_pose[2] == pytest.approx(0.15)


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("ROBOTLASER1 0 -1.5 3.1 0.0175", "at least 8 fields"),
        ("ROBOTLASER1 0 -1.5 3.1 0.0175 30 0.01 0 x", "beam count 'x'"),
        ("ROBOTLASER1 0 -1.5 3.1 0.0175 30 0.01 0 2 1.0 1.0", "remission count"),
        ("ROBOTLASER1 0 -1.5 3.1 0.0175 30 0.01 0 2 1.0 1.0 0 0 0 0 0 0 0 h 1", "needs 26"),
        (
            "ROBOTLASER1 0 -1.5 3.1 0.0175 30 0.01 0 2 1.0 oops 0 0 0 0 0 0 0 0 0 0 0 0 0 h 1",
            "ranges",
        ),
    ],
)
def test_malformed_robotlaser1_lines_name_the_line(line: str, message: str) -> None:
    text = "ODOM 0 0 0 0 0 0 0.5 host 0.5\n# a comment\n" + line + "\n"
    with pytest.raises(CarmenLogError, match=f"line 3: .*{message}"):
        parse_carmen_log(text)


@pytest.mark.skipif(not DATA.exists(), reason=f"real log not found at {DATA}")
def test_mapper_on_the_real_log_builds_a_sensible_grid() -> None:
    _assert_sensible_grid(read_carmen_log(DATA), 120, min_known=10_000, max_occupied=0.2)


# ---- a generated log: the real-log code paths on every clone (no ../shared/data needed)
def _simulated_log(scans: int = 120) -> CarmenLog:
    """A robot driving 0.1 m per scan along a 2 m corridor with a side branch, its laser
    (10 m reach, 1 cm noise, 81.83 for no return as in the Intel log) ray-cast in a drawn
    world, odometry drifting 1 degree per metre from the true path; written and read back
    through the CARMEN text format (robots.replay.generate_carmen_log)."""
    from robots.world import World

    walls = [
        [0, 0, 16, 0],
        [16, 0, 16, 2],
        [16, 2, 9, 2],
        [9, 2, 9, 8],
        [9, 8, 7, 8],
        [7, 8, 7, 2],
        [7, 2, 0, 2],
        [0, 2, 0, 0],
    ]
    world = World(walls, name="corridor_with_branch")
    angles = laser_spec().angles
    rng = np.random.default_rng(5)
    odometry, lasers = [], []
    for k in range(scans):
        x, y, theta = 1.0 + 0.1 * k, 1.0, 0.0
        drift = math.radians(1.0) * 0.1 * k  # heading error grows with distance
        ox, oy = 1.0 + 0.1 * k * math.cos(drift), 1.0 + 0.1 * k * math.sin(drift)
        ranges, _ = world.raycast(np.tile([x, y], (angles.size, 1)), theta + angles, 10.0)
        ranges = np.where(np.isfinite(ranges), ranges + rng.normal(0.0, 0.01, ranges.size), 81.83)
        t = 0.5 * k
        lasers.append(LaserRecord(np.round(ranges, 2), x, y, theta, ox, oy, drift, t, "sim", t))
        odometry.append(OdomRecord(ox, oy, drift, 0.2, 0.0, 0.0, t + 0.25, "sim", t + 0.25))
    return parse_carmen_log(generate_carmen_log(CarmenLog(odometry=odometry, lasers=lasers)))


def test_a_generated_log_file_parses(tmp_path: Path) -> None:
    path = tmp_path / "corridor.log"
    write_carmen_log(_simulated_log(), path)
    log = read_carmen_log(path)
    assert len(log.odometry) == 120
    assert len(log.lasers) == 120
    assert log.lasers[0].ranges.shape == (180,)
    assert (log.lasers[0].ranges == 81.83).any()  # down the corridor: no return


def test_a_generated_log_round_trips_line_for_line(tmp_path: Path) -> None:
    path = tmp_path / "corridor.log"
    write_carmen_log(_simulated_log(), path)
    text = path.read_text(encoding="utf-8")
    wanted = sorted(line for line in text.splitlines() if line.startswith(("ODOM", "FLASER")))
    assert sorted(generate_carmen_log(parse_carmen_log(text)).splitlines()) == wanted


def test_mapper_on_a_generated_log_builds_a_sensible_grid() -> None:
    _assert_sensible_grid(_simulated_log(), 120, min_known=2_000, max_occupied=0.3)
