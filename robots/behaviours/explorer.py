"""The explorer (Dedeoglu et al. 1999 §2.2.1): corridor following, exit choice, visit memory."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import Enum
from typing import NamedTuple

import numpy as np

from robots.behaviours._common import _DEG
from robots.behaviours.command import Command
from robots.behaviours.point_to_point import PointToPoint
from robots.behaviours.sonar_view import SonarView
from robots.types import SensorFrame, SonarRingSpec
from schemas import normalize_angle

__all__ = ["Explorer", "ExplorerConfig"]


_VISITS_PER_LEVEL = 5.0
"""Visits (steps spent) over an exit's next metres that make its first visit level: the
level is 0 below this, then ``1 + floor(log2(visits / _VISITS_PER_LEVEL))``."""
_WELL_KNOWN_LEVEL = 3
"""Visit level from which an exit counts as well known: about 4 passes at cruise speed."""
_EXIT_PROBES = (1.5, 2.5, 3.5, 4.5)
"""Distances along an exit's heading whose memory cells make its visit score, metres."""
_REDECIDE_DISTANCE = 0.4
"""Blocked again within this odometer distance of the last decision: that decision is
undone (a side exit) or the sonar is trusted over it (unstick), metres."""
_BACK_RANK = 9
"""Preference rank of turning back, after every real option (ranks 0-2)."""
_HALF_WIDTH_CAP = 1.2
"""The corridor half-width the junction stop uses at most: a hall's far wall does not
count, metres."""
_STOP_MARGIN = 0.1
"""Beyond the (capped) half-width, how far from the wall ahead the robot stops, metres."""
_SAFE_EXTRA_REACH = 0.4
"""While the safe navigator is active, a junction is decided this much earlier, metres."""


def _junction_reach(half_width: float) -> float:
    """Distance to the wall ahead at which the robot is at a junction's centre, metres."""
    return min(half_width, _HALF_WIDTH_CAP) + _STOP_MARGIN


class _Exit(NamedTuple):
    """A way out of a junction: its name and the turn to take it, radians."""

    name: str
    turn: float


class _ScoredExit(NamedTuple):
    """An exit with its visit level and preference rank; tuples sort least visited first."""

    level: int
    rank: int
    name: str
    turn: float

    @property
    def exit(self) -> _Exit:
        return _Exit(self.name, self.turn)


def _visit_level(score: int) -> int:
    """0 below ``_VISITS_PER_LEVEL`` visits, then one level per doubling."""
    return 0 if score < _VISITS_PER_LEVEL else 1 + int(math.log2(score / _VISITS_PER_LEVEL))


@dataclass(frozen=True)
class ExplorerConfig:
    """Corridor following and exit choice (Dedeoglu et al. 1999 §2.2.1).

    Attributes
    ----------
    cruise_speed : float
        m/s in a clear corridor (Dedeoglu et al. 1999 averaged 0.3 m/s).
    turn_rate : float
        Largest yaw rate, rad/s.
    heading_gain : float
        rad/s per rad of heading error.
    centring_gain : float
        Heading offset per metre off the corridor's centre, rad/m.
    open_margin : float
        A side counts as open when its wall is this much beyond half the corridor
        width, metres.
    gap_confirm : float
        Distance a side must stay open before it counts as a corridor, not a door,
        metres (an apparent door gap is narrower than the door: the cone sees its frame).
    memory_cell : float
        Cell edge of the visit memory in the odometry frame, metres.
    random_exit_probability : float
        Chance of taking a random exit among those about as little visited as the least
        visited one, instead of following the preference order.
    stuck_time : float
        Seconds without progress before the explorer turns to the most open direction.
    prefer_right : bool
        Break ties to the right, as Dedeoglu et al. 1999 does (False: to the left).
    gap_confirm_bored : float
        The same while bored (no new memory cell for ``boredom_time``): doors count too.
    boredom_time : float
        Seconds without entering a new memory cell before the explorer wanders off in a
        random open direction.
    compass_weight : float
        Per-step gain pulling the steering heading toward the compass (0 ignores it).
    realign_window : float
        A side wall within this of the tracked heading re-aligns it, radians.
    """

    cruise_speed: float = 0.4
    turn_rate: float = 0.8
    heading_gain: float = 1.5
    centring_gain: float = 0.8
    open_margin: float = 0.8
    gap_confirm: float = 0.75
    memory_cell: float = 1.0
    random_exit_probability: float = 0.1
    stuck_time: float = 10.0
    prefer_right: bool = True
    gap_confirm_bored: float = 0.3
    boredom_time: float = 60.0
    compass_weight: float = 0.02
    realign_window: float = 30.0 * _DEG


