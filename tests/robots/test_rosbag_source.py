"""ROS bags through rosbags: frames and grids written by the rosbags writer read back the same,
in ROS 2 (sqlite3, MCAP) and ROS 1 bags; namespaces are robots; unknown topics are named."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from robots.raycast import raycast_segments
from robots.replay import laser_spec
from robots.rosbag_source import (
    BagError,
    UnknownTopicError,
    bag_items,
    bag_path,
    bag_time_span,
    bag_topics,
    find_robots,
    is_bag,
)
from robots.rosbag_writer import BagStorage, RobotRecording, write_bag
from robots.types import SensorFrame
from schemas import OccupancyGrid, Pose2D

# An 8 m x 5 m room with a pillar: walls as x0, y0, x1, y1 in metres.
ROOM = np.array(
    [
        [0, 0, 8, 0],
        [8, 0, 8, 5],
        [8, 5, 0, 5],
        [0, 5, 0, 0],
        [4, 2, 5, 2],
        [5, 2, 5, 3],
        [5, 3, 4, 3],
        [4, 3, 4, 2],
    ],
    dtype=np.float64,
)
SPEC = laser_spec(90, 6.0)


def _room_frames(count: int = 12, start: tuple[float, float, float] = (1.0, 1.0, 0.0)):
    """A laser robot driving along the room's x axis, odometry = its true pose."""
    frames = []
    for k in range(count):
        pose = np.array([start[0] + 0.25 * k, start[1], start[2] + 0.02 * k])
        angles = pose[2] + SPEC.angles
        ranges, _ = raycast_segments(ROOM, np.tile(pose[:2], (SPEC.count, 1)), angles, 6.0)
        ranges = np.where(np.isfinite(ranges), ranges, SPEC.max_range)
        frames.append(SensorFrame(t=0.2 * k, odom_pose=pose, ranges=ranges, sonar=SPEC))
    return frames


def _name(tmp_path: Path, storage: BagStorage) -> Path:
    return tmp_path / ("run.bag" if storage == "ros1" else f"run_{storage}")


def _grid(value: int = 0) -> OccupancyGrid:
    cells = np.full((5, 8), value, dtype=np.int8)
    cells[0, :] = 100
    cells[4, 3] = -1
    return OccupancyGrid.from_array(cells, 0.5, Pose2D(x=-1.0, y=-2.0, theta=0.3))


@pytest.mark.parametrize("storage", ["sqlite3", "mcap", "ros1"])
def test_scans_and_odometry_read_back_as_the_frames_written(
    tmp_path: Path, storage: BagStorage
) -> None:
    frames = _room_frames()
    path = write_bag(_name(tmp_path, storage), {"": RobotRecording(frames)}, storage=storage)
    assert is_bag(path)
    topics = bag_topics(path)
    assert topics == {"/scan": "sensor_msgs/msg/LaserScan", "/odom": "nav_msgs/msg/Odometry"}
    (robot,) = find_robots(topics, default_id="lab")
    assert (robot.robot_id, robot.scan, robot.odom) == ("lab", "/scan", "/odom")
    read = [item.frame for item in bag_items(path, robot, max_range=6.0)]
    assert len(read) == len(frames)
    first = frames[0].odom_pose
    for got, want in zip(read, frames, strict=True):
        assert got is not None
        assert got.t == pytest.approx(want.t, abs=1e-6)
        np.testing.assert_allclose(got.ranges, want.ranges, atol=1e-5)  # float32 on the wire
        # odometry relative to the first frame, rotated into its heading (0 here)
        np.testing.assert_allclose(got.odom_pose, want.odom_pose - first, atol=1e-9)
        assert got.true_pose is None
    np.testing.assert_allclose(read[0].sonar.angles, SPEC.angles, atol=1e-6)
    assert read[0].sonar.max_range == 6.0
    assert read[0].sonar is read[-1].sonar  # one ring for the mapper


