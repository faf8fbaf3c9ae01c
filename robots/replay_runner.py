"""Replays recorded robots (a CARMEN log or a ROS bag) through the mapper and posts their maps.

A source becomes a :class:`ReplayPlan`: one :class:`ReplayStream` per robot, each a
time-ordered sequence of laser frames (mapped on line by :class:`robots.mapper.RobotMapper`)
or of occupancy grids (posted as grid-only maps). One recording can be several robots: its
time is split into windows, and each window's robot starts in its own frame with its own raw
odometry (the log's corrected poses are only ``true_pose``, never mapped from).

Snapshots are numbered by the replay itself (snapshot k is made at ``k * period`` seconds of
the robot's time, and one more at its end), so a second run of the same source makes the same
snapshots with the same seqs: :func:`run_replay` reads each robot's stored seq first and skips
those already stored, and a resumed run posts nothing twice.
"""

from __future__ import annotations

import heapq
import math
import re
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from robots.client import MapClient, PostResult, ServiceUnavailableError
from robots.errors import RobotsError
from robots.mapper import MapperConfig, RobotMapper
from robots.replay import carmen_frames, read_carmen_log, time_windows
from robots.rosbag_source import (
    BagRobot,
    bag_items,
    bag_path,
    bag_time_span,
    bag_topics,
    find_robots,
    is_bag,
)
from robots.types import SensorFrame
from schemas import OccupancyGrid, RobotMap

__all__ = [
    "ReplayError",
    "ReplayItem",
    "ReplayPlan",
    "ReplayStream",
    "RobotReplay",
    "bag_plan",
    "carmen_plan",
    "grid_only_map",
    "open_replay",
    "robot_id_from",
    "run_replay",
]


class ReplayError(RobotsError):
    """A source cannot be replayed as asked (the message says why)."""


@dataclass(frozen=True)
class ReplayItem:
    """One frame or grid of a robot, at ``clock`` seconds of the replay (common to all robots)."""

    clock: float
    frame: SensorFrame | None = None
    grid: OccupancyGrid | None = None


@dataclass(frozen=True)
class ReplayStream:
    """One recorded robot.

    Attributes
    ----------
    robot_id : str
    kind : {"scan", "map"}
        Laser frames to map, or grids to post as they come.
    source : str
        What it is read from (topics, or a log's time window).
    items : callable
        Returns a fresh iterator of :class:`ReplayItem`, in clock order.
    """

    robot_id: str
    kind: Literal["scan", "map"]
    source: str
    items: Callable[[], Iterator[ReplayItem]]


@dataclass(frozen=True)
class ReplayPlan:
    """The robots of one source.

    Attributes
    ----------
    description : str
    streams : list of ReplayStream
    duration : float
        Seconds of replay clock (robots of time windows run side by side).
    recorded : float
        Seconds of recording the robots cover together.
    """

    description: str
    streams: list[ReplayStream]
    duration: float
    recorded: float


@dataclass
class RobotReplay:
    """What happened to one robot.

    Attributes
    ----------
    robot_id, source : str
    frames, grids : int
        Laser frames mapped and grids received.
    posted, skipped, failed : int
        Snapshots posted, skipped because the service already had their seq, and not
        posted because the service was unreachable.
    stored_seq : int or None
        The robot's seq on the service before the replay.
    last_seq : int or None
        Seq of the last snapshot made.
    merged_version : int or None
        ``merged_version`` of the last accepted post.
    nodes, links : int
        Size of the robot's landmark graph at the end (0 for grid-only robots).
    distance : float
        Metres driven by odometry.
    """

    robot_id: str
    source: str
    frames: int = 0
    grids: int = 0
    posted: int = 0
    skipped: int = 0
    failed: int = 0
    stored_seq: int | None = None
    last_seq: int | None = None
    merged_version: int | None = None
    nodes: int = 0
    links: int = 0
    distance: float = 0.0
    errors: list[str] = field(default_factory=list)


def robot_id_from(name: str, default: str = "robot") -> str:
    """A valid robot id (lower-case letters, digits, ``-``, ``_``) from a file or namespace."""
    slug = re.sub(r"[^a-z0-9_-]+", "-", name.lower()).strip("-_")[:56]
    return slug or default


def grid_only_map(
    robot_id: str, seq: int, grid: OccupancyGrid, *, stamp: float = 0.0, frame_id: str = "map"
) -> RobotMap:
    """A RobotMap with a grid and no graph: the service derives the topology from the grid."""
    return RobotMap(
        robot_id=robot_id,
        seq=seq,
        stamp=max(0.0, stamp),
        frame_id=frame_id,
        heading_reference="odometry",
        grid=grid,
        topology_source="grid",
    )


def _window_ids(prefix: str, count: int) -> list[str]:
    return [prefix] if count == 1 else [f"{prefix}-{k + 1}" for k in range(count)]