class _Mode(Enum):
    FOLLOW = "follow"
    ADVANCE = "advance"
    TURN = "turn"


@dataclass
class _Gap:
    """One side's opening tracker: armed after seeing a wall, then measures the gap."""

    armed: bool = False
    start: float | None = None
    handled: bool = False
    wall_distance: float = 1.0

    def update(self, is_open: bool, odometer: float, distance: float) -> None:
        if not is_open:
            self.armed = True
            self.start = None
            self.handled = False
            self.wall_distance = distance
        elif self.armed and self.start is None:
            self.start = odometer

    def length(self, odometer: float) -> float:
        return 0.0 if self.start is None else odometer - self.start

    def reset(self) -> None:
        self.armed = False
        self.start = None
        self.handled = False


class _WallFit:
    """Recent side-wall points in the odometry frame, for the wall's heading.

    Keeps running sums over the last ``size`` points (relative to the first point since
    the last reset, to keep them well conditioned) so the fit costs O(1) per step.
    """

    def __init__(self, size: int = 15) -> None:
        self.size = size
        self.points: deque[tuple[float, float]] = deque()
        self.last_range = math.nan
        self._ref = (0.0, 0.0)
        self._sums = [0.0, 0.0, 0.0, 0.0, 0.0]  # x, y, xx, yy, xy

    def _accumulate(self, x: float, y: float, sign: float) -> None:
        sums = self._sums
        sums[0] += sign * x
        sums[1] += sign * y
        sums[2] += sign * x * x
        sums[3] += sign * y * y
        sums[4] += sign * x * y

    def add(self, x: float, y: float, r: float) -> None:
        if math.isfinite(self.last_range) and abs(r - self.last_range) > 0.15:
            self.clear()
        self.last_range = r
        if not self.points:
            self._ref = (x, y)
        local = (x - self._ref[0], y - self._ref[1])
        self.points.append(local)
        self._accumulate(*local, 1.0)
        if len(self.points) > self.size:
            self._accumulate(*self.points.popleft(), -1.0)

    def clear(self) -> None:
        self.points.clear()
        self.last_range = math.nan
        self._sums = [0.0, 0.0, 0.0, 0.0, 0.0]

    def heading(self) -> float | None:
        """Direction of the fitted line (mod pi), or None if too short or too rough."""
        count = len(self.points)
        if count < 8:
            return None
        sx, sy, sxx, syy, sxy = self._sums
        mx, my = sx / count, sy / count
        cxx = sxx / count - mx * mx
        cyy = syy / count - my * my
        cxy = sxy / count - mx * my
        # eigenvalues of the 2x2 covariance: spread along and across the line
        mid = 0.5 * (cxx + cyy)
        rad = math.hypot(0.5 * (cxx - cyy), cxy)
        along, across = mid + rad, max(mid - rad, 0.0)
        extent = math.sqrt(12.0 * along)  # length of evenly spread points
        if extent < 0.3 or math.sqrt(across) > 0.02:
            return None
        return 0.5 * math.atan2(2.0 * cxy, cxx - cyy)