@pytest.mark.parametrize("storage", ["sqlite3", "ros1"])
def test_namespaces_are_robots_with_odometry_or_tf_each_in_its_own_frame(
    tmp_path: Path, storage: BagStorage
) -> None:
    recordings = {
        "robot1": RobotRecording(_room_frames(start=(1.0, 1.0, 0.0))),
        "robot2": RobotRecording(_room_frames(8, start=(6.0, 4.0, math.pi)), odometry="tf"),
    }
    path = write_bag(_name(tmp_path, storage), recordings, storage=storage)
    robots = find_robots(bag_topics(path))
    assert [(r.robot_id, r.scan, r.odom, r.tf) for r in robots] == [
        ("robot1", "/robot1/scan", "/robot1/odom", None),
        ("robot2", "/robot2/scan", None, "/tf"),
    ]
    one = [i.frame for i in bag_items(path, robots[0])]
    two = [i.frame for i in bag_items(path, robots[1])]
    assert (len(one), len(two)) == (12, 8)
    assert one[0] is not None
    assert two[0] is not None
    assert two[-1] is not None
    np.testing.assert_allclose(one[0].odom_pose, 0.0, atol=1e-12)
    np.testing.assert_allclose(two[0].odom_pose, 0.0, atol=1e-12)
    # robot 2 faces -x and moved 7 x 0.25 m along +x (backwards), turning 7 x 0.02 rad
    np.testing.assert_allclose(two[-1].odom_pose, [-1.75, 0.0, 0.14], atol=1e-6)


def test_a_map_topic_is_a_grid_only_robot_and_grids_read_back_exactly(tmp_path: Path) -> None:
    grids = [(0.0, _grid(0)), (1.5, _grid(30))]
    path = write_bag(tmp_path / "slam", {"": RobotRecording(grids=grids)}, storage="mcap")
    (robot,) = find_robots(bag_topics(path), default_id="slam")
    assert (robot.map, robot.scan) == ("/map", None)
    items = list(bag_items(path, robot))
    assert [i.frame for i in items] == [None, None]
    for item, (_, want) in zip(items, grids, strict=True):
        assert item.grid is not None
        np.testing.assert_array_equal(item.grid.to_array(), want.to_array())
        assert item.grid.origin.theta == pytest.approx(0.3)
        assert item.grid.resolution == pytest.approx(0.5)
    assert items[1].bag_time - items[0].bag_time == pytest.approx(1.5)


def test_a_robot_with_both_takes_the_scan_unless_the_map_is_named(tmp_path: Path) -> None:
    recording = RobotRecording(_room_frames(4), grids=[(0.5, _grid())])
    path = write_bag(tmp_path / "both", {"robot1": recording}, storage="sqlite3")
    topics = bag_topics(path)
    (robot,) = find_robots(topics)
    assert (robot.scan, robot.map) == ("/robot1/scan", None)
    (robot,) = find_robots(topics, ["/robot1/map"])
    assert (robot.scan, robot.map) == (None, "/robot1/map")
    (robot,) = find_robots(topics, ["robot1/scan"])  # odometry found for a named scan
    assert robot.odom == "/robot1/odom"


def test_an_unknown_topic_names_the_topics_the_bag_has(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "b", {"robot1": RobotRecording(_room_frames(3))})
    with pytest.raises(UnknownTopicError) as info:
        find_robots(bag_topics(path), ["/robot3/scan"])
    message = str(info.value)
    assert "'/robot3/scan' is not in the bag" in message
    assert "/robot1/scan (sensor_msgs/msg/LaserScan)" in message
    assert "/robot1/odom (nav_msgs/msg/Odometry)" in message
    assert info.value.available["/robot1/scan"] == "sensor_msgs/msg/LaserScan"


def test_a_scan_without_odometry_and_a_bag_without_robots_are_refused() -> None:
    with pytest.raises(BagError, match="no odometry for /scan"):
        find_robots({"/scan": "sensor_msgs/msg/LaserScan"})
    with pytest.raises(BagError, match=r"no robot in the bag.*/chatter \(std_msgs/msg/String\)"):
        find_robots({"/chatter": "std_msgs/msg/String"})
    with pytest.raises(BagError, match="std_msgs/msg/String; replay reads"):
        find_robots({"/chatter": "std_msgs/msg/String"}, ["/chatter"])


def test_two_scans_in_one_namespace_ask_for_topics() -> None:
    topics = {
        "/front": "sensor_msgs/msg/LaserScan",
        "/rear": "sensor_msgs/msg/LaserScan",
        "/odom": "nav_msgs/msg/Odometry",
    }
    with pytest.raises(BagError, match="--topics"):
        find_robots(topics)
    (robot,) = find_robots(topics, ["/rear"])
    assert robot.scan == "/rear"


def test_a_storage_file_stands_for_its_bag_folder_and_the_span_is_in_seconds(
    tmp_path: Path,
) -> None:
    path = write_bag(tmp_path / "m", {"": RobotRecording(_room_frames(5))}, storage="mcap")
    (storage_file,) = path.glob("*.mcap")
    assert bag_path(storage_file) == path
    start, end = bag_time_span(storage_file)
    assert end - start == pytest.approx(0.8, abs=1e-6)
    lone = tmp_path / "lone.mcap"
    lone.write_bytes(b"")
    with pytest.raises(BagError, match=r"metadata\.yaml"):
        bag_path(lone)