def carmen_plan(
    path: str | Path,
    *,
    robots: int = 1,
    prefix: str | None = None,
    max_range: float = 8.0,
) -> ReplayPlan:
    """A CARMEN log as ``robots`` robots, one per disjoint time window of its scans.

    Parameters
    ----------
    path : str or Path
    robots : int
        Number of windows (see :func:`robots.replay.time_windows`).
    prefix : str, optional
        Robot id (``prefix-1``, ``prefix-2``, ... for several); the file name by default.
    max_range : float
        Laser readings beyond it are "no echo", metres.
    """
    source = Path(path)
    log = read_carmen_log(source)
    if not log.lasers:
        raise ReplayError(f"{source} has no FLASER or ROBOTLASER1 records to replay")
    windows = time_windows(log, robots)
    ids = _window_ids(prefix or robot_id_from(source.stem.split(".")[0]), robots)
    streams = []
    for robot_id, (start, end) in zip(ids, windows, strict=True):

        def items(start: float = start, end: float = end) -> Iterator[ReplayItem]:
            for frame in carmen_frames(log, start=start, end=end, max_range=max_range):
                yield ReplayItem(clock=frame.t, frame=frame)

        span = f"{source.name} {start - windows[0][0]:.0f}-{end - windows[0][0]:.0f} s"
        streams.append(ReplayStream(robot_id, "scan", span, items))
    duration = max(end - start for start, end in windows)
    recorded = windows[-1][1] - windows[0][0]
    return ReplayPlan(f"CARMEN log {source.name}", streams, duration, recorded)


def bag_plan(
    path: str | Path,
    *,
    robots: int | None = None,
    topics: Sequence[str] | None = None,
    prefix: str | None = None,
    max_range: float = 8.0,
) -> ReplayPlan:
    """A ROS 1 or ROS 2 bag as its robots (one per namespace), or one robot as time windows.

    Parameters
    ----------
    path : str or Path
    robots : int, optional
        Split a one-robot bag into this many time windows.
    topics : sequence of str, optional
        The topics to replay (see :func:`robots.rosbag_source.find_robots`).
    prefix : str, optional
        Robot id of top-level topics; the bag's name by default.
    max_range : float
        Laser readings beyond it are "no echo", metres.

    Raises
    ------
    robots.rosbag_source.UnknownTopicError
        A topic of ``topics`` is not in the bag.
    ReplayError
        ``robots`` > 1 for a bag with several robots.
    """
    source = bag_path(path)
    default = prefix or robot_id_from(source.stem)
    found = find_robots(bag_topics(source), topics, default_id=default)
    t0, t1 = bag_time_span(source)
    t1 += 1e-6
    count = robots or 1
    if count > 1 and len(found) > 1:
        names = ", ".join(r.robot_id for r in found)
        raise ReplayError(
            f"--robots {count} splits a one-robot recording, but {source.name} has "
            f"{len(found)} robots ({names}); use --topics to pick one"
        )
    streams = []
    if count > 1:
        robot = found[0]
        length = (t1 - t0) / count
        for k, robot_id in enumerate(_window_ids(robot.robot_id, count)):
            start = t0 + k * length

            def window(start: float = start, stop: float = start + length) -> Iterator[ReplayItem]:
                for item in bag_items(source, robot, start=start, stop=stop, max_range=max_range):
                    yield ReplayItem(item.bag_time - start, item.frame, item.grid)

            span = f"{' + '.join(robot.topics)} {k * length:.0f}-{(k + 1) * length:.0f} s"
            streams.append(ReplayStream(robot_id, "map" if robot.map else "scan", span, window))
        duration = length
    else:
        for robot in found:

            def items(robot: BagRobot = robot) -> Iterator[ReplayItem]:
                for item in bag_items(source, robot, max_range=max_range):
                    yield ReplayItem(item.bag_time - t0, item.frame, item.grid)

            kind: Literal["scan", "map"] = "map" if robot.map else "scan"
            streams.append(ReplayStream(robot.robot_id, kind, " + ".join(robot.topics), items))
        duration = t1 - t0
    flavour = "ROS 1 bag" if source.suffix == ".bag" else "ROS 2 bag"
    return ReplayPlan(f"{flavour} {source.name}", streams, duration, t1 - t0)


def open_replay(
    source: str | Path,
    *,
    robots: int | None = None,
    topics: Sequence[str] | None = None,
    prefix: str | None = None,
    max_range: float = 8.0,
) -> ReplayPlan:
    """The plan of a bag (``.bag``, a ROS 2 bag folder or its storage file) or a CARMEN log."""
    path = Path(source)
    if not path.exists():
        raise ReplayError(f"no such file or folder: {path}")
    if robots is not None and robots < 1:
        raise ReplayError(f"--robots must be at least 1, got {robots}")
    if is_bag(path):
        return bag_plan(path, robots=robots, topics=topics, prefix=prefix, max_range=max_range)
    if path.is_dir():
        raise ReplayError(f"{path} is a folder without metadata.yaml: not a ROS 2 bag")
    if topics:
        raise ReplayError("--topics applies to bags; a CARMEN log has no topics")
    return carmen_plan(path, robots=robots or 1, prefix=prefix, max_range=max_range)