class Explorer:
    """Follows corridors and walls; at junctions prefers the least visited exit.

    Dedeoglu et al. (1999) §2.2.1: the robot traverses corridors, turning only when the path is
    blocked, prefers right turns to left turns, and U-turns at dead ends. To cover a
    whole building rather than circle one loop, the explorer also remembers where it has
    been (a visit count per ``memory_cell`` square of its own dead-reckoning frame) and
    takes the exit whose next few metres it has visited least, breaking ties right,
    straight, left, back. When the robot has a compass, headings (steering and the
    memory's dead reckoning) are the odometry's pulled toward the compass, so the gyro's
    drift neither bends the memory nor misaligns turns.

    Parameters
    ----------
    spec : SonarRingSpec
    config : ExplorerConfig
    rng : Generator, int or None
        For the occasional random exit.
    """

    def __init__(
        self,
        spec: SonarRingSpec,
        config: ExplorerConfig | None = None,
        rng: np.random.Generator | int | None = None,
    ) -> None:
        self.config = config or ExplorerConfig()
        self._rng = np.random.default_rng(rng)
        self.view = SonarView(spec)
        self.visits: dict[tuple[int, int], int] = {}
        self.mode = _Mode.FOLLOW
        self.target: float | None = None
        self.width = 2.0
        self.odometer = 0.0
        self._last_xy: tuple[float, float] | None = None
        self._left = _Gap()
        self._right = _Gap()
        self._fits = (_WallFit(), _WallFit())
        self._advance: PointToPoint | None = None
        self._after_advance = 0.0
        self._progress = (0.0, 0.0)  # (time, odometer) of the last progress check
        self.position = (0.0, 0.0)  # odometry distances with the steering heading
        self._last_odom_theta = 0.0
        self._offset = 0.0  # steering heading minus odometry heading
        self._offset_ready = False
        self._last_decision = -math.inf  # odometer at the last junction decision
        self._last_turn: float | None = None  # the side turn of that decision, if any
        self._last_new_cell = 0.0  # time a memory cell was first entered
        self._bored = False
        self._axis_vec = (0.0, 0.0)  # running mean of exp(4i * wall heading)
        self.decisions: list[tuple[float, str]] = []

    def _heading(self, odom_theta: float, compass: float | None) -> float:
        """Heading the explorer steers by: odometry, pulled toward the compass if any.

        The gyro's bias makes the odometry heading drift (Dedeoglu et al. 1999 Fig. 5); the compass
        does not drift but is coarse (2 degrees) and noisy. A complementary filter keeps
        the odometry's smoothness and the compass's long-term truth: the offset between
        them is low-passed with ``compass_weight`` per step.
        """
        if compass is not None and self.config.compass_weight > 0:
            err = normalize_angle(compass - odom_theta - self._offset)
            if self._offset_ready:
                self._offset = normalize_angle(self._offset + self.config.compass_weight * err)
            else:
                self._offset = normalize_angle(compass - odom_theta)
                self._offset_ready = True
        return normalize_angle(odom_theta + self._offset)

    # ---- memory
    def _cell(self, x: float, y: float) -> tuple[int, int]:
        c = self.config.memory_cell
        return (math.floor(x / c), math.floor(y / c))

    def visited(self, x: float, y: float) -> int:
        """Visit count (steps spent) of the memory cell holding point (x, y).

        Points are in the explorer's own dead-reckoning frame (:attr:`position`):
        odometry distances integrated along the compass-corrected heading; the odometry
        frame itself when the robot has no compass.
        """
        return self.visits.get(self._cell(x, y), 0)

    def _exit_score(self, x: float, y: float, heading: float) -> int:
        c, s = math.cos(heading), math.sin(heading)
        return sum(self.visited(x + d * c, y + d * s) for d in _EXIT_PROBES)

    # ---- main loop
    def command(self, frame: SensorFrame, safe_active: bool = False) -> Command:
        """The explorer's wish for this frame.

        Parameters
        ----------
        frame : SensorFrame
            Only ``t``, ``odom_pose`` and ``ranges`` are used.
        safe_active : bool
            Whether the safe navigator overrode the last command.
        """
        cfg = self.config
        pose = frame.odom_pose
        x, y, odom_theta = float(pose[0]), float(pose[1]), float(pose[2])
        theta = self._heading(odom_theta, frame.compass)
        if self._last_xy is not None:
            dx, dy = x - self._last_xy[0], y - self._last_xy[1]
            step = math.hypot(dx, dy)
            self.odometer += step
            # dead reckoning again, with the compass-corrected heading: the odometry's
            # distances are good, its heading drifts (Dedeoglu et al. 1999 §2.3.1)
            if dx * math.cos(odom_theta) + dy * math.sin(odom_theta) < 0:
                step = -step
            mid = theta - 0.5 * normalize_angle(odom_theta - self._last_odom_theta)
            self.position = (
                self.position[0] + step * math.cos(mid),
                self.position[1] + step * math.sin(mid),
            )
        self._last_xy = (x, y)
        self._last_odom_theta = odom_theta
        key = self._cell(*self.position)
        count = self.visits.get(key, 0)
        self.visits[key] = count + 1
        if count == 0:
            self._last_new_cell = frame.t
            self._bored = False
        view = self.view
        view.update(frame.ranges)
        if self.target is None:
            self.target = theta

        d_left, d_right = view.d_left, view.d_right
        half = 0.5 * self.width
        open_at = half + cfg.open_margin
        left_open = d_left > open_at or view.max_range_at(view.left)
        right_open = d_right > open_at or view.max_range_at(view.right)
        if not left_open and not right_open and self.mode is _Mode.FOLLOW:
            self.width += 0.05 * (min(d_left + d_right, 4.0) - self.width)

        if self._stuck(frame.t, safe_active):
            return self._unstick(theta, frame.t)
        if not self._bored and frame.t - self._last_new_cell > cfg.boredom_time:
            # nothing new for a while (a room, a loop the memory cannot tell apart): head
            # for a random open direction and take narrower openings (doors) as exits
            self._bored = True
            return self._wander(theta)

        if self.mode is _Mode.TURN:
            err = normalize_angle(self.target - theta)
            if abs(err) < 3 * _DEG:
                self._start_follow()
            else:
                return Command(0.0, max(-cfg.turn_rate, min(cfg.turn_rate, 2.0 * err)))

        if self.mode is _Mode.ADVANCE and self._advance is not None:
            if self._advance.done(pose) or view.d_front < _junction_reach(half):
                self._begin_turn(self._after_advance)
                return Command(0.0, 0.0)
            return self._advance.command(pose, cfg.turn_rate)

        # FOLLOW
        self._left.update(left_open, self.odometer, d_left)
        self._right.update(right_open, self.odometer, d_right)
        self._fit_walls(x, y, odom_theta, left_open, right_open)

        reach = _junction_reach(half)  # stop at a junction's centre; not far off in halls
        if view.d_front < reach or (safe_active and view.d_front < reach + _SAFE_EXTRA_REACH):
            return self._decide(x, y, theta, left_open, right_open, front_open=False)
        confirm = cfg.gap_confirm_bored if self._bored else cfg.gap_confirm
        for side, gap in (("right", self._right), ("left", self._left)):
            if not gap.handled and gap.length(self.odometer) >= confirm:
                gap.handled = True
                return self._decide(
                    x, y, theta, left_open, right_open, front_open=True, trigger=side
                )
        return self._follow(theta, d_left, d_right, left_open, right_open)

    def _follow(
        self, theta: float, d_left: float, d_right: float, left_open: bool, right_open: bool
    ) -> Command:
        cfg = self.config
        assert self.target is not None
        half = 0.5 * self.width
        if not left_open and not right_open:
            offset = 0.5 * (d_left - d_right)  # > 0: the robot is right of centre
        elif not right_open:
            offset = half - d_right
        elif not left_open:
            offset = d_left - half
        else:
            offset = 0.0
        wanted = self.target + max(-0.35, min(0.35, cfg.centring_gain * offset))
        err = normalize_angle(wanted - theta)
        omega = max(-cfg.turn_rate, min(cfg.turn_rate, cfg.heading_gain * err))
        slow = self.view.d_front - _junction_reach(half)  # slow down over the last metre
        v = cfg.cruise_speed * max(0.3, min(1.0, slow))
        if abs(err) > 0.3:
            v *= 0.5
        return Command(v, omega)

    def _fit_walls(
        self, x: float, y: float, theta: float, left_open: bool, right_open: bool
    ) -> None:
        assert self.target is not None
        view = self.view
        estimates = []
        for fit, index, is_open in (
            (self._fits[0], view.left, left_open),
            (self._fits[1], view.right, right_open),
        ):
            if is_open:
                fit.clear()
                continue
            angle, ox, oy = view.geometry[index]
            a = theta + angle
            c, s = math.cos(theta), math.sin(theta)
            r = view.values[index]
            px = x + c * ox - s * oy + r * math.cos(a)
            py = y + s * ox + c * oy + r * math.sin(a)
            fit.add(px, py, r)
            wall = fit.heading()
            if wall is not None:
                # the wall's direction (mod pi), in the steering frame, closest to the target
                diff = normalize_angle(wall + self._offset - self.target)
                if diff > 0.5 * math.pi:
                    diff -= math.pi
                elif diff < -0.5 * math.pi:
                    diff += math.pi
                if abs(diff) < self.config.realign_window:
                    estimates.append(diff)
        if estimates:
            correction = sum(estimates) / len(estimates)
            self.target = normalize_angle(self.target + 0.1 * correction)
            # the building's axis (corridors are orthogonal, Dedeoglu et al. 1999 §2.3.1), mod 90
            # deg
            wall = self.target + correction
            self._axis_vec = (
                0.98 * self._axis_vec[0] + 0.02 * math.cos(4.0 * wall),
                0.98 * self._axis_vec[1] + 0.02 * math.sin(4.0 * wall),
            )

    def _decide(
        self,
        x: float,
        y: float,
        theta: float,
        left_open: bool,
        right_open: bool,
        front_open: bool,
        trigger: str | None = None,
    ) -> Command:
        cfg = self.config
        assert self.target is not None
        if not front_open and self.odometer - self._last_decision < _REDECIDE_DISTANCE:
            if self._last_turn is not None:
                # the side exit just taken is blocked (a door seen edge-on, a niche): undo
                # the turn and carry on along the corridor as before
                turn, self._last_turn = -self._last_turn, None
                self.decisions.append((self.odometer, "undo"))
                self._last_decision = self.odometer
                self._begin_turn(turn)
                self._left.handled = self._right.handled = True
                return Command(0.0, 0.0)
            # blocked again right after turning: trust the sonar, not the turn
            return self._unstick(theta, -1.0)
        self._last_decision = self.odometer
        self._last_turn = None
        back_exit = _Exit("back", math.pi)
        options: list[_Exit] = []
        if right_open:
            options.append(_Exit("right", -0.5 * math.pi))
        if front_open:
            options.append(_Exit("forward", 0.0))
        if left_open:
            options.append(_Exit("left", 0.5 * math.pi))
        order = ["right", "forward", "left"] if cfg.prefer_right else ["left", "forward", "right"]
        options.sort(key=lambda o: order.index(o.name))
        choice: _Exit
        if not options:
            choice = back_exit
        else:
            scored: list[_ScoredExit] = []
            for rank, option in enumerate(options):
                heading = normalize_angle(self.target + option.turn)
                # probe from the junction's centre: half a width ahead for a side exit
                score = self._exit_score(*self.position, heading)
                scored.append(_ScoredExit(_visit_level(score), rank, option.name, option.turn))
            back = self._exit_score(*self.position, normalize_angle(self.target + back_exit.turn))
            back_level = _visit_level(back)
            scored.sort()
            best = scored[0]
            if best.level > back_level + 1 and not front_open:
                choice = back_exit
            elif best.level >= _WELL_KNOWN_LEVEL:
                # every way out is well known (a room, a loop): a random walk among the
                # least visited finds the way out that preference order never takes
                near_best = [o for o in scored if o.level <= best.level + 1]
                if back_level <= best.level + 1:
                    near_best.append(_ScoredExit(back_level, _BACK_RANK, *back_exit))
                choice = near_best[int(self._rng.integers(len(near_best)))].exit
            elif self._rng.random() < cfg.random_exit_probability:
                # now and then ignore the preference order, among exits about as new
                fresh = [o for o in scored if o.level <= best.level + 1]
                choice = fresh[int(self._rng.integers(len(fresh)))].exit
            else:
                choice = best.exit
        self.decisions.append((self.odometer, choice.name))
        name, turn = choice
        if name in ("left", "right"):
            self._last_turn = turn
        if name == "forward":
            if trigger == "right":
                self._left.handled = True
            elif trigger == "left":
                self._right.handled = True
            return self._follow(theta, self.view.d_left, self.view.d_right, True, True)
        if front_open and trigger is not None and name in ("left", "right"):
            gap = self._right if name == "right" else self._left
            # the branch's centre: half a width past where the gap began, less what the
            # cone's edge rays hid of it
            index = self.view.right if name == "right" else self.view.left
            _, ahead_of_centre, aside = self.view.geometry[index]
            # the transducer, not the centre, saw the gap begin
            sensed = max(gap.wall_distance - abs(aside), 0.0)
            hidden = sensed * math.tan(self.view.half_cone)
            start = gap.start if gap.start is not None else self.odometer
            remaining = (
                start + max(0.5 * self.width - hidden, 0.0) + ahead_of_centre - self.odometer
            )
            if remaining > 0.05:
                c, s = math.cos(theta), math.sin(theta)
                self._advance = PointToPoint((x + remaining * c, y + remaining * s), 0.25)
                self._after_advance = turn
                self.mode = _Mode.ADVANCE
                return self._advance.command(np.array([x, y, theta]), cfg.turn_rate)
        self._begin_turn(turn)
        return Command(0.0, 0.0)

    def _begin_turn(self, turn: float) -> None:
        assert self.target is not None
        self.target = normalize_angle(self.target + turn)
        self.mode = _Mode.TURN
        self._advance = None

    def _start_follow(self) -> None:
        self.mode = _Mode.FOLLOW
        self._left.reset()
        self._right.reset()
        for fit in self._fits:
            fit.clear()

    def _stuck(self, t: float, safe_active: bool) -> bool:
        last_t, last_odo = self._progress
        if self.odometer - last_odo > 0.3 or self.mode is _Mode.TURN:
            self._progress = (t, self.odometer)
            return False
        return t - last_t > self.config.stuck_time

    def _snap(self, heading: float) -> float:
        """Turn a heading onto the building's axes if it is within 30 degrees of one."""
        ax, ay = self._axis_vec
        if math.hypot(ax, ay) < 0.3:
            return heading  # no confident axis yet
        axis = 0.25 * math.atan2(ay, ax)
        quarter = 0.5 * math.pi
        snapped = axis + round((heading - axis) / quarter) * quarter
        if abs(normalize_angle(snapped - heading)) < 30 * _DEG:
            return normalize_angle(snapped)
        return heading

    def _wander(self, theta: float) -> Command:
        """Turn toward a random clearly open beam (the most open one if none is)."""
        view = self.view
        open_beams = np.flatnonzero(view.distances > 2.0)
        if open_beams.size:
            pick = int(open_beams[int(self._rng.integers(open_beams.size))])
        else:
            pick = int(np.argmax(view.distances))
        self.target = self._snap(normalize_angle(theta + float(view.spec.angles[pick])))
        self.mode = _Mode.TURN
        self.decisions.append((self.odometer, "wander"))
        return Command(0.0, 0.0)

    def _unstick(self, theta: float, t: float) -> Command:
        """Turn to the more open side, or back if neither side is open (t < 0: keep the
        progress clock). Diagonal beams are not trusted: a wall met at a grazing angle
        reads max range (specular reflection)."""
        view = self.view
        left, right = view.d_left, view.d_right
        if max(left, right) > min(0.5 * self.width, _HALF_WIDTH_CAP) + 0.5:
            turn = 0.5 * math.pi if left >= right else -0.5 * math.pi
        else:
            turn = math.pi
        self.target = self._snap(normalize_angle(theta + turn))
        self.mode = _Mode.TURN
        if t >= 0:
            self._progress = (t, self.odometer)
        self._last_decision = self.odometer
        self.decisions.append((self.odometer, "unstick"))
        return Command(0.0, 0.0)