def test_a_time_window_starts_the_robot_at_its_own_origin(tmp_path: Path) -> None:
    frames = _room_frames(10)
    path = write_bag(tmp_path / "w", {"": RobotRecording(frames)})
    (robot,) = find_robots(bag_topics(path))
    start, _ = bag_time_span(path)
    late = [i.frame for i in bag_items(path, robot, start=start + 1.0)]
    assert len(late) == 5
    assert late[0] is not None
    assert late[-1] is not None
    assert late[0].t == 0.0
    np.testing.assert_allclose(late[0].odom_pose, 0.0, atol=1e-12)
    assert late[-1].odom_pose[0] == pytest.approx(4 * 0.25 * math.cos(0.04), abs=0.01)


def test_scans_take_the_odometry_interpolated_at_their_stamp() -> None:
    from robots.rosbag_source import BagRobot, _ScanFrames

    def stamp(t: float) -> SimpleNamespace:
        return SimpleNamespace(stamp=SimpleNamespace(sec=int(t), nanosec=round((t % 1) * 1e9)))

    def scan(t: float, r: list[float]) -> SimpleNamespace:
        return SimpleNamespace(
            header=stamp(t),
            ranges=r,
            angle_min=-0.1,
            angle_increment=0.1,
            range_min=0.1,
            range_max=5.0,
        )

    pairing = _ScanFrames(BagRobot("r", "", scan="/scan", odom="/odom"), max_range=4.0)
    pairing.scan(scan(9.5, [1.0, 1.0, 1.0]), 0)  # before any odometry: dropped
    list(pairing.odometry(10.0, np.array([0.0, 0.0, 0.0])))
    pairing.scan(scan(10.5, [1.0, math.inf, 4.5]), 0)
    pairing.scan(scan(10.75, [math.nan, 0.05, -math.inf]), 0)
    out = list(pairing.odometry(11.0, np.array([2.0, 0.0, 0.4])))
    frames = [item.frame for item in out]
    assert len(frames) == 2
    assert frames[0] is not None
    assert frames[1] is not None
    np.testing.assert_allclose(frames[0].odom_pose, 0.0)  # the first frame is the origin
    assert frames[1].t == pytest.approx(0.25)
    # pose at 10.75 = (1.5, 0, 0.3), seen from the pose at 10.5 = (1.0, 0, 0.2)
    c, s = math.cos(0.2), math.sin(0.2)
    np.testing.assert_allclose(frames[1].odom_pose, [0.5 * c, -0.5 * s, 0.1], atol=1e-9)
    # +inf and readings past the limit are "no echo"; NaN, -inf, too short are dropouts
    np.testing.assert_array_equal(frames[0].ranges, [1.0, 4.0, 4.0])
    assert np.isnan(frames[1].ranges).all()
    # a scan within half a second after the last odometry still takes that pose
    pairing.scan(scan(11.3, [1.0, 1.0, 1.0]), 0)
    pairing.scan(scan(12.0, [1.0, 1.0, 1.0]), 0)
    assert len(list(pairing.finish())) == 1


def test_the_writer_refuses_an_existing_path_and_unevenly_spaced_beams(tmp_path: Path) -> None:
    from robots.types import SonarRingSpec

    (tmp_path / "taken").mkdir()
    with pytest.raises(BagError, match="exists already"):
        write_bag(tmp_path / "taken", {"": RobotRecording(_room_frames(2))})
    ring = SonarRingSpec(
        angles=np.array([0.0, 0.3, 1.0]),
        offsets=np.zeros((3, 2)),
        cone_width=0.4,
        min_range=0.1,
        max_range=4.0,
    )
    frame = SensorFrame(t=0.0, odom_pose=np.zeros(3), ranges=np.ones(3), sonar=ring)
    with pytest.raises(BagError, match="evenly spaced"):
        write_bag(tmp_path / "uneven", {"": RobotRecording([frame])})


def test_old_ros1_tf_messages_count_as_tf() -> None:
    topics = {"/scan": "sensor_msgs/msg/LaserScan", "/tf": "tf/msg/tfMessage"}
    (robot,) = find_robots(topics)
    assert (robot.odom, robot.tf) == (None, "/tf")
