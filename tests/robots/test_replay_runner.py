"""Replay runner: CARMEN windows and bag robots mapped and posted with replay-made seqs; a
resumed run posts nothing twice; sources are told apart; pacing follows the speedup."""

from __future__ import annotations

import json
import math
from pathlib import Path

import httpx
import numpy as np
import pytest

from robots.client import MapClient, ServiceRefusedError
from robots.raycast import raycast_segments
from robots.replay import CarmenLog, LaserRecord, OdomRecord, laser_spec, write_carmen_log
from robots.replay_runner import (
    ReplayError,
    grid_only_map,
    open_replay,
    robot_id_from,
    run_replay,
)
from robots.rosbag_source import UnknownTopicError
from robots.rosbag_writer import RobotRecording, write_bag
from robots.types import SensorFrame
from schemas import OccupancyGrid, Pose2D, RobotMap

ROOM = np.array([[0, 0, 10, 0], [10, 0, 10, 6], [10, 6, 0, 6], [0, 6, 0, 0]], dtype=np.float64)


class FakeService:
    """Stores the last seq of each robot as the service does; refuses an older seq."""

    def __init__(self) -> None:
        self.seqs: dict[str, int] = {}
        self.posts: list[RobotMap] = []

    def __call__(self, request: httpx.Request) -> httpx.Response:
        if request.method == "GET":
            rows = [{"robot_id": r, "seq": s} for r, s in self.seqs.items()]
            return httpx.Response(200, json={"data": rows, "count": len(rows)})
        robot_map = RobotMap.model_validate_json(request.content)
        if robot_map.seq <= self.seqs.get(robot_map.robot_id, -1):
            return httpx.Response(409, json={"error": "conflict", "message": "old seq"})
        self.seqs[robot_map.robot_id] = robot_map.seq
        self.posts.append(robot_map)
        return httpx.Response(202, json={"seq": robot_map.seq, "merged_version": len(self.posts)})

    def client(self) -> MapClient:
        return MapClient("http://svc", "lab", transport=httpx.MockTransport(self), retries=0)


def _carmen(tmp_path: Path, scans: int = 40) -> Path:
    """A robot driving down a 10 m room: corrected pose = truth, raw odometry drifts in yaw."""
    spec = laser_spec(180, 8.0)
    lasers, odometry = [], []
    for k in range(scans):
        t = 0.5 * k
        true = np.array([1.0 + 0.2 * k, 3.0, 0.0])
        ranges, _ = raycast_segments(ROOM, np.tile(true[:2], (180, 1)), spec.angles, 80.0)
        odom = (0.2 * k, 0.0, 0.002 * k)  # a different frame, drifting
        odometry.append(OdomRecord(*odom, 0.4, 0.0, 0.0, t, "h", t))
        # as in intel.gfs.log, the FLASER odometry fields repeat the corrected pose
        lasers.append(LaserRecord(np.round(ranges, 3), *true, *true, t + 0.01, "h", t + 0.01))
    path = tmp_path / "room.log"
    write_carmen_log(CarmenLog(odometry=odometry, lasers=lasers), path)
    return path


def test_a_carmen_log_as_two_robots_each_in_its_own_frame_from_raw_odometry(
    tmp_path: Path,
) -> None:
    plan = open_replay(_carmen(tmp_path), robots=2)
    assert [s.robot_id for s in plan.streams] == ["room-1", "room-2"]
    assert plan.duration == pytest.approx(9.75, abs=0.01)  # 40 scans 0.5 s apart, halved
    second = [item.frame for item in plan.streams[1].items()]
    assert len(second) == 20
    assert second[0] is not None
    assert second[-1] is not None
    np.testing.assert_allclose(second[0].odom_pose, 0.0, atol=1e-12)
    # raw ODOM records, not the corrected poses: heading drifts 19 x 0.002 rad
    assert second[-1].odom_pose[2] == pytest.approx(19 * 0.002, abs=1e-4)
    assert second[0].true_pose is not None
    assert second[0].true_pose[0] == pytest.approx(5.0)  # truth kept for scoring only


def test_replay_posts_growing_snapshots_with_replay_seqs_and_a_rerun_posts_nothing(
    tmp_path: Path,
) -> None:
    service = FakeService()
    plan = open_replay(_carmen(tmp_path), robots=2)
    with service.client() as client:
        results = run_replay(plan, client, period=4.0)
    # 20 scans of 0.5 s per robot: snapshots at 4 s and 8 s of its time, and one at its end
    assert [(r.robot_id, r.frames, r.posted, r.last_seq) for r in results] == [
        ("room-1", 20, 3, 3),
        ("room-2", 20, 3, 3),
    ]
    first = [m for m in service.posts if m.robot_id == "room-1"]
    assert [m.seq for m in first] == [1, 2, 3]
    assert all(m.grid is not None and m.topology_source == "robot" for m in first)
    assert first[0].heading_reference == "odometry"
    known = [int((m.grid.to_array() >= 0).sum()) for m in first if m.grid is not None]
    assert known[0] < known[-1]  # the map grows
    with service.client() as client:
        again = run_replay(plan, client, period=4.0)
    assert [(r.posted, r.skipped, r.stored_seq) for r in again] == [(0, 3, 3), (0, 3, 3)]
    assert len(service.posts) == 6


