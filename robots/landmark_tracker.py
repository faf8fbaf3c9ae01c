"""Decides each landmark's kind, position and exits as the robot passes it.

Dedeoglu et al. 1999 §2.2.3.

The robot's path is cut into *stretches*: straight runs along one corridor between turns.
Within a stretch every side transducer's readings are classified as wall or open, in
the stretch's frame (along-track ``s``, lateral ``l``). A gap between two wall runs on one
side is an opening (the Opening Detector); its true width is the apparent one plus the
part the cone's edge rays hide (``2 d tan(cone / 2)`` at wall distance d). Narrow openings
are doors; wide ones are side corridors, which together with the other side and the
front make a junction. A frontal wall across the corridor (the End-Of-Corridor Detector)
ends the stretch at a corner, a T-junction seen from its stem, or a dead end. Decisions
are made once the robot is past the landmark, or when it starts to turn.

Wall buffers of the side transducers also feed the Corridor Detector, whose headings the
odometry corrector uses (Dedeoglu et al. 1999 §2.3.1).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from robots.detectors import (
    Corridor,
    WallBuffer,
    WallBufferConfig,
    detect_corridor,
    detect_end_of_corridor,
)
from robots.types import SonarRingSpec
from schemas import NodeKind, normalize_angle

__all__ = [
    "LandmarkObservation",
    "LandmarkTracker",
    "TrackerConfig",
    "TrackerOutput",
]


@dataclass(frozen=True)
class TrackerConfig:
    """Thresholds of the landmark tracker (ours, tuned on the simulator; the paper gives none).

    Attributes
    ----------
    side_sector : float
        Transducers within this of +-90 degrees watch the side walls, radians.
    front_sector : float
        Transducers within this of straight ahead watch for frontal walls, radians.
    side_max : float
        Side echoes farther than this are not a wall of the corridor, metres.
    open_margin : float
        A side reading this much beyond the wall line is open, metres.
    confirm : int
        Consecutive readings needed to switch a side between wall and open.
    min_gap, door_max : float
        Openings narrower than ``min_gap`` are ignored; narrower than ``door_max`` they are
        doors, wider side corridors (metres, corrected widths).
    turn_angle : float
        The stretch ends when the heading leaves its axis by more than this, radians.
    settle_time : float
        Seconds of steady heading along a building axis before a new stretch begins.
    front_reach : float
        A frontal wall within half the corridor width plus this ends the corridor, metres.
    pass_margin : float
        An opening is decided once the robot is this far past it, metres.
    default_width : float
        Corridor width assumed before both walls were seen, metres.
    front_memory : float
        Frontal hit points are kept this long, seconds.
    min_wall : float
        A side's wall must have been followed this far before an opening in it counts,
        metres.
    min_stretch : float
        A stretch shorter than this ends without a decision about what the robot reached
        (a robot turning back and forth on the spot), metres.
    """

    side_sector: float = math.radians(15.0)
    front_sector: float = math.radians(20.0)
    side_max: float = 3.0
    open_margin: float = 0.5
    confirm: int = 2
    min_gap: float = 0.45
    door_max: float = 1.35
    turn_angle: float = math.radians(25.0)
    settle_time: float = 0.5
    front_reach: float = 1.2
    pass_margin: float = 0.6
    default_width: float = 2.0
    front_memory: float = 1.0
    min_wall: float = 0.3
    min_stretch: float = 0.5


@dataclass(frozen=True)
class LandmarkObservation:
    """A landmark decided by the tracker, in the robot's map frame.

    Attributes
    ----------
    kind : str
        corner, t_junction, x_junction, dead_end or door.
    x, y : float
        Metres.
    exits : tuple of float
        Headings of the corridors leaving it, radians.
    t : float
        When it was decided, seconds.
    visited : bool
        The robot went through it (junctions, dead ends), not just past it (doors).
    heading : float
        The direction the robot was travelling when it arrived, radians.
    width : float
        Width of the opening (doors, side corridors) or of the corridor, metres.
    """

    kind: NodeKind
    x: float
    y: float
    exits: tuple[float, ...]
    t: float
    visited: bool
    heading: float
    width: float


@dataclass
class TrackerOutput:
    """What one frame produced."""

    landmarks: list[LandmarkObservation] = field(default_factory=list)
    corridor: Corridor | None = None
    """A corridor detection from this frame's new wall segments, if any."""
    centreline: float | None = None
    """Lateral coordinate of the corridor's centre line in the stretch frame, if known."""


