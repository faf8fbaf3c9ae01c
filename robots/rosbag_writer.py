"""Sensor frames and grids written as a ROS 1 or ROS 2 bag (through ``rosbags``), the inverse
of :mod:`robots.rosbag_source`: for tests, and to hand a simulated or CARMEN run to ROS tools."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from robots.rosbag_source import LASER_SCAN, OCCUPANCY_GRID, ODOMETRY, TF_MESSAGE, BagError
from robots.types import SensorFrame
from schemas import OccupancyGrid

__all__ = ["BagStorage", "RobotRecording", "write_bag"]

BagStorage = Literal["sqlite3", "mcap", "ros1"]
"""ROS 2 bag with sqlite3 storage, ROS 2 bag with MCAP storage, or a ROS 1 ``.bag`` file."""


@dataclass(frozen=True)
class RobotRecording:
    """What one robot's namespace of a bag holds.

    Attributes
    ----------
    frames : sequence of SensorFrame
        Laser frames with evenly spaced beams: a LaserScan each (``scan``) and the odometry
        pose as a ``nav_msgs/Odometry`` (``odom``) or a ``/tf`` transform odom -> base_link.
        No-echo readings are written as +inf (REP 117).
    grids : sequence of (float, OccupancyGrid)
        Maps on ``map``, with their times (seconds from the bag start).
    odometry : {"odom", "tf"}
    """

    frames: Sequence[SensorFrame] = ()
    grids: Sequence[tuple[float, OccupancyGrid]] = field(default_factory=tuple)
    odometry: Literal["odom", "tf"] = "odom"


def _quaternion(types: Mapping[str, Any], yaw: float) -> Any:
    return types["geometry_msgs/msg/Quaternion"](
        x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0)
    )


def _header(types: Mapping[str, Any], ros1: bool, stamp_ns: int, frame_id: str) -> Any:
    time = types["builtin_interfaces/msg/Time"](
        sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
    )
    if ros1:
        return types["std_msgs/msg/Header"](seq=0, stamp=time, frame_id=frame_id)
    return types["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)


def _scan(types: Mapping[str, Any], header: Any, frame: SensorFrame) -> Any:
    spec = frame.sonar
    angles = spec.angles
    step = float(np.median(np.diff(np.unwrap(angles)))) if angles.shape[0] > 1 else 0.01
    if angles.shape[0] > 1 and not np.allclose(np.diff(np.unwrap(angles)), step, atol=1e-6):
        raise BagError("a LaserScan needs evenly spaced beams; this ring's are not")
    ranges = np.asarray(frame.ranges, dtype=np.float64)
    out = np.where(ranges >= spec.max_range, np.inf, ranges).astype(np.float32)
    return types["sensor_msgs/msg/LaserScan"](
        header=header,
        angle_min=float(angles[0]),
        angle_max=float(angles[0] + step * (angles.shape[0] - 1)),
        angle_increment=step,
        time_increment=0.0,
        scan_time=0.0,
        range_min=float(spec.min_range),
        range_max=float(spec.max_range),
        ranges=out,
        intensities=np.zeros(0, dtype=np.float32),
    )


def _pose(types: Mapping[str, Any], x: float, y: float, yaw: float) -> Any:
    return types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
        orientation=_quaternion(types, yaw),
    )


def _odometry(types: Mapping[str, Any], header: Any, child: str, pose: Any) -> Any:
    vector = types["geometry_msgs/msg/Vector3"]
    return types["nav_msgs/msg/Odometry"](
        header=header,
        child_frame_id=child,
        pose=types["geometry_msgs/msg/PoseWithCovariance"](
            pose=pose, covariance=np.zeros(36, dtype=np.float64)
        ),
        twist=types["geometry_msgs/msg/TwistWithCovariance"](
            twist=types["geometry_msgs/msg/Twist"](
                linear=vector(x=0.0, y=0.0, z=0.0), angular=vector(x=0.0, y=0.0, z=0.0)
            ),
            covariance=np.zeros(36, dtype=np.float64),
        ),
    )


def _tf(types: Mapping[str, Any], header: Any, child: str, x: float, y: float, yaw: float) -> Any:
    transform = types["geometry_msgs/msg/Transform"](
        translation=types["geometry_msgs/msg/Vector3"](x=x, y=y, z=0.0),
        rotation=_quaternion(types, yaw),
    )
    stamped = types["geometry_msgs/msg/TransformStamped"](
        header=header, child_frame_id=child, transform=transform
    )
    return types["tf2_msgs/msg/TFMessage"](transforms=[stamped])


def _grid(types: Mapping[str, Any], header: Any, stamp: Any, grid: OccupancyGrid) -> Any:
    info = types["nav_msgs/msg/MapMetaData"](
        map_load_time=stamp,
        resolution=float(grid.resolution),
        width=grid.width,
        height=grid.height,
        origin=_pose(types, grid.origin.x, grid.origin.y, grid.origin.theta),
    )
    data = grid.to_array().astype(np.int8).ravel()
    return types["nav_msgs/msg/OccupancyGrid"](header=header, info=info, data=data)


def write_bag(
    path: str | Path,
    robots: Mapping[str, RobotRecording],
    *,
    storage: BagStorage = "sqlite3",
    start: float = 1_700_000_000.0,
) -> Path:
    """Write robots' frames and grids as one bag.

    Parameters
    ----------
    path : str or Path
        A new folder (ROS 2) or ``.bag`` file (ROS 1); must not exist.
    robots : mapping of str to RobotRecording
        Namespace (``""`` for top-level topics ``/scan``, ``/odom``, ``/map``) to what it
        holds; namespaced frames are ``robot1/odom`` and ``robot1/base_link`` on a shared
        ``/tf``.
    storage : {"sqlite3", "mcap", "ros1"}
    start : float
        Bag time of frame ``t = 0``, seconds.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    robots.rosbag_source.BagError
        Frames whose beams are not evenly spaced (a LaserScan cannot hold them), or a
        path that exists already.
    """
    out = Path(path)
    if out.exists():
        raise BagError(f"{out} exists already; a bag is written to a new path")
    ros1 = storage == "ros1"
    typestore = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:  # rosbags' Noetic store has no tf2_msgs; its one message is a list of transforms
        typestore.register(
            get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF_MESSAGE)
        )
    types = typestore.types
    writer: Any
    if ros1:
        writer = Writer1(out)
    else:
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(out, version=9, storage_plugin=plugin)
    serialize = typestore.serialize_ros1 if ros1 else typestore.serialize_cdr
    records: list[tuple[int, str, str, Any]] = []
    for ns, recording in robots.items():
        prefix = f"/{ns}" if ns else ""
        frame_prefix = f"{ns}/" if ns else ""
        for frame in recording.frames:
            ns_time = round((start + frame.t) * 1e9)
            header = _header(types, ros1, ns_time, f"{frame_prefix}laser")
            records.append((ns_time, f"{prefix}/scan", LASER_SCAN, _scan(types, header, frame)))
            x, y, yaw = (float(v) for v in frame.odom_pose)
            odom_header = _header(types, ros1, ns_time, f"{frame_prefix}odom")
            base = f"{frame_prefix}base_link"
            if recording.odometry == "tf":
                message = _tf(types, odom_header, base, x, y, yaw)
                records.append((ns_time, "/tf", TF_MESSAGE, message))
            else:
                message = _odometry(types, odom_header, base, _pose(types, x, y, yaw))
                records.append((ns_time, f"{prefix}/odom", ODOMETRY, message))
        for t, grid in recording.grids:
            ns_time = round((start + t) * 1e9)
            header = _header(types, ros1, ns_time, f"{frame_prefix}map")
            message = _grid(types, header, header.stamp, grid)
            records.append((ns_time, f"{prefix}/map", OCCUPANCY_GRID, message))
    records.sort(key=lambda r: r[0])
    with writer:
        connections: dict[str, Any] = {}
        for ns_time, topic, msgtype, message in records:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=typestore)
            writer.write(connections[topic], ns_time, bytes(serialize(message, msgtype)))
    return out
