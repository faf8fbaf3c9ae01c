"""Point-to-point navigation of Dedeoglu et al. 1999 §2.2.1: short open-loop moves on odometry."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from robots.behaviours.command import Command
from schemas import normalize_angle

__all__ = ["PointToPoint"]


class PointToPoint:
    """Short open-loop moves on odometry alone (Dedeoglu et al. 1999 §2.2.1): drive to a point.

    Parameters
    ----------
    target : (x, y)
        Goal in the odometry frame, metres.
    speed : float
        Cruise speed, m/s.
    tolerance : float
        Done within this distance, metres.
    """

    def __init__(
        self, target: tuple[float, float], speed: float = 0.3, tolerance: float = 0.05
    ) -> None:
        self.target = target
        self.speed = speed
        self.tolerance = tolerance

    def done(self, odom_pose: NDArray[np.float64]) -> bool:
        """Whether the goal is reached (or passed)."""
        dx = self.target[0] - float(odom_pose[0])
        dy = self.target[1] - float(odom_pose[1])
        ahead = dx * math.cos(odom_pose[2]) + dy * math.sin(odom_pose[2])
        return math.hypot(dx, dy) <= self.tolerance or ahead < 0

    def command(self, odom_pose: NDArray[np.float64], turn_rate: float = 0.8) -> Command:
        """Turn toward the goal and drive, slowing near it."""
        dx = self.target[0] - float(odom_pose[0])
        dy = self.target[1] - float(odom_pose[1])
        err = normalize_angle(math.atan2(dy, dx) - float(odom_pose[2]))
        omega = max(-turn_rate, min(turn_rate, 1.5 * err))
        v = self.speed * min(1.0, math.hypot(dx, dy) / 0.3) if abs(err) < 0.5 else 0.0
        return Command(max(v, 0.05) if abs(err) < 0.5 else 0.0, omega)
