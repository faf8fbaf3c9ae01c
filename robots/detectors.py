"""Dedeoglu et al.'s (1999) sonar detectors: wall buffers, corridor, opening, corridor end (§2.2.3).

The building block is a line segment fitted to a buffer of sonar hit points (see
:mod:`robots.lines`). A :class:`WallBuffer` collects the hit points of one side
transducer and is fitted when it is full or when consecutive readings jump. The three
detectors are pure functions of segments and points:

- :func:`detect_corridor`: long, overlapping, parallel left and right walls; their mean
  heading, the corridor's width and centre line.
- :func:`detect_opening`: a gap between two segments on the same side with matching
  headings (a door or a side corridor).
- :func:`detect_end_of_corridor`: frontal hit points forming a wall orthogonal to the
  corridor.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robots.lines import LineFitError, LineSegment, angle_between_lines, fit_line

__all__ = [
    "Corridor",
    "FrontWall",
    "Opening",
    "WallBuffer",
    "WallBufferConfig",
    "detect_corridor",
    "detect_end_of_corridor",
    "detect_opening",
]


@dataclass(frozen=True)
class WallBufferConfig:
    """When a buffer is fitted and which fits are kept (our values; Dedeoglu et al. give none).

    Attributes
    ----------
    capacity : int
        Points in a full buffer (10 Hz at 0.4 m/s: 20 points span 0.8 m).
    jump : float
        A reading differing from the previous one by more than this ends the buffer, metres.
    max_rms : float
        Fits with a larger orthogonal rms are "poor fit rates" and ignored, metres.
    min_points, min_length : int, float
        Smallest buffer worth fitting, and shortest segment kept (metres).
    max_obliquity : float
        Weak orthogonality condition of Dedeoglu et al. 1999: the beams' mean direction must be
        within
        this angle of the wall's normal, radians.
    lifetime : float
        Segments expire this long after their newest point, seconds ("expire within
        seconds of their creation").
    """

    capacity: int = 20
    jump: float = 0.25
    max_rms: float = 0.04
    min_points: int = 6
    min_length: float = 0.3
    max_obliquity: float = math.radians(35.0)
    lifetime: float = 15.0


class WallBuffer:
    """Hit points of one side transducer, fitted into wall segments (Dedeoglu et al. 1999 §2.2.3).

    Parameters
    ----------
    config : WallBufferConfig, optional
    """

    def __init__(self, config: WallBufferConfig | None = None) -> None:
        self.config = config or WallBufferConfig()
        self._points: list[tuple[float, float]] = []
        self._beams: list[float] = []
        self._last_range = math.nan
        self._last_t = 0.0
        self.segments: deque[LineSegment] = deque(maxlen=64)
        """Kept segments, oldest first."""

    def add(
        self, point: tuple[float, float], beam: float, reading: float, t: float
    ) -> LineSegment | None:
        """Add the hit point of a wall echo.

        Parameters
        ----------
        point : tuple of 2 floats
            Hit point (x, y) in the map frame, metres.
        beam : float
            Beam direction in the map frame, radians.
        reading : float
            The range, metres (jumps between consecutive readings end the buffer).
        t : float
            Seconds.

        Returns
        -------
        LineSegment or None
            A segment if the buffer was fitted and kept.
        """
        made = None
        if math.isfinite(self._last_range) and abs(reading - self._last_range) > self.config.jump:
            made = self.flush()
        self._points.append((point[0], point[1]))
        self._beams.append(beam)
        self._last_range = reading
        self._last_t = t
        if len(self._points) >= self.config.capacity:
            made = self.flush() or made
            self._last_range = reading
        return made

    def gap(self) -> LineSegment | None:
        """A reading that is no wall echo (no echo, too far): ends the buffer."""
        made = self.flush()
        self._last_range = math.nan
        return made

    def flush(self) -> LineSegment | None:
        """Fit the buffer now and empty it; the segment if it passes the quality tests."""
        cfg = self.config
        pts, beams = self._points, self._beams
        self._points, self._beams = [], []
        self._last_range = math.nan
        if len(pts) < cfg.min_points:
            return None
        mean_beam = math.atan2(float(np.mean(np.sin(beams))), float(np.mean(np.cos(beams))))
        try:
            seg = fit_line(np.asarray(pts), t=self._last_t, heading_hint=mean_beam - math.pi / 2)
        except LineFitError:
            return None
        if seg.rms > cfg.max_rms or seg.length < cfg.min_length:
            return None
        # weak orthogonality: beams roughly along the wall's normal
        if angle_between_lines(mean_beam, seg.direction + math.pi / 2) > cfg.max_obliquity:
            return None
        self.segments.append(seg)
        return seg

    def recent(self, t: float) -> list[LineSegment]:
        """Segments that have not expired at time t, oldest first."""
        life = self.config.lifetime
        return [s for s in self.segments if t - s.t <= life]

    def clear(self) -> None:
        """Forget the buffer and every segment."""
        self._points, self._beams = [], []
        self._last_range = math.nan
        self.segments.clear()


@dataclass(frozen=True)
class Corridor:
    """Output of :func:`detect_corridor`.

    Attributes
    ----------
    heading : float
        Mean heading of the two walls, radians in [0, pi) (a line has no direction).
    width : float
        Distance between the walls, metres.
    centre : ndarray of shape (2,)
        A point on the centre line, metres (between the walls' midpoints).
    """

    heading: float
    width: float
    centre: NDArray[np.float64]


def detect_corridor(
    left: LineSegment,
    right: LineSegment,
    *,
    min_length: float = 0.6,
    max_angle: float = math.radians(6.0),
    min_overlap: float = 0.3,
    width_range: tuple[float, float] = (0.8, 4.0),
) -> Corridor | None:
    """Corridor Detector of Dedeoglu et al. 1999 §2.2.3.

    Seeks sufficiently long, overlapping right and left wall segments with approximately
    matching bearings, and outputs their average heading.

    Parameters
    ----------
    left, right : LineSegment
    min_length : float
        Both segments at least this long, metres.
    max_angle : float
        Largest angle between the two walls, radians.
    min_overlap : float
        Their projections on the mean heading overlap by at least this, metres.
    width_range : tuple of float
        Plausible corridor widths, metres.

    Returns
    -------
    Corridor or None
    """
    if left.length < min_length or right.length < min_length:
        return None
    if angle_between_lines(left.direction, right.direction) > max_angle:
        return None
    # length-weighted mean of the two undirected headings (doubled-angle average)
    wl, wr = left.length, right.length
    c = wl * math.cos(2 * left.direction) + wr * math.cos(2 * right.direction)
    s = wl * math.sin(2 * left.direction) + wr * math.sin(2 * right.direction)
    heading = (0.5 * math.atan2(s, c)) % math.pi
    u = np.array([math.cos(heading), math.sin(heading)])
    n = np.array([-u[1], u[0]])
    a = sorted(float(p @ u) for p in (left.start, left.end))
    b = sorted(float(p @ u) for p in (right.start, right.end))
    overlap = min(a[1], b[1]) - max(a[0], b[0])
    if overlap < min_overlap:
        return None
    width = abs(float((left.midpoint - right.midpoint) @ n))
    if not width_range[0] <= width <= width_range[1]:
        return None
    return Corridor(heading=heading, width=width, centre=(left.midpoint + right.midpoint) / 2.0)


@dataclass(frozen=True)
class Opening:
    """Output of :func:`detect_opening`: a gap in one wall.

    Attributes
    ----------
    start, end : ndarray of shape (2,)
        The two wall ends facing the gap, metres (on the wall line).
    width : float
        Length of the gap along the wall, metres, as the segments show it.
    heading : float
        Heading of the wall, radians in [0, pi).
    """

    start: NDArray[np.float64]
    end: NDArray[np.float64]
    width: float
    heading: float

    @property
    def centre(self) -> NDArray[np.float64]:
        """Middle of the gap on the wall line, metres."""
        return (self.start + self.end) / 2.0


def detect_opening(
    before: LineSegment,
    after: LineSegment,
    *,
    max_angle: float = math.radians(10.0),
    max_offset: float = 0.25,
    min_gap: float = 0.1,
) -> Opening | None:
    """Opening Detector of Dedeoglu et al. 1999 §2.2.3.

    A good candidate for corridor openings or open doors is a gap between two wall segments
    on the same side of the robot with matching headings.

    Parameters
    ----------
    before, after : LineSegment
        Consecutive segments of one side, in the order the robot saw them.
    max_angle : float
        Largest angle between them, radians.
    max_offset : float
        Largest distance of ``after``'s midpoint from ``before``'s line, metres (collinear).
    min_gap : float
        Smallest gap reported, metres.

    Returns
    -------
    Opening or None
    """
    if angle_between_lines(before.direction, after.direction) > max_angle:
        return None
    if abs(before.distance_to(after.midpoint)) > max_offset:
        return None
    heading = before.direction
    u = np.array([math.cos(heading), math.sin(heading)])
    # orient along the order of travel: from before's centre towards after's centre
    if float((after.midpoint - before.midpoint) @ u) < 0:
        u = -u
    a_end = max((before.start, before.end), key=lambda p: float(p @ u))
    b_start = min((after.start, after.end), key=lambda p: float(p @ u))
    gap = float((b_start - a_end) @ u)
    if gap < min_gap:
        return None
    return Opening(start=a_end, end=b_start, width=gap, heading=heading % math.pi)


@dataclass(frozen=True)
class FrontWall:
    """Output of :func:`detect_end_of_corridor`.

    Attributes
    ----------
    distance : float
        Distance from the reference point to the wall along the corridor heading, metres.
    point : ndarray of shape (2,)
        Mean of the frontal hit points, metres.
    orthogonality : float
        Angle between the wall and the corridor's normal, radians (0 = exactly across);
        NaN when the points were too close together to fit a line.
    """

    distance: float
    point: NDArray[np.float64]
    orthogonality: float


def detect_end_of_corridor(
    points: NDArray[np.float64],
    origin: NDArray[np.float64],
    heading: float,
    *,
    max_angle: float = math.radians(20.0),
    max_rms: float = 0.08,
    max_spread: float = 0.15,
    min_points: int = 3,
) -> FrontWall | None:
    """End-Of-Corridor Detector (Dedeoglu et al. 1999 §2.2.3): a frontal wall across the corridor.

    Frontal hit points are fitted with a line when they spread across the corridor; the
    line must be within ``max_angle`` of the corridor's normal. When they bunch together
    (a robot driving straight at a wall sees the same spot), they must instead agree on the
    distance along the heading within ``max_spread``.

    Parameters
    ----------
    points : ndarray of shape (n, 2)
        Recent frontal hit points, map frame, metres.
    origin : ndarray of shape (2,)
        Where distances are measured from (the robot), metres.
    heading : float
        Corridor heading, the direction of travel, radians.

    Returns
    -------
    FrontWall or None
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] < min_points:
        return None
    u = np.array([math.cos(heading), math.sin(heading)])
    n = np.array([-u[1], u[0]])
    along = (pts - origin) @ u
    if (along <= 0).any():
        return None
    across = (pts - origin) @ n
    if float(np.ptp(across)) >= 0.3:
        try:
            seg = fit_line(pts)
        except LineFitError:
            return None
        ortho = angle_between_lines(seg.direction, heading + math.pi / 2)
        if seg.rms > max_rms or ortho > max_angle:
            return None
        return FrontWall(float(np.median(along)), pts.mean(axis=0), ortho)
    if float(np.ptp(along)) > max_spread:
        return None
    return FrontWall(float(np.median(along)), pts.mean(axis=0), math.nan)
