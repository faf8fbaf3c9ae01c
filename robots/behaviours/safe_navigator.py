"""The safe navigator of Dedeoglu et al. 1999 §2.2.1: objects too close push the robot away."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robots.behaviours._common import _DEG
from robots.behaviours.command import Command
from robots.behaviours.sonar_view import SonarView

__all__ = ["SafeNavigator", "SafetyConfig"]


@dataclass(frozen=True)
class SafetyConfig:
    """When the safe navigator takes over (Dedeoglu et al. 1999: objects too close push away).

    Attributes
    ----------
    front_distance : float
        A reading below this on a beam within 60 degrees of ahead stops forward motion,
        metres from the transducer.
    side_distance : float
        A reading below this on any other beam steers away, metres.
    backoff_distance : float
        Below this ahead, the robot backs off slowly, metres.
    turn_rate : float
        Yaw rate while avoiding, rad/s.
    stall_steps : int
        Steps of forward command without odometry progress that count as a stall.
    """

    front_distance: float = 0.3
    side_distance: float = 0.12
    backoff_distance: float = 0.12
    turn_rate: float = 0.8
    stall_steps: int = 3


class SafeNavigator:
    """Keeps the robot clear of obstacles using only proximity readings and odometry.

    Objects too close push the robot away (Dedeoglu et al. 1999 §2.2.1). A sonar cannot see a wall
    it meets at a grazing angle (specular reflection), so the navigator also watches for
    a stall, as a robot's motor controller does: forward commands that the odometry
    shows going nowhere. Then it backs off and turns toward the more open side.

    Parameters
    ----------
    config : SafetyConfig
    """

    def __init__(self, config: SafetyConfig | None = None) -> None:
        self.config = config or SafetyConfig()
        self._last_xy: tuple[float, float] | None = None
        self._last_v = 0.0
        self._stalled = 0
        self._escape: list[Command] = []
        self._turn_sign = 0.0  # avoiding turn direction, kept while the episode lasts
        self.stalls = 0

    def note(self, command: Command) -> None:
        """Tell the navigator which command was finally sent (to detect stalls)."""
        self._last_v = command.v

    def command(
        self, view: SonarView, odom_pose: NDArray[np.float64] | None = None
    ) -> Command | None:
        """An avoiding command, or None when nothing is too close."""
        cfg = self.config
        r = view.ranges
        if odom_pose is not None:
            xy = (float(odom_pose[0]), float(odom_pose[1]))
            if self._last_xy is not None and self._last_v > 0.05:
                moved = math.hypot(xy[0] - self._last_xy[0], xy[1] - self._last_xy[1])
                self._stalled = self._stalled + 1 if moved < 0.002 else 0
            else:
                self._stalled = 0
            self._last_xy = xy
            if self._stalled >= cfg.stall_steps and not self._escape:
                self.stalls += 1
                left = float(r[view.left_half].sum()) / max(view.left_half.size, 1)
                right = float(r[view.right_half].sum()) / max(view.right_half.size, 1)
                turn = cfg.turn_rate if left >= right else -cfg.turn_rate
                self._escape = [Command(0.0, turn)] * 8 + [Command(-0.1, 0.0)] * 6
                self._stalled = 0
        if self._escape:
            return self._escape.pop()
        nearest_ahead = view.nearest_ahead()
        near_front = nearest_ahead < cfg.front_distance
        near_side = min(view.values) < cfg.side_distance
        if not (near_front or near_side):
            self._turn_sign = 0.0
            return None
        if not self._turn_sign:
            # choose once per episode (readings flicker: specular beams read max range),
            # away from the nearest thing, then keep turning that way until clear
            bearing = float(view.spec.angles[int(np.argmin(r))])
            if abs(bearing) > 5 * _DEG:
                self._turn_sign = -1.0 if bearing > 0 else 1.0
            else:  # dead ahead: toward the more open half
                left = float(r[view.left_half].sum()) / max(view.left_half.size, 1)
                right = float(r[view.right_half].sum()) / max(view.right_half.size, 1)
                self._turn_sign = 1.0 if left >= right else -1.0
        turn = self._turn_sign * cfg.turn_rate
        if near_front:
            v = -0.05 if nearest_ahead < cfg.backoff_distance else 0.0
            return Command(v, turn)
        # something at the side only: keep going slowly, turn away from it
        nearest = int(np.argmin(r))
        away = -1.0 if view.spec.angles[nearest] > 0 else 1.0
        return Command(0.15, away * 0.5 * cfg.turn_rate)