@dataclass
class _Gap:
    """An opening on one side of a stretch, in stretch coordinates (metres)."""

    side: int  # +1 left, -1 right
    g0: float  # true start along s
    g1: float | None  # true end along s (None while still open)
    wall: float  # lateral coordinate of the wall line
    count: int = 1

    @property
    def width(self) -> float:
        return math.nan if self.g1 is None else self.g1 - self.g0

    @property
    def centre(self) -> float:
        return math.nan if self.g1 is None else 0.5 * (self.g0 + self.g1)


@dataclass
class _Stream:
    """Wall/open state of one side transducer within a stretch."""

    index: int
    side: int
    state: str = "unknown"  # unknown, wall, open
    pending: int = 0
    armed: bool = False
    wall: float | None = None  # lateral of the wall line (stretch frame)
    distance: float = 1.0  # perpendicular distance sensor -> wall
    first_open: float = 0.0
    last_wall: float = 0.0
    first_wall: float = 0.0
    candidate_s: float = 0.0


@dataclass
class _Stretch:
    axis: float
    origin: NDArray[np.float64]
    start_t: float
    streams: list[_Stream]
    gaps: list[_Gap] = field(default_factory=list)
    width: float = 2.0
    width_known: bool = False
    centre0: float | None = None
    width_samples: int = 0
    front: deque[tuple[float, NDArray[np.float64]]] = field(default_factory=deque)
    ahead: deque[tuple[float, int, float, float]] = field(default_factory=deque)
    """(t, side, s, l) of the forward diagonals' wall echoes."""

    def frame(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        u = np.array([math.cos(self.axis), math.sin(self.axis)])
        return u, np.array([-u[1], u[0]])

    def to_stretch(self, p: NDArray[np.float64]) -> tuple[float, float]:
        u, n = self.frame()
        d = p - self.origin
        return float(d @ u), float(d @ n)

    def to_map(self, s: float, lat: float) -> NDArray[np.float64]:
        u, n = self.frame()
        return self.origin + s * u + lat * n

    def wall_of(self, side: int) -> float | None:
        walls = [st.wall for st in self.streams if st.side == side and st.wall is not None]
        return sum(walls) / len(walls) if walls else None

    def centreline(self) -> float | None:
        left, right = self.wall_of(1), self.wall_of(-1)
        if left is not None and right is not None:
            return 0.5 * (left + right)
        if left is not None:
            return left - 0.5 * self.width
        if right is not None:
            return right + 0.5 * self.width
        return None


class LandmarkTracker:
    """Turns sonar frames and pose estimates into landmark observations.

    Parameters
    ----------
    spec : SonarRingSpec
        The ring; needs side transducers within ``side_sector`` of +-90 degrees.
    config : TrackerConfig, optional
    buffer_config : WallBufferConfig, optional
        For the wall buffers behind the Corridor Detector.
    """

    def __init__(
        self,
        spec: SonarRingSpec,
        config: TrackerConfig | None = None,
        buffer_config: WallBufferConfig | None = None,
    ) -> None:
        self.spec = spec
        self.config = cfg = config or TrackerConfig()
        angles = np.asarray(spec.angles, dtype=np.float64)
        left_err = np.abs(np.mod(angles - math.pi / 2 + math.pi, 2 * math.pi) - math.pi)
        right_err = np.abs(np.mod(angles + math.pi / 2 + math.pi, 2 * math.pi) - math.pi)
        self.left = [int(i) for i in np.flatnonzero(left_err <= cfg.side_sector)]
        self.right = [int(i) for i in np.flatnonzero(right_err <= cfg.side_sector)]
        if len(self.left) > 3:  # dense rings and lasers: the three beams nearest the side
            self.left = [int(i) for i in np.argsort(left_err)[:3]]
        if len(self.right) > 3:
            self.right = [int(i) for i in np.argsort(right_err)[:3]]
        self.front = [int(i) for i in np.flatnonzero(np.abs(angles) <= cfg.front_sector)]
        # forward diagonals (between the front and the side sectors): they see the wall
        # ahead of the side transducers, where an opening ends
        diagonal = (np.abs(angles) > cfg.front_sector + 1e-9) & (
            np.abs(angles) < math.pi / 2 - cfg.side_sector - 1e-9
        )
        self.diagonals = [(int(i), 1 if angles[i] > 0 else -1) for i in np.flatnonzero(diagonal)]
        self.half_cone = 0.5 * spec.cone_width
        self.buffers = {i: WallBuffer(buffer_config) for i in self.left + self.right}
        self.stretch: _Stretch | None = None
        self.width = cfg.default_width
        self._settle_since: float | None = None
        self._last_pose: NDArray[np.float64] | None = None
        self._last_t: float | None = None
        self.stretches = 0

    # ------------------------------------------------------------------ helpers
    def _sensor(self, pose: NDArray[np.float64], k: int) -> tuple[NDArray[np.float64], float]:
        c, s = math.cos(pose[2]), math.sin(pose[2])
        ox, oy = self.spec.offsets[k]
        pos = np.array([pose[0] + c * ox - s * oy, pose[1] + s * ox + c * oy])
        return pos, float(pose[2] + self.spec.angles[k])

    def _echo(self, z: float) -> bool:
        return math.isfinite(z) and z < 0.98 * self.spec.max_range

    def shift(self, delta: NDArray[np.float64]) -> None:
        """The pose estimate jumped by ``delta`` (metres, map frame): move the stretch too."""
        if self.stretch is not None:
            self.stretch.origin = self.stretch.origin + delta
            self.stretch.front.clear()
        for buf in self.buffers.values():
            buf.clear()

    def rotated(self) -> None:
        """The heading estimate was corrected: recent wall segments no longer line up."""
        for buf in self.buffers.values():
            buf.clear()

    # ------------------------------------------------------------------ main
    def update(
        self,
        t: float,
        pose: NDArray[np.float64],
        ranges: NDArray[np.float64],
        axis_of: float | None = None,
    ) -> TrackerOutput:
        """Process one frame.

        Parameters
        ----------
        t : float
            Seconds.
        pose : ndarray of shape (3,)
            The robot's estimated pose in the map frame.
        ranges : ndarray of shape (n,)
            The frame's readings.
        axis_of : float, optional
            The building axis nearest to the robot's heading (from the odometry corrector);
            the heading itself when omitted.

        Returns
        -------
        TrackerOutput
        """
        cfg = self.config
        out = TrackerOutput()
        pose = np.asarray(pose, dtype=np.float64)
        moving, turning = self._motion(t, pose)
        axis = normalize_angle(pose[2] if axis_of is None else axis_of)
        st = self.stretch
        if st is not None and (
            abs(normalize_angle(pose[2] - st.axis)) > cfg.turn_angle or (turning and not moving)
        ):
            out.landmarks.extend(self._end_stretch(t, pose))
            st = None
        if st is None:
            steady = (
                not turning and moving and abs(normalize_angle(pose[2] - axis)) < math.radians(8)
            )
            if steady:
                if self._settle_since is None:
                    self._settle_since = t
                if t - self._settle_since >= cfg.settle_time:
                    self._begin_stretch(t, pose, axis)
                    st = self.stretch
            else:
                self._settle_since = None
        if st is None:
            return out
        self._sides(st, t, pose, ranges, out)
        self._front(st, t, pose, ranges)
        out.landmarks.extend(self._resolve(st, t, pose, final=False))
        out.centreline = st.centreline()
        return out

    def _motion(self, t: float, pose: NDArray[np.float64]) -> tuple[bool, bool]:
        last, last_t = self._last_pose, self._last_t
        self._last_pose, self._last_t = pose.copy(), t
        if last is None or last_t is None or t <= last_t:
            return False, False
        dt = t - last_t
        v = math.hypot(pose[0] - last[0], pose[1] - last[1]) / dt
        w = abs(normalize_angle(pose[2] - last[2])) / dt
        return v > 0.05, w > 0.25

    def _begin_stretch(self, t: float, pose: NDArray[np.float64], axis: float) -> None:
        streams = [_Stream(i, 1) for i in self.left] + [_Stream(i, -1) for i in self.right]
        self.stretch = _Stretch(
            axis=axis,
            origin=pose[:2].copy(),
            start_t=t,
            streams=streams,
            width=self.width,
        )
        self.stretches += 1
        for buf in self.buffers.values():
            buf.clear()

    # ------------------------------------------------------------------ sides
    def _sides(
        self,
        st: _Stretch,
        t: float,
        pose: NDArray[np.float64],
        ranges: NDArray[np.float64],
        out: TrackerOutput,
    ) -> None:
        cfg = self.config
        tan_h = math.tan(self.half_cone)
        new_segments = False
        px, py, th = float(pose[0]), float(pose[1]), float(pose[2])
        c, s = math.cos(th), math.sin(th)
        ux, uy = math.cos(st.axis), math.sin(st.axis)
        ox0, oy0 = float(st.origin[0]), float(st.origin[1])
        offsets = self.spec.offsets
        angles = self.spec.angles
        echo_limit = min(cfg.side_max, 0.98 * self.spec.max_range)
        for stream in st.streams:
            z = float(ranges[stream.index])
            if not math.isfinite(z):
                continue
            ox, oy = float(offsets[stream.index, 0]), float(offsets[stream.index, 1])
            sx, sy = px + c * ox - s * oy, py + s * ox + c * oy
            beam = th + float(angles[stream.index])
            hx, hy = sx + z * math.cos(beam), sy + z * math.sin(beam)
            s_pos = (sx - ox0) * ux + (sy - oy0) * uy
            l_pos = -(sx - ox0) * uy + (sy - oy0) * ux
            l_hit = -(hx - ox0) * uy + (hy - oy0) * ux
            echo = z < echo_limit
            if echo and stream.wall is None:
                is_wall = z <= 0.5 * st.width + cfg.open_margin + 0.5
            elif echo and stream.wall is not None:
                is_wall = stream.side * (l_hit - stream.wall) < cfg.open_margin
            else:
                is_wall = False
            buf = self.buffers[stream.index]
            if is_wall:
                if buf.add((hx, hy), beam, z, t) is not None:
                    new_segments = True
            elif buf.gap() is not None:
                new_segments = True
            self._classify(st, stream, is_wall, s_pos, l_hit, abs(l_hit - l_pos), tan_h)
        self._update_width(st)
        if new_segments:
            corridor = self._corridor(t, st)
            if corridor is not None:
                out.corridor = corridor

    def _classify(
        self,
        st: _Stretch,
        stream: _Stream,
        is_wall: bool,
        s_pos: float,
        l_hit: float,
        distance: float,
        tan_h: float,
    ) -> None:
        cfg = self.config
        want = "wall" if is_wall else "open"
        if is_wall and stream.state == "wall":
            stream.wall = l_hit if stream.wall is None else 0.8 * stream.wall + 0.2 * l_hit
            stream.distance = 0.8 * stream.distance + 0.2 * distance
            stream.last_wall = s_pos
            stream.pending = 0
            # an opening counts only after a stretch of wall before it
            if s_pos - stream.first_wall >= cfg.min_wall:
                stream.armed = True
            return
        if want == stream.state:
            stream.pending = 0
            return
        if stream.pending == 0:
            stream.candidate_s = s_pos
        stream.pending += 1
        if stream.pending < cfg.confirm:
            return
        stream.pending = 0
        previous = stream.state
        stream.state = want
        if want == "wall":
            stream.first_wall = stream.candidate_s
            if stream.wall is None:
                stream.wall, stream.distance = l_hit, distance
            if previous == "open" and stream.armed:
                # the cone's leading edge touched the wall d tan(h) before the sensor did
                g1 = stream.first_wall + stream.distance * tan_h
                g0 = stream.first_open - stream.distance * tan_h
                self._add_gap(st, _Gap(stream.side, g0, g1, stream.wall))
            stream.armed = False  # until the new wall run is long enough
            stream.last_wall = s_pos
        else:
            # the cone's trailing edge left the wall d tan(h) after the gap began
            stream.first_open = 0.5 * (stream.last_wall + stream.candidate_s)

    def _add_gap(self, st: _Stretch, gap: _Gap) -> None:
        if gap.width < self.config.min_gap or gap.g1 is None:
            return
        for other in st.gaps:
            if other.side != gap.side or other.g1 is None:
                continue
            overlap = min(other.g1, gap.g1) - max(other.g0, gap.g0)
            if overlap > 0.5 * min(other.width, gap.width):
                k = other.count
                other.g0 = (k * other.g0 + gap.g0) / (k + 1)
                other.g1 = (k * other.g1 + gap.g1) / (k + 1)
                other.wall = (k * other.wall + gap.wall) / (k + 1)
                other.count += 1
                return
        st.gaps.append(gap)

    def _update_width(self, st: _Stretch) -> None:
        left, right = st.wall_of(1), st.wall_of(-1)
        if left is None or right is None:
            return
        both_wall = any(s.state == "wall" and s.side == 1 for s in st.streams) and any(
            s.state == "wall" and s.side == -1 for s in st.streams
        )
        if not both_wall:
            return
        width = left - right
        if 0.8 <= width <= 4.0:
            st.width = width if not st.width_known else 0.95 * st.width + 0.05 * width
            st.width_known = True
            st.width_samples += 1
            self.width = st.width
            if st.centre0 is None and st.width_samples >= 10:
                st.centre0 = 0.5 * (left + right)

    def _corridor(self, t: float, st: _Stretch) -> Corridor | None:
        lefts = [b.recent(t) for i, b in self.buffers.items() if i in self.left]
        rights = [b.recent(t) for i, b in self.buffers.items() if i in self.right]
        left = max((s for segs in lefts for s in segs), key=lambda s: s.t, default=None)
        right = max((s for segs in rights for s in segs), key=lambda s: s.t, default=None)
        if left is None or right is None or abs(left.t - right.t) > 3.0:
            return None
        corridor = detect_corridor(left, right)
        if corridor is None:
            return None
        off = abs(math.remainder(corridor.heading - st.axis, math.pi))
        return corridor if off < math.radians(12.0) else None

    # ------------------------------------------------------------------ front
    def _front(
        self, st: _Stretch, t: float, pose: NDArray[np.float64], ranges: NDArray[np.float64]
    ) -> None:
        for k in self.front:
            z = float(ranges[k])
            if self._echo(z):
                pos, beam = self._sensor(pose, k)
                st.front.append((t, pos + z * np.array([math.cos(beam), math.sin(beam)])))
        while st.front and t - st.front[0][0] > self.config.front_memory:
            st.front.popleft()
        for k, side in self.diagonals:
            z = float(ranges[k])
            if self._echo(z) and z <= self.config.side_max:
                pos, beam = self._sensor(pose, k)
                hit = pos + z * np.array([math.cos(beam), math.sin(beam)])
                s_hit, l_hit = st.to_stretch(hit)
                st.ahead.append((t, side, s_hit, l_hit))
        while st.ahead and t - st.ahead[0][0] > 2.0 * self.config.front_memory:
            st.ahead.popleft()

    def _opening_end(self, st: _Stretch, side: int, g0: float) -> float | None:
        """Where a still-open opening on ``side`` ends, if a diagonal saw its wall resume.

        An echo from the wall line (within 0.3 m of it) less than ``door_max`` beyond the
        opening's start means the opening is a door-sized gap, not a corridor.
        """
        wall = st.wall_of(side)
        if wall is None:
            return None
        ends = [
            s
            for _, sd, s, lat in st.ahead
            if sd == side and abs(lat - wall) < 0.3 and g0 + 0.3 < s < g0 + self.config.door_max
        ]
        return min(ends) if ends else None

    def _front_wall(self, st: _Stretch, pose: NDArray[np.float64]) -> float | None:
        """Along-track coordinate of a frontal wall near the robot, or None."""
        if not st.front:
            return None
        pts = np.array([p for _, p in st.front])
        wall = detect_end_of_corridor(pts, pose[:2], st.axis, min_points=2, max_spread=0.3)
        if wall is None or wall.distance > 0.5 * st.width + self.config.front_reach:
            return None
        s_robot, _ = st.to_stretch(pose[:2])
        return s_robot + wall.distance

    # ------------------------------------------------------------------ decisions
    def _observation(
        self,
        st: _Stretch,
        kind: NodeKind,
        s: float,
        lat: float,
        exits: list[float],
        t: float,
        visited: bool,
        width: float,
    ) -> LandmarkObservation:
        p = st.to_map(s, lat)
        return LandmarkObservation(
            kind=kind,
            x=float(p[0]),
            y=float(p[1]),
            exits=tuple(normalize_angle(e) for e in exits),
            t=t,
            visited=visited,
            heading=st.axis,
            width=width,
        )

    def _centre(self, st: _Stretch, pose: NDArray[np.float64]) -> float:
        c = st.centreline()
        return c if c is not None else st.to_stretch(pose[:2])[1]

    def _resolve(
        self, st: _Stretch, t: float, pose: NDArray[np.float64], *, final: bool
    ) -> list[LandmarkObservation]:
        """Decide completed openings the robot has passed (all of them when ``final``)."""
        cfg = self.config
        s_robot, _ = st.to_stretch(pose[:2])
        found: list[LandmarkObservation] = []
        done: list[_Gap] = []
        for gap in st.gaps:
            if gap.g1 is None or any(gap is d for d in done):
                continue
            if not final and s_robot < gap.g1 + cfg.pass_margin:
                continue
            done.append(gap)
            if gap.width < cfg.door_max:
                exits = [st.axis + gap.side * math.pi / 2, st.axis, st.axis + math.pi]
                found.append(
                    self._observation(st, "door", gap.centre, gap.wall, exits, t, False, gap.width)
                )
                continue
            # a side corridor: is there one opposite (X) or a wall (T)?
            opposite = [
                g
                for g in st.gaps
                if g.side == -gap.side
                and g.g1 is not None
                and g.width >= cfg.door_max
                and abs(g.centre - gap.centre) < 0.5 * max(gap.width, g.width)
            ]
            exits = [st.axis, st.axis + math.pi, st.axis + gap.side * math.pi / 2]
            centre = gap.centre
            kind: NodeKind = "t_junction"
            if opposite:
                kind = "x_junction"
                exits.append(st.axis - gap.side * math.pi / 2)
                centre = 0.5 * (gap.centre + opposite[0].centre)
                done.extend(opposite)
            found.append(
                self._observation(
                    st, kind, centre, self._centre(st, pose), exits, t, True, gap.width
                )
            )
        st.gaps = [g for g in st.gaps if all(g is not d for d in done)]
        return found

    def _end_stretch(self, t: float, pose: NDArray[np.float64]) -> list[LandmarkObservation]:
        """The robot starts to turn: decide what it reached (Dedeoglu et al. 1999: ends)."""
        st = self.stretch
        self.stretch = None
        self._settle_since = None
        if st is None:
            return []
        tan_h = math.tan(self.half_cone)
        found = self._resolve(st, t, pose, final=False)
        s_robot, _ = st.to_stretch(pose[:2])
        if s_robot < self.config.min_stretch:
            found.extend(self._resolve(st, t, pose, final=True))
            return found
        # An opening the robot turns into is a corridor only if it has already seen a
        # good part of a corridor's width of it (a robot turns in a branch's middle);
        # a robot turning in front of a door has seen less than a door's width.
        least = max(0.3, min(0.7, 0.4 * st.width))
        open_sides: dict[int, float] = {}
        for side in (1, -1):
            streams = [x for x in st.streams if x.side == side and x.armed]
            # every armed transducer of the side must still look into the opening: one
            # that sees the wall again means a door beside the robot, not a corridor
            if not streams or any(x.state != "open" for x in streams):
                continue
            g0 = min(x.first_open - x.distance * tan_h for x in streams)
            end = self._opening_end(st, side, g0)
            if end is not None:
                # the robot turned into a door: it is a door, not a side corridor
                wall = st.wall_of(side)
                assert wall is not None
                exits = [st.axis + side * math.pi / 2, st.axis, st.axis + math.pi]
                found.append(
                    self._observation(st, "door", 0.5 * (g0 + end), wall, exits, t, True, end - g0)
                )
                continue
            if s_robot - g0 >= least:
                open_sides[side] = g0
        front = self._front_wall(st, pose)
        lat = self._centre(st, pose)
        back = st.axis + math.pi
        width = st.width
        if front is not None and not open_sides:
            found.append(
                self._observation(st, "dead_end", front - 0.5 * width, lat, [back], t, True, width)
            )
        elif open_sides:
            exits = [back] + [st.axis + side * math.pi / 2 for side in open_sides]
            if front is not None:
                centre = float(np.mean([0.5 * (front + g0) for g0 in open_sides.values()]))
                kind: NodeKind = "corner" if len(open_sides) == 1 else "t_junction"
            else:
                exits.append(st.axis)
                guess = float(np.mean([g0 + 0.5 * width for g0 in open_sides.values()]))
                centre = 0.5 * (guess + s_robot)
                kind = "t_junction" if len(open_sides) == 1 else "x_junction"
            found.append(self._observation(st, kind, centre, lat, exits, t, True, width))
        found.extend(self._resolve(st, t, pose, final=True))
        return found