def test_a_resumed_run_posts_only_the_snapshots_the_service_lacks(tmp_path: Path) -> None:
    service = FakeService()
    service.seqs["room"] = 2  # an earlier run stopped after seq 2
    plan = open_replay(_carmen(tmp_path), robots=1)
    with service.client() as client:
        (result,) = run_replay(plan, client, period=4.0)
    # 19.5 s of scans: snapshots at 4, 8, 12 and 16 s and one at the end
    assert (result.skipped, result.posted) == (2, 3)
    assert [m.seq for m in service.posts] == [3, 4, 5]


def _bag_frames(count: int, start: float) -> list[SensorFrame]:
    spec = laser_spec(90, 6.0)
    frames = []
    for k in range(count):
        pose = np.array([start + 0.3 * k, 3.0, 0.0])
        ranges, _ = raycast_segments(ROOM, np.tile(pose[:2], (90, 1)), spec.angles, 6.0)
        ranges = np.where(np.isfinite(ranges), ranges, 6.0)
        frames.append(SensorFrame(t=0.5 * k, odom_pose=pose, ranges=ranges, sonar=spec))
    return frames


def _grid() -> OccupancyGrid:
    cells = np.zeros((12, 20), dtype=np.int8)
    cells[[0, -1], :] = 100
    return OccupancyGrid.from_array(cells, 0.5, Pose2D(x=0.0, y=0.0))


def test_a_bag_replays_scan_robots_and_posts_a_map_topic_as_grid_only_maps(
    tmp_path: Path,
) -> None:
    recordings = {
        "robot1": RobotRecording(_bag_frames(16, 1.0)),
        "robot2": RobotRecording(_bag_frames(16, 4.0), odometry="tf"),
        "slam": RobotRecording(grids=[(0.0, _grid()), (3.0, _grid()), (7.0, _grid())]),
    }
    path = write_bag(tmp_path / "team", recordings, storage="mcap")
    plan = open_replay(path)
    assert plan.description == "ROS 2 bag team"
    assert [(s.robot_id, s.kind) for s in plan.streams] == [
        ("robot1", "scan"),
        ("robot2", "scan"),
        ("slam", "map"),
    ]
    service = FakeService()
    with service.client() as client:
        results = run_replay(plan, client, period=5.0)
    by_id = {r.robot_id: r for r in results}
    assert by_id["robot1"].frames == 16
    assert by_id["robot2"].frames == 16
    # grids at 0, 3 and 7 s with 5 s between posts: 0 and 7 posted, 3 superseded by 7
    assert (by_id["slam"].grids, by_id["slam"].posted) == (3, 2)
    slam = [m for m in service.posts if m.robot_id == "slam"]
    assert [m.topology_source for m in slam] == ["grid", "grid"]
    assert [m.seq for m in slam] == [1, 2]
    assert not slam[0].nodes


def test_bag_windows_and_refusals(tmp_path: Path) -> None:
    path = write_bag(
        tmp_path / "solo.bag", {"": RobotRecording(_bag_frames(12, 1.0))}, storage="ros1"
    )
    plan = open_replay(path, robots=3, prefix="walker")
    assert [s.robot_id for s in plan.streams] == ["walker-1", "walker-2", "walker-3"]
    counts = [sum(1 for _ in s.items()) for s in plan.streams]
    assert sum(counts) == 12
    for stream in plan.streams:
        first = next(iter(stream.items()))
        assert first.frame is not None
        np.testing.assert_allclose(first.frame.odom_pose, 0.0, atol=1e-12)
    with pytest.raises(UnknownTopicError, match="/scan \\(sensor_msgs/msg/LaserScan\\)"):
        open_replay(path, topics=["/front_scan"])
    two = write_bag(
        tmp_path / "two",
        {"a": RobotRecording(_bag_frames(3, 1.0)), "b": RobotRecording(_bag_frames(3, 2.0))},
    )
    with pytest.raises(ReplayError, match="splits a one-robot recording"):
        open_replay(two, robots=2)
    with pytest.raises(ReplayError, match="no such file"):
        open_replay(tmp_path / "missing.log")
    (tmp_path / "empty.log").write_text("ODOM 0 0 0 0 0 0 1 h 1\n")
    with pytest.raises(ReplayError, match="no FLASER or ROBOTLASER1"):
        open_replay(tmp_path / "empty.log")


def test_pacing_sleeps_to_the_speedup_and_a_refused_post_stops_the_replay(
    tmp_path: Path,
) -> None:
    plan = open_replay(_carmen(tmp_path, scans=10))
    slept: list[float] = []
    with FakeService().client() as client:
        run_replay(plan, client, speedup=2.0, sleep=slept.append, wall_clock=lambda: 0.0)
    # a wall clock that never moves: each frame waits until clock / speedup
    assert slept == pytest.approx([0.5 * k / 2.0 for k in range(1, 10)])

    def refuse(request: httpx.Request) -> httpx.Response:
        if request.method == "GET":
            return httpx.Response(200, json={"data": []})
        return httpx.Response(422, json={"error": "invalid", "message": json.dumps("bad")})

    client = MapClient("http://svc", "lab", transport=httpx.MockTransport(refuse))
    with pytest.raises(ServiceRefusedError, match="422"):
        run_replay(plan, client, period=1.0)


def test_grid_only_maps_and_robot_ids() -> None:
    robot_map = grid_only_map("r1", 4, _grid(), stamp=-1.0)
    assert (robot_map.seq, robot_map.stamp, robot_map.topology_source) == (4, 0.0, "grid")
    assert robot_id_from("Intel.GFS Log!") == "intel-gfs-log"
    assert robot_id_from("???") == "robot"
    assert math.isfinite(robot_map.stamp)