class _Robot:
    """One robot's mapper (or latest grid) and its snapshot schedule."""

    def __init__(
        self, stream: ReplayStream, stored: int | None, period: float, config: MapperConfig
    ) -> None:
        self.stream = stream
        self.result = RobotReplay(stream.robot_id, stream.source, stored_seq=stored)
        self.mapper = RobotMapper(stream.robot_id, config) if stream.kind == "scan" else None
        self.grid: OccupancyGrid | None = None
        self.grid_posted = True
        self.seq = 0
        self.t0: float | None = None
        self.t = 0.0
        # a scan robot's first snapshot after one period; a map robot's at its first grid
        self.next_due = period if self.mapper is not None else 0.0

    def advance(self, clock: float) -> None:
        if self.t0 is None:
            self.t0 = clock
        self.t = clock - self.t0


def run_replay(
    plan: ReplayPlan,
    client: MapClient,
    *,
    period: float = 5.0,
    speedup: float = 0.0,
    mapper_config: MapperConfig | None = None,
    progress: Callable[[float, RobotReplay], None] | None = None,
    sleep: Callable[[float], None] = time.sleep,
    wall_clock: Callable[[], float] = time.perf_counter,
) -> list[RobotReplay]:
    """Replay every robot of a plan together and post their snapshots.

    Parameters
    ----------
    plan : ReplayPlan
    client : MapClient
        Where the snapshots go (its space).
    period : float
        Seconds of a robot's time between snapshots; one more is posted at its end.
    speedup : float
        Replay seconds per wall second; 0 replays as fast as the mapper runs.
    mapper_config : MapperConfig, optional
        For every scan robot (no compass: laser logs and bags carry none).
    progress : callable, optional
        ``progress(clock, robot)`` after each item.
    sleep, wall_clock : callable
        For the pacing (tests pass fakes).

    Returns
    -------
    list of RobotReplay
        In the plan's order.

    Raises
    ------
    robots.client.ServiceRefusedError
        The service refused a snapshot (4xx): the replay stops.
    """
    if period <= 0 or speedup < 0 or not math.isfinite(speedup):
        raise ReplayError(f"period must be > 0 and speedup >= 0, got {period} and {speedup}")
    config = mapper_config or MapperConfig(use_compass=False)
    stored = client.stored_seqs()
    robots = [_Robot(s, stored.get(s.robot_id), period, config) for s in plan.streams]

    def post(robot: _Robot, make: Callable[[int], RobotMap]) -> None:
        robot.seq += 1
        robot.result.last_seq = robot.seq
        if robot.result.stored_seq is not None and robot.seq <= robot.result.stored_seq:
            robot.result.skipped += 1
            if robot.mapper is not None:
                robot.mapper.flush_grid()  # the same state as a run that made the snapshot
            return
        try:
            answer: PostResult = client.post_map(make(robot.seq))
        except ServiceUnavailableError as exc:
            robot.result.failed += 1
            robot.result.errors.append(str(exc))
            return
        robot.result.posted += 1
        robot.result.merged_version = answer.body.get("merged_version")

    def snapshot(robot: _Robot) -> Callable[[int], RobotMap]:
        if robot.mapper is not None:
            mapper = robot.mapper
            return lambda seq: mapper.snapshot(seq, robot.t)
        grid = robot.grid
        assert grid is not None
        robot.grid_posted = True
        return lambda seq: grid_only_map(robot.stream.robot_id, seq, grid, stamp=robot.t)

    def tagged(index: int, stream: ReplayStream) -> Iterable[tuple[float, int, ReplayItem]]:
        for item in stream.items():
            yield item.clock, index, item

    wall0 = wall_clock()
    merged = heapq.merge(
        *(tagged(i, s) for i, s in enumerate(plan.streams)), key=lambda entry: entry[:2]
    )
    for clock, index, item in merged:
        robot = robots[index]
        if speedup > 0:
            ahead = clock / speedup - (wall_clock() - wall0)
            if ahead > 0:
                sleep(ahead)
        robot.advance(clock)
        if item.frame is not None and robot.mapper is not None:
            robot.mapper.process(item.frame)
            robot.result.frames += 1
        if item.grid is not None:
            robot.grid = item.grid
            robot.grid_posted = False
            robot.result.grids += 1
        fresh = robot.mapper is not None or not robot.grid_posted
        if fresh and robot.t >= robot.next_due:
            post(robot, snapshot(robot))
            robot.next_due = robot.t + period
        if progress is not None:
            progress(clock, robot.result)
    for robot in robots:
        if robot.mapper is not None and robot.mapper.frames > 0:
            post(robot, snapshot(robot))
            robot.result.nodes = len(robot.mapper.topo.nodes)
            robot.result.links = len(robot.mapper.topo.links)
            robot.result.distance = robot.mapper.distance
        elif robot.mapper is None and robot.grid is not None and not robot.grid_posted:
            post(robot, snapshot(robot))
    return [robot.result for robot in robots]
