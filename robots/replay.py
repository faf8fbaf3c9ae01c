"""CARMEN log files (ODOM, FLASER, ROBOTLASER1 records) and their replay as sensor frames.

Format (CARMEN, as in ``../shared/data/logs/intel.gfs.log``)::

    ODOM x y theta tv rv accel timestamp host logger_timestamp
    FLASER n r1 .. rn x y theta odom_x odom_y odom_theta timestamp host logger_timestamp
    ROBOTLASER1 laser_type start_angle fov angular_resolution max_range accuracy
        remission_mode n r1 .. rn m e1 .. em laser_x laser_y laser_theta robot_x robot_y
        robot_theta tv rv forward_safety_dist side_safety_dist turn_axis timestamp host
        logger_timestamp

(one line per record). A ROBOTLASER1 record carries one robot pose (``robot_*``, the pose
the logger had: odometry in a raw log, corrected in a corrected one) and the laser's own
pose in the same frame, which gives the laser's mounting on the robot.

Other record types (``NEFF``, ``PARAM``, ...) and ``#`` comments are skipped and counted.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from robots.errors import RobotsError
from robots.types import SensorFrame, SonarRingSpec
from schemas import normalize_angle
from schemas.geometry import relative_many

__all__ = [
    "CARMEN_NO_RETURN",
    "CarmenLog",
    "CarmenLogError",
    "LaserRecord",
    "OdomRecord",
    "RobotLaserInfo",
    "carmen_frames",
    "generate_carmen_log",
    "laser_spec",
    "parse_carmen_log",
    "read_carmen_log",
    "time_windows",
    "write_carmen_log",
]

CARMEN_NO_RETURN = 81.83
"""Range the Intel log writes for a beam without a return, metres (../shared/data/README.md)."""


class CarmenLogError(RobotsError):
    """A line of a CARMEN log is malformed (the message gives the line number)."""


@dataclass(frozen=True)
class OdomRecord:
    """An ``ODOM`` line: raw wheel odometry (x m, y m, theta rad, tv m/s, rv rad/s, accel)."""

    x: float
    y: float
    theta: float
    tv: float
    rv: float
    accel: float
    timestamp: float
    host: str = "host"
    logger_timestamp: float = 0.0


@dataclass(frozen=True)
class RobotLaserInfo:
    """The fields a ``ROBOTLASER1`` line has beyond a FLASER line.

    Attributes
    ----------
    laser_type, remission_mode : int
    start_angle, field_of_view, angular_resolution : float
        Beam 0's direction in the laser frame, the full angle covered and the beam
        spacing, radians.
    max_range, accuracy : float
        Metres.
    remissions : tuple of float
        One per beam, or none.
    laser_x, laser_y, laser_theta : float
        Pose of the laser, in the frame of the record's robot pose.
    tv, rv : float
        Translational (m/s) and rotational (rad/s) velocity.
    forward_safety_dist, side_safety_dist, turn_axis : float
    """

    laser_type: int
    start_angle: float
    field_of_view: float
    angular_resolution: float
    max_range: float
    accuracy: float
    remission_mode: int
    remissions: tuple[float, ...]
    laser_x: float
    laser_y: float
    laser_theta: float
    tv: float = 0.0
    rv: float = 0.0
    forward_safety_dist: float = 0.0
    side_safety_dist: float = 0.0
    turn_axis: float = 0.0


@dataclass(frozen=True)
class LaserRecord:
    """A ``FLASER`` or ``ROBOTLASER1`` line: a laser scan with the poses the log gives.

    Attributes
    ----------
    ranges : ndarray of shape (n,), float
        Metres, beam 0 at -90 degrees (right), one degree apart, counter-clockwise.
    x, y, theta : float
        Pose of the scan (in the Intel log: the corrected, GMapping pose).
    odom_x, odom_y, odom_theta : float
        The odometry pose written with the scan (a ROBOTLASER1 line has one robot pose:
        it is both ``x, y, theta`` and ``odom_*``).
    robotlaser : RobotLaserInfo or None
        The extra fields of a ROBOTLASER1 line; None for FLASER.
    """

    ranges: NDArray[np.float64]
    x: float
    y: float
    theta: float
    odom_x: float
    odom_y: float
    odom_theta: float
    timestamp: float
    host: str = "host"
    logger_timestamp: float = 0.0
    robotlaser: RobotLaserInfo | None = None


@dataclass
class CarmenLog:
    """The records of one log, in file order per type."""

    odometry: list[OdomRecord] = field(default_factory=list)
    lasers: list[LaserRecord] = field(default_factory=list)
    skipped: int = 0
    """Lines of other record types and comments."""


def _floats(parts: Sequence[str], lineno: int, what: str) -> list[float]:
    try:
        values = [float(p) for p in parts]
    except ValueError as exc:
        raise CarmenLogError(f"line {lineno}: {what}: {exc}") from None
    if not all(math.isfinite(v) for v in values):
        raise CarmenLogError(f"line {lineno}: {what}: a value is not finite")
    return values


def _count(parts: Sequence[str], index: int, lineno: int, what: str) -> int:
    if index >= len(parts):
        raise CarmenLogError(f"line {lineno}: ROBOTLASER1 ends before its {what}")
    try:
        n = int(parts[index])
    except ValueError:
        raise CarmenLogError(f"line {lineno}: ROBOTLASER1 {what} {parts[index]!r}") from None
    if n < 0:
        raise CarmenLogError(f"line {lineno}: ROBOTLASER1 {what} {n} is negative")
    return n


def _robotlaser(parts: Sequence[str], lineno: int) -> LaserRecord:
    """One ROBOTLASER1 line (split), as a laser record; see the module docstring."""
    if len(parts) < 9:
        raise CarmenLogError(
            f"line {lineno}: ROBOTLASER1 needs at least 8 fields before the ranges, "
            f"got {len(parts) - 1}"
        )
    config = _floats(parts[1:8], lineno, "ROBOTLASER1 laser config")
    n = _count(parts, 8, lineno, "beam count")
    if n < 1:
        raise CarmenLogError(f"line {lineno}: ROBOTLASER1 with no beams")
    m = _count(parts, 9 + n, lineno, "remission count")
    expected = 24 + n + m
    if len(parts) != expected:
        raise CarmenLogError(
            f"line {lineno}: ROBOTLASER1 with {n} beams and {m} remissions needs {expected} "
            f"fields, got {len(parts)}"
        )
    ranges = np.array(_floats(parts[9 : 9 + n], lineno, "ROBOTLASER1 ranges"))
    remissions = tuple(_floats(parts[10 + n : 10 + n + m], lineno, "ROBOTLASER1 remissions"))
    k = 10 + n + m
    lx, ly, lth, rx, ry, rth, tv, rv, fwd, side, axis, ts = _floats(
        parts[k : k + 12], lineno, "ROBOTLASER1 poses"
    )
    (lts,) = _floats(parts[k + 13 : k + 14], lineno, "ROBOTLASER1 logger_timestamp")
    if config[0] != int(config[0]) or config[6] != int(config[6]):
        raise CarmenLogError(f"line {lineno}: ROBOTLASER1 laser_type and remission_mode are ints")
    info = RobotLaserInfo(
        laser_type=int(config[0]),
        start_angle=config[1],
        field_of_view=config[2],
        angular_resolution=config[3],
        max_range=config[4],
        accuracy=config[5],
        remission_mode=int(config[6]),
        remissions=remissions,
        laser_x=lx,
        laser_y=ly,
        laser_theta=lth,
        tv=tv,
        rv=rv,
        forward_safety_dist=fwd,
        side_safety_dist=side,
        turn_axis=axis,
    )
    return LaserRecord(ranges, rx, ry, rth, rx, ry, rth, ts, parts[k + 12], lts, info)


def parse_carmen_log(text: str) -> CarmenLog:
    """Parse the ODOM, FLASER and ROBOTLASER1 records of a CARMEN log.

    Parameters
    ----------
    text : str
        The whole file.

    Returns
    -------
    CarmenLog

    Raises
    ------
    CarmenLogError
        A record with missing or non-numeric fields (the message gives the line number).
    """
    log = CarmenLog()
    for lineno, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            if parts:
                log.skipped += 1
            continue
        kind = parts[0]
        if kind == "ODOM":
            if len(parts) != 10:
                raise CarmenLogError(
                    f"line {lineno}: ODOM needs 9 fields after the tag, got {len(parts) - 1}"
                )
            x, y, th, tv, rv, acc, ts = _floats(parts[1:8], lineno, "ODOM")
            (lts,) = _floats(parts[9:10], lineno, "ODOM logger_timestamp")
            log.odometry.append(OdomRecord(x, y, th, tv, rv, acc, ts, parts[8], lts))
        elif kind == "FLASER":
            if len(parts) < 2:
                raise CarmenLogError(f"line {lineno}: FLASER without a beam count")
            try:
                n = int(parts[1])
            except ValueError:
                raise CarmenLogError(f"line {lineno}: FLASER beam count {parts[1]!r}") from None
            if n < 1 or len(parts) != 2 + n + 9:
                raise CarmenLogError(
                    f"line {lineno}: FLASER with {n} beams needs {2 + n + 9} fields, "
                    f"got {len(parts)}"
                )
            ranges = np.array(_floats(parts[2 : 2 + n], lineno, "FLASER ranges"))
            x, y, th, ox, oy, oth, ts = _floats(parts[2 + n : 9 + n], lineno, "FLASER pose")
            (lts,) = _floats(parts[10 + n : 11 + n], lineno, "FLASER logger_timestamp")
            log.lasers.append(LaserRecord(ranges, x, y, th, ox, oy, oth, ts, parts[9 + n], lts))
        elif kind == "ROBOTLASER1":
            log.lasers.append(_robotlaser(parts, lineno))
        else:
            log.skipped += 1
    return log


def _g(v: float) -> str:
    """Shortest text that parses back to the same float ("0.600266", "0", "1e-07")."""
    text = repr(float(v))
    return text[:-2] if text.endswith(".0") else text


def _robotlaser_line(s: LaserRecord, info: RobotLaserInfo) -> str:
    head = [info.start_angle, info.field_of_view, info.angular_resolution, info.max_range]
    tail = [info.laser_x, info.laser_y, info.laser_theta, s.x, s.y, s.theta, info.tv, info.rv]
    tail += [info.forward_safety_dist, info.side_safety_dist, info.turn_axis, s.timestamp]
    return " ".join(
        [
            f"ROBOTLASER1 {info.laser_type}",
            *(_g(v) for v in head),
            _g(info.accuracy),
            str(info.remission_mode),
            str(s.ranges.shape[0]),
            *(_g(float(r)) for r in s.ranges),
            str(len(info.remissions)),
            *(_g(v) for v in info.remissions),
            *(_g(v) for v in tail),
            s.host,
            _g(s.logger_timestamp),
        ]
    )


def generate_carmen_log(log: CarmenLog) -> str:
    """Write the records of a log as CARMEN text, ODOM and laser lines merged in time order.

    A laser record with ``robotlaser`` set is written as ROBOTLASER1 (its ``x, y, theta``
    as the robot pose), any other as FLASER.

    Every value is written as the shortest text that parses back to the same float, so
    parse and generate round-trip exactly both ways.
    """
    lines: list[tuple[float, int, str]] = []
    for k, o in enumerate(log.odometry):
        fields = [o.x, o.y, o.theta, o.tv, o.rv, o.accel, o.timestamp]
        text = "ODOM " + " ".join(_g(v) for v in fields) + f" {o.host} {_g(o.logger_timestamp)}"
        lines.append((o.timestamp, 2 * k, text))
    for k, s in enumerate(log.lasers):
        if s.robotlaser is not None:
            lines.append((s.timestamp, 2 * k + 1, _robotlaser_line(s, s.robotlaser)))
            continue
        pose = [s.x, s.y, s.theta, s.odom_x, s.odom_y, s.odom_theta, s.timestamp]
        text = (
            f"FLASER {s.ranges.shape[0]} "
            + " ".join(_g(float(r)) for r in s.ranges)
            + " "
            + " ".join(_g(v) for v in pose)
            + f" {s.host} {_g(s.logger_timestamp)}"
        )
        lines.append((s.timestamp, 2 * k + 1, text))
    lines.sort(key=lambda item: (item[0], item[1]))
    return "".join(text + "\n" for _, _, text in lines)


def read_carmen_log(path: str | Path) -> CarmenLog:
    """Read and parse a CARMEN log file."""
    return parse_carmen_log(Path(path).read_text(encoding="utf-8", errors="replace"))


def write_carmen_log(log: CarmenLog, path: str | Path) -> None:
    """Write a log as a CARMEN file."""
    Path(path).write_text(generate_carmen_log(log), encoding="utf-8")


def laser_spec(
    beams: int = 180,
    max_range: float = 8.0,
    *,
    start_angle: float | None = None,
    increment: float | None = None,
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> SonarRingSpec:
    """A planar laser as a ring of beams, for the mapper.

    Parameters
    ----------
    beams : int
        Beam count.
    max_range : float
        Readings at or beyond it (and no-return readings) count as "no echo", metres. The
        Intel log's laser reaches far farther; 8 m keeps grid updates local.
    start_angle, increment : float, optional
        Direction of beam 0 in the laser frame and the spacing, radians; by default
        FLASER's: -90 degrees and 180 / ``beams`` degrees, so beam k points at
        -90 + k * 180 / beams degrees.
    mount : tuple of float
        Pose of the laser on the robot (x m, y m, yaw rad).

    Returns
    -------
    SonarRingSpec
        A cone as wide as the beam spacing, min range 0.02 m.
    """
    step = math.pi / beams if increment is None else float(increment)
    first = -math.pi / 2 if start_angle is None else float(start_angle)
    mx, my, myaw = mount
    angles = np.array(
        [normalize_angle(myaw + first + step * k) for k in range(beams)], dtype=np.float64
    )
    return SonarRingSpec(
        angles=angles,
        offsets=np.tile(np.array([mx, my], dtype=np.float64), (beams, 1)),
        cone_width=abs(step),
        min_range=0.02,
        max_range=max_range,
    )


def _record_spec(scan: LaserRecord, max_range: float) -> SonarRingSpec:
    """The laser geometry of a record: FLASER's default, or what a ROBOTLASER1 line says."""
    beams = scan.ranges.shape[0]
    info = scan.robotlaser
    if info is None:
        return laser_spec(beams, max_range)
    # the laser's pose relative to the robot's, both in the log's frame
    c, s = math.cos(scan.theta), math.sin(scan.theta)
    dx, dy = info.laser_x - scan.x, info.laser_y - scan.y
    mount = (c * dx + s * dy, -s * dx + c * dy, normalize_angle(info.laser_theta - scan.theta))
    return laser_spec(
        beams,
        min(max_range, info.max_range) if info.max_range > 0 else max_range,
        start_angle=info.start_angle,
        increment=info.angular_resolution,
        mount=mount,
    )


