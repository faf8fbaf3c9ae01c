"""ROS 1 and ROS 2 bags (through ``rosbags``) as the mapper's sensor frames and as grids.

A bag is read without a ROS install: ``rosbags`` decodes ROS 1 bags (``.bag``) and ROS 2
bags (a folder with ``metadata.yaml`` and sqlite3 or MCAP storage). Topics are grouped by
namespace, one robot per namespace (``/robot1/scan`` and ``/robot2/scan`` are two robots,
``/scan`` is one):

- a ``sensor_msgs/LaserScan`` topic with the robot's raw odometry from a
  ``nav_msgs/Odometry`` topic of the same namespace, or else from ``/tf``
  (``odom`` -> ``base_link`` or ``base_footprint``, frames prefixed with the namespace on a
  shared ``/tf``), becomes :class:`robots.types.SensorFrame` objects, the frames the mapper
  eats;
- a ``nav_msgs/OccupancyGrid`` topic (a SLAM node's ``/map``) becomes a
  :class:`schemas.OccupancyGrid` per message, for a grid-only map.

Each scan takes the odometry pose interpolated at the scan's header stamp (linear in x, y
and yaw). The laser is taken to sit at the robot's origin (the ``base_link -> laser``
transform of ``/tf_static`` is not read).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from robots.errors import RobotsError
from robots.types import SensorFrame, SonarRingSpec
from schemas import OccupancyGrid, Pose2D, normalize_angle

__all__ = [
    "LASER_SCAN",
    "OCCUPANCY_GRID",
    "ODOMETRY",
    "TF_MESSAGE",
    "BagError",
    "BagItem",
    "BagRobot",
    "UnknownTopicError",
    "bag_items",
    "bag_path",
    "bag_time_span",
    "bag_topics",
    "find_robots",
    "grid_from_message",
    "is_bag",
    "scan_spec",
]

LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
_TF_TYPES = (TF_MESSAGE, "tf/msg/tfMessage")  # the second: old ROS 1 bags, same fields

_BASE_FRAMES = ("base_link", "base_footprint")
_ODOM_WAIT = 0.5
"""Seconds a scan after the last odometry message may still take that pose."""


class BagError(RobotsError):
    """A bag cannot be read, or its topics do not make a robot (the message says why)."""


class UnknownTopicError(BagError):
    """A topic asked for is not in the bag.

    Attributes
    ----------
    topic : str
        The topic asked for.
    available : dict of str to str
        Every topic of the bag with its message type.
    """

    def __init__(self, topic: str, available: Mapping[str, str]) -> None:
        listing = ", ".join(f"{name} ({kind})" for name, kind in sorted(available.items()))
        super().__init__(f"topic {topic!r} is not in the bag; it has: {listing or 'no topics'}")
        self.topic = topic
        self.available = dict(available)


@dataclass(frozen=True)
class BagRobot:
    """The topics of one robot in a bag.

    Attributes
    ----------
    robot_id : str
        Robot id for the service (the namespace, made a slug).
    namespace : str
        ``robot1`` for ``/robot1/scan``; empty for top-level topics.
    scan : str or None
        LaserScan topic (None for a map-only robot).
    odom : str or None
        Odometry topic the scans take their pose from.
    tf : str or None
        TF topic, when there is no odometry topic.
    map : str or None
        OccupancyGrid topic of a map-only robot.
    """

    robot_id: str
    namespace: str
    scan: str | None = None
    odom: str | None = None
    tf: str | None = None
    map: str | None = None

    @property
    def topics(self) -> tuple[str, ...]:
        """The topics read for this robot."""
        return tuple(t for t in (self.scan, self.odom, self.tf, self.map) if t is not None)

    def tf_frames(self) -> tuple[set[str], set[str]]:
        """The odometry frame names and base frame names accepted on the TF topic."""
        ns = self.namespace
        prefixed = {f"{ns}/odom"}, {f"{ns}/{b}" for b in _BASE_FRAMES}
        plain = {"odom"}, set(_BASE_FRAMES)
        if not ns:
            return plain
        if self.tf is not None and self.tf.strip("/").startswith(f"{ns}/"):
            return prefixed[0] | plain[0], prefixed[1] | plain[1]
        return prefixed


@dataclass(frozen=True)
class BagItem:
    """One thing a bag gives a robot, in time order.

    Attributes
    ----------
    bag_time : float
        When the bag recorded the message, seconds (the bag's clock).
    frame : SensorFrame or None
        A scan with its odometry: ``t`` is seconds since the robot's first frame in this
        read, ``odom_pose`` relative to that first frame, ``true_pose`` None.
    grid : OccupancyGrid or None
        A map message.
    """

    bag_time: float
    frame: SensorFrame | None = None
    grid: OccupancyGrid | None = None


def bag_path(source: str | Path) -> Path:
    """The path ``rosbags`` opens: a ``.bag`` file, or a ROS 2 bag's folder.

    A ``.db3`` or ``.mcap`` file inside a ROS 2 bag folder stands for that folder.
    """
    path = Path(source)
    if path.is_file() and path.suffix in (".db3", ".mcap"):
        if (path.parent / "metadata.yaml").exists():
            return path.parent
        raise BagError(
            f"{path} has no metadata.yaml beside it: give the ROS 2 bag's folder "
            "(rosbags reads a bag with its metadata)"
        )
    return path


def is_bag(source: str | Path) -> bool:
    """Whether ``source`` looks like a ROS 1 bag file or a ROS 2 bag (folder or storage file)."""
    path = Path(source)
    if path.is_dir():
        return (path / "metadata.yaml").exists()
    return path.suffix in (".bag", ".db3", ".mcap")


def _reader(source: str | Path) -> Any:
    path = bag_path(source)
    try:
        # ROS 1 bags carry their message definitions; a ROS 2 bag may not, so its types
        # default to ROS 2 Humble's
        return AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
    except FileNotFoundError as exc:
        raise BagError(f"no bag at {path}") from exc
    except Exception as exc:  # rosbags' reader errors have no common base class
        raise BagError(f"{path} cannot be read as a bag: {exc}") from exc


def _open(reader: Any, path: Path) -> None:
    try:
        reader.open()
    except Exception as exc:  # see _reader
        raise BagError(f"{path} cannot be read as a bag: {exc}") from exc


def bag_topics(source: str | Path) -> dict[str, str]:
    """Every topic of a bag with its message type (``sensor_msgs/msg/LaserScan``, ...)."""
    reader = _reader(source)
    _open(reader, Path(source))
    try:
        return {name: info.msgtype or "?" for name, info in reader.topics.items()}
    finally:
        reader.close()


def bag_time_span(source: str | Path) -> tuple[float, float]:
    """First and last record time of a bag, seconds (the bag's clock)."""
    reader = _reader(source)
    _open(reader, Path(source))
    try:
        return reader.start_time * 1e-9, reader.end_time * 1e-9
    finally:
        reader.close()


def _split(topic: str) -> tuple[str, str]:
    """``/robot1/scan`` -> (``robot1``, ``scan``); ``/scan`` -> ("", ``scan``)."""
    parts = topic.strip("/").split("/")
    return "/".join(parts[:-1]), parts[-1]


def _slug(namespace: str, default: str) -> str:
    if not namespace:
        return default
    slug = re.sub(r"[^a-z0-9_-]+", "-", namespace.lower()).strip("-_")[:64]
    return slug or default


def _pick(candidates: Sequence[str], preferred: str, what: str, namespace: str) -> str | None:
    if not candidates:
        return None
    if len(candidates) == 1:
        return candidates[0]
    for topic in candidates:
        if _split(topic)[1] == preferred:
            return topic
    where = f"/{namespace}" if namespace else "the top level"
    raise BagError(
        f"{len(candidates)} {what} topics in {where} ({', '.join(sorted(candidates))}): "
        "name the one to use with --topics"
    )


def find_robots(
    topics: Mapping[str, str],
    selected: Sequence[str] | None = None,
    *,
    default_id: str = "robot",
) -> list[BagRobot]:
    """Group a bag's topics into robots, one per namespace.

    Parameters
    ----------
    topics : mapping of str to str
        Topic to message type, as :func:`bag_topics` gives.
    selected : sequence of str, optional
        Topics to use (scans, odometry, TF or maps); a namespace's odometry is still found
        when only its scan is named. By default every LaserScan topic makes a robot, and
        an OccupancyGrid topic makes one in a namespace without a scan.
    default_id : str
        Robot id of the top-level namespace.

    Returns
    -------
    list of BagRobot
        Sorted by namespace.

    Raises
    ------
    UnknownTopicError
        A selected topic is not in the bag (the message lists the bag's topics).
    BagError
        A selected topic of a type that cannot be replayed, a scan without odometry, or
        no robot at all.
    """
    chosen: set[str] | None = None
    if selected:
        chosen = set()
        for topic in selected:
            name = topic if topic.startswith("/") else f"/{topic}"
            if name not in topics:
                raise UnknownTopicError(topic, topics)
            if topics[name] not in (LASER_SCAN, ODOMETRY, OCCUPANCY_GRID, *_TF_TYPES):
                raise BagError(
                    f"topic {name} is {topics[name]}; replay reads {LASER_SCAN}, {ODOMETRY}, "
                    f"{TF_MESSAGE} and {OCCUPANCY_GRID}"
                )
            chosen.add(name)
    by_ns: dict[str, dict[str, list[str]]] = {}
    for topic, kind in topics.items():
        ns = _split(topic)[0]
        slot = by_ns.setdefault(ns, {LASER_SCAN: [], ODOMETRY: [], OCCUPANCY_GRID: []})
        if kind in slot:
            slot[kind].append(topic)
    tf_topics = {t for t, kind in topics.items() if kind in _TF_TYPES}
    robots = []
    for ns in sorted(by_ns):
        slot = by_ns[ns]
        scans, maps, odoms = slot[LASER_SCAN], slot[OCCUPANCY_GRID], slot[ODOMETRY]
        if chosen is not None:
            # the named scans and maps make the robots; odometry a robot's scan needs is
            # still found when none of its namespace is named
            scans = [t for t in scans if t in chosen]
            maps = [t for t in maps if t in chosen]
            odoms = [t for t in odoms if t in chosen] or odoms
            if not scans and not maps:
                continue
        scan = _pick(sorted(scans), "scan", "LaserScan", ns)
        robot_id = _slug(ns, default_id)
        if scan is not None:
            odom = _pick(sorted(odoms), "odom", "Odometry", ns)
            tf = None
            if odom is None:
                own = [t for t in (f"/{ns}/tf" if ns else "/tf", "/tf") if t in tf_topics]
                if chosen is not None:
                    own = [t for t in own if t in chosen] or own
                tf = own[0] if own else None
            if odom is None and tf is None:
                raise BagError(
                    f"no odometry for {scan}: the bag has no {ODOMETRY} topic in "
                    f"{'/' + ns if ns else 'the top level'} and no /tf"
                )
            robots.append(BagRobot(robot_id, ns, scan=scan, odom=odom, tf=tf))
        elif maps:
            robots.append(
                BagRobot(robot_id, ns, map=_pick(sorted(maps), "map", "OccupancyGrid", ns))
            )
    if not robots:
        listing = ", ".join(f"{t} ({k})" for t, k in sorted(topics.items()))
        raise BagError(
            f"no robot in the bag: it needs a {LASER_SCAN} topic with odometry, or a "
            f"{OCCUPANCY_GRID} topic; it has: {listing or 'no topics'}"
        )
    return robots


def _stamp(msg: Any, bag_ns: int) -> float:
    """The header stamp, seconds; the record time when the stamp is zero."""
    stamp = msg.header.stamp
    value = float(stamp.sec) + 1e-9 * float(stamp.nanosec)
    return value if value > 0 else bag_ns * 1e-9


def _yaw(q: Any) -> float:
    """Yaw of a quaternion (rotation about z), radians."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def scan_spec(msg: Any, max_range: float) -> SonarRingSpec:
    """The beam geometry of a LaserScan message as a ring for the mapper.

    Parameters
    ----------
    msg : sensor_msgs/LaserScan
    max_range : float
        Readings beyond it count as "no echo", metres (the scan's own ``range_max`` when
        that is shorter).

    Returns
    -------
    SonarRingSpec
        Beam k at ``angle_min + k * angle_increment``, a cone as wide as the spacing.
    """
    n = len(msg.ranges)
    if n == 0:
        raise BagError("a LaserScan message has no ranges")
    angles = np.array(
        [normalize_angle(msg.angle_min + k * msg.angle_increment) for k in range(n)],
        dtype=np.float64,
    )
    top = float(msg.range_max) if math.isfinite(msg.range_max) and msg.range_max > 0 else max_range
    return SonarRingSpec(
        angles=angles,
        offsets=np.zeros((n, 2)),
        cone_width=abs(float(msg.angle_increment)) or 0.01,
        min_range=max(float(msg.range_min), 0.0),
        max_range=min(top, max_range),
    )


def _ranges(msg: Any, spec: SonarRingSpec) -> NDArray[np.float64]:
    """REP 117: +inf is no return (-> max range), NaN, -inf and too-short readings are
    dropouts (NaN); anything at or past the limit is no echo."""
    r = np.asarray(msg.ranges, dtype=np.float64).copy()
    out = np.where(np.isposinf(r) | (r >= spec.max_range), spec.max_range, r)
    out[~np.isfinite(r) & ~np.isposinf(r)] = np.nan
    out[np.isfinite(r) & (r < max(spec.min_range, 1e-6))] = np.nan
    return out


def grid_from_message(msg: Any) -> OccupancyGrid:
    """A ``nav_msgs/OccupancyGrid`` message as the wire grid (same row order and values).

    Values outside -1..100 become unknown; the origin's yaw comes from its quaternion.
    """
    info = msg.info
    data = np.asarray(msg.data, dtype=np.int16)
    if data.size != int(info.width) * int(info.height):
        raise BagError(
            f"an OccupancyGrid message has {data.size} cells for {info.width} x {info.height}"
        )
    cells = data.reshape(int(info.height), int(info.width))
    cells = np.where((cells < -1) | (cells > 100), -1, cells).astype(np.int8)
    origin = Pose2D(
        x=float(info.origin.position.x),
        y=float(info.origin.position.y),
        theta=normalize_angle(_yaw(info.origin.orientation)),
    )
    return OccupancyGrid.from_array(cells, float(info.resolution), origin)


def _interpolate(
    a: tuple[float, NDArray[np.float64]], b: tuple[float, NDArray[np.float64]], t: float
) -> NDArray[np.float64]:
    (ta, pa), (tb, pb) = a, b
    w = 0.0 if tb <= ta else min(max((t - ta) / (tb - ta), 0.0), 1.0)
    out = pa + w * (pb - pa)
    out[2] = normalize_angle(pa[2] + w * normalize_angle(pb[2] - pa[2]))
    return out


def _relative(base: NDArray[np.float64], pose: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = math.cos(base[2]), math.sin(base[2])
    dx, dy = pose[0] - base[0], pose[1] - base[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, normalize_angle(pose[2] - base[2])])


class _ScanFrames:
    """Pairs scans with the odometry around their stamps and yields frames in scan order."""

    def __init__(self, robot: BagRobot, max_range: float) -> None:
        self.robot = robot
        self.max_range = max_range
        self.spec: SonarRingSpec | None = None
        self.pending: list[tuple[float, float, NDArray[np.float64]]] = []
        self.before: tuple[float, NDArray[np.float64]] | None = None
        self.base: NDArray[np.float64] | None = None
        self.t0 = 0.0

    def scan(self, msg: Any, bag_ns: int) -> None:
        if self.spec is None:
            self.spec = scan_spec(msg, self.max_range)
        elif len(msg.ranges) != self.spec.count:
            raise BagError(
                f"{self.robot.scan}: a scan has {len(msg.ranges)} beams, the first had "
                f"{self.spec.count}"
            )
        self.pending.append((_stamp(msg, bag_ns), bag_ns * 1e-9, _ranges(msg, self.spec)))

    def odometry(self, t: float, pose: NDArray[np.float64]) -> Iterator[BagItem]:
        if self.before is not None and t < self.before[0]:
            return  # out of order: keep the newer pose
        after = (t, pose)
        keep = []
        for stamp, bag_time, ranges in self.pending:
            if stamp > t:
                keep.append((stamp, bag_time, ranges))
            elif self.before is not None:
                yield self._frame(stamp, bag_time, ranges, _interpolate(self.before, after, stamp))
            elif stamp == t:
                yield self._frame(stamp, bag_time, ranges, pose.copy())
            # else: a scan before the first odometry pose has no pose, and is dropped
        self.pending = keep
        self.before = after

    def finish(self) -> Iterator[BagItem]:
        if self.before is None:
            return
        for stamp, bag_time, ranges in self.pending:
            if stamp - self.before[0] <= _ODOM_WAIT:
                yield self._frame(stamp, bag_time, ranges, self.before[1].copy())
        self.pending = []

    def _frame(
        self, stamp: float, bag_time: float, ranges: NDArray[np.float64], pose: NDArray[np.float64]
    ) -> BagItem:
        assert self.spec is not None
        if self.base is None:
            self.base, self.t0 = pose.copy(), stamp
        frame = SensorFrame(
            t=max(0.0, stamp - self.t0),
            odom_pose=_relative(self.base, pose),
            ranges=ranges,
            sonar=self.spec,
        )
        return BagItem(bag_time=bag_time, frame=frame)


def _tf_pose(msg: Any, parents: set[str], children: set[str]) -> tuple[float, Any] | None:
    for transform in msg.transforms:
        parent = transform.header.frame_id.strip("/")
        child = transform.child_frame_id.strip("/")
        if parent in parents and child in children:
            return _stamp(transform, 0), transform.transform
    return None


def bag_items(
    source: str | Path,
    robot: BagRobot,
    *,
    start: float | None = None,
    stop: float | None = None,
    max_range: float = 8.0,
) -> Iterator[BagItem]:
    """Read one robot's frames (scan robots) or grids (map robots) from a bag.

    Parameters
    ----------
    source : str or Path
        The bag (see :func:`bag_path`).
    robot : BagRobot
        From :func:`find_robots`.
    start, stop : float, optional
        Only records in [start, stop), seconds on the bag's clock (a time window).
    max_range : float
        Scan readings beyond it are "no echo", metres.

    Yields
    ------
    BagItem
        In record order; the first frame of the read is the robot's origin.

    Raises
    ------
    BagError
        A message that cannot be decoded or scans whose beam count changes.
    """
    reader = _reader(source)
    path = bag_path(source)
    _open(reader, path)
    try:
        connections = [c for c in reader.connections if c.topic in robot.topics]
        if not connections:
            raise BagError(f"none of {', '.join(robot.topics)} is in {path}")
        frames = _ScanFrames(robot, max_range)
        parents, children = robot.tf_frames()
        start_ns = None if start is None else round(start * 1e9)
        stop_ns = None if stop is None else round(stop * 1e9)
        for connection, bag_ns, raw in reader.messages(connections, start=start_ns, stop=stop_ns):
            try:
                msg = reader.deserialize(raw, connection.msgtype)
            except Exception as exc:  # rosbags raises its own, unrelated error types
                raise BagError(
                    f"{connection.topic}: a {connection.msgtype} message at "
                    f"{bag_ns * 1e-9:.3f} s cannot be decoded: {exc}"
                ) from exc
            topic = connection.topic
            if topic == robot.map:
                yield BagItem(bag_time=bag_ns * 1e-9, grid=grid_from_message(msg))
            elif topic == robot.scan:
                frames.scan(msg, bag_ns)
            elif topic == robot.odom:
                p = msg.pose.pose
                pose = np.array([p.position.x, p.position.y, _yaw(p.orientation)])
                yield from frames.odometry(_stamp(msg, bag_ns), pose)
            elif topic == robot.tf:
                found = _tf_pose(msg, parents, children)
                if found is not None:
                    t, tr = found
                    pose = np.array([tr.translation.x, tr.translation.y, _yaw(tr.rotation)])
                    yield from frames.odometry(t if t > 0 else bag_ns * 1e-9, pose)
        yield from frames.finish()
    finally:
        reader.close()