def _interpolate_odometry(log: CarmenLog, times: NDArray[np.float64]) -> NDArray[np.float64]:
    """Raw ODOM pose at each time (linear in x, y and unwrapped theta), shape (k, 3)."""
    odo = sorted(log.odometry, key=lambda o: o.timestamp)
    ts = np.array([o.timestamp for o in odo])
    xs = np.array([o.x for o in odo])
    ys = np.array([o.y for o in odo])
    th = np.unwrap(np.array([o.theta for o in odo]))
    out = np.column_stack(
        [np.interp(times, ts, xs), np.interp(times, ts, ys), np.interp(times, ts, th)]
    )
    out[:, 2] = [normalize_angle(float(t)) for t in out[:, 2]]
    return out


OdometrySource = Literal["auto", "flaser", "odom"]


def carmen_frames(
    log: CarmenLog,
    *,
    start: float | None = None,
    end: float | None = None,
    max_range: float = 8.0,
    odometry: OdometrySource = "auto",
) -> Iterator[SensorFrame]:
    """Replay the laser records of a log (optionally a time window) as sensor frames.

    The scan becomes ``ranges`` of :func:`laser_spec` (FLASER's geometry, or the start
    angle, spacing, range limit and mounting a ROBOTLASER1 line gives); no-return readings
    become "no echo".
    ``true_pose`` is the scan's corrected pose (x, y, theta), in the log's frame.
    ``odom_pose`` is the robot's odometry relative to the window's first scan, so that each
    window starts at its own origin like a robot that was just switched on.

    Parameters
    ----------
    log : CarmenLog
    start, end : float, optional
        Window of scan timestamps [start, end), seconds.
    max_range : float
        See :func:`laser_spec`, metres.
    odometry : {"auto", "flaser", "odom"}
        Where the odometry comes from: the ``odom_*`` fields of each FLASER line, or the
        ODOM records interpolated at the scan's time. ``auto`` takes ODOM records when the
        FLASER odometry fields merely repeat the corrected pose (as in intel.gfs.log, where
        GMapping wrote its corrected pose into both), else the FLASER fields.

    Yields
    ------
    SensorFrame
        In timestamp order; ``t`` is seconds since the window's first scan.
    """
    # in time order: intel.gfs.log has 4 scans up to 0.86 s earlier than the line before
    scans = sorted(
        (
            s
            for s in log.lasers
            if (start is None or s.timestamp >= start) and (end is None or s.timestamp < end)
        ),
        key=lambda s: s.timestamp,
    )
    if not scans:
        return
    beams = scans[0].ranges.shape[0]
    spec = _record_spec(scans[0], max_range)
    max_range = spec.max_range
    times = np.array([s.timestamp for s in scans])
    flaser_odom = np.array([[s.odom_x, s.odom_y, s.odom_theta] for s in scans])
    corrected = np.array([[s.x, s.y, s.theta] for s in scans])
    source = odometry
    if source == "auto":
        repeats = bool(np.allclose(flaser_odom, corrected))
        source = "odom" if (repeats and log.odometry) else "flaser"
    if source == "odom":
        if not log.odometry:
            raise CarmenLogError("odometry='odom' but the log has no ODOM records")
        raw = _interpolate_odometry(log, times)
    else:
        raw = flaser_odom
    odom = relative_many(raw[0], raw)
    t0 = float(times[0])
    for k, scan in enumerate(scans):
        if scan.ranges.shape[0] != beams:
            raise CarmenLogError(
                f"scan at t={scan.timestamp} has {scan.ranges.shape[0]} beams, "
                f"the first had {beams}"
            )
        z = np.where(scan.ranges >= min(CARMEN_NO_RETURN, max_range), max_range, scan.ranges)
        yield SensorFrame(
            t=float(times[k]) - t0,
            odom_pose=odom[k].copy(),
            ranges=np.minimum(z, max_range),
            sonar=spec,
            compass=None,
            true_pose=corrected[k].copy(),
        )


def time_windows(log: CarmenLog, count: int, *, overlap: float = 0.0) -> list[tuple[float, float]]:
    """Split the scan time span into ``count`` windows, one per simulated robot.

    Parameters
    ----------
    log : CarmenLog
    count : int
        Number of windows (>= 1).
    overlap : float
        Fraction of a window's length shared with the next window, in [0, 1).

    Returns
    -------
    list of (start, end)
        Seconds, in the log's clock; usable as ``carmen_frames(start=, end=)``.
    """
    if count < 1:
        raise CarmenLogError(f"count must be at least 1, got {count}")
    if not 0.0 <= overlap < 1.0:
        raise CarmenLogError(f"overlap must be in [0, 1), got {overlap}")
    if not log.lasers:
        raise CarmenLogError("the log has no FLASER records")
    t0 = min(s.timestamp for s in log.lasers)
    t1 = max(s.timestamp for s in log.lasers) + 1e-6
    length = (t1 - t0) / (count - (count - 1) * overlap)
    step = length * (1.0 - overlap)
    return [(t0 + k * step, min(t1, t0 + k * step + length)) for k in range(count)]
