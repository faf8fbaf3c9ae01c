"""What the sonar ring says about the robot's surroundings, for the behaviours."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from robots.behaviours._common import _DEG
from robots.errors import RobotsError
from robots.types import SonarRingSpec
from schemas import normalize_angle

__all__ = ["SonarView"]


class SonarView:
    """What the ring says about the robot's surroundings, frame after frame.

    Keeps the last valid reading of each transducer (a dropout, NaN, repeats it) and
    turns ranges into distances from the robot's centre along each beam.

    Parameters
    ----------
    spec : SonarRingSpec
        The ring; needs a transducer within 25 degrees of each side and one within 20
        degrees of straight ahead.
    """

    def __init__(self, spec: SonarRingSpec) -> None:
        self.spec = spec
        angles = spec.angles
        dirs = np.column_stack([np.cos(angles), np.sin(angles)])
        # distance from the centre along the beam = offset projected on the beam + range
        self._base = np.einsum("ij,ij->i", spec.offsets, dirs)
        left_err = np.abs(np.vectorize(normalize_angle)(angles - 0.5 * math.pi))
        right_err = np.abs(np.vectorize(normalize_angle)(angles + 0.5 * math.pi))
        if left_err.min() > 25 * _DEG or right_err.min() > 25 * _DEG:
            raise RobotsError("the explorer needs a sonar within 25 degrees of each side")
        self.left = int(np.argmin(left_err))
        self.right = int(np.argmin(right_err))
        self.front = np.flatnonzero(np.abs(angles) <= 20 * _DEG)
        if self.front.size == 0:
            raise RobotsError("the explorer needs a sonar within 20 degrees of straight ahead")
        self.ahead = np.flatnonzero(np.abs(angles) < 60 * _DEG)
        self.left_half = np.flatnonzero((angles > 0) & (angles < math.pi))
        self.right_half = np.flatnonzero(angles < 0)
        self.half_cone = 0.5 * spec.cone_width
        self.ranges = np.full(spec.count, spec.max_range)
        self.distances = self._base + self.ranges
        # (angle, x, y) of each transducer as plain floats, for per-step arithmetic
        self.geometry: list[tuple[float, float, float]] = [
            (float(a), float(o[0]), float(o[1])) for a, o in zip(angles, spec.offsets, strict=True)
        ]
        self._front_list = self.front.tolist()
        self._ahead_list = self.ahead.tolist()
        self._dist: list[float] = self.distances.tolist()
        self.values: list[float] = self.ranges.tolist()

    def update(self, ranges: NDArray[np.float64]) -> None:
        """Take a new set of readings (NaN keeps the previous one)."""
        ok = np.isfinite(ranges)
        self.ranges = np.where(ok, ranges, self.ranges)
        self.distances = self._base + self.ranges
        self._dist = self.distances.tolist()
        self.values = self.ranges.tolist()

    def nearest_ahead(self) -> float:
        """Smallest reading of the beams within 60 degrees of ahead, metres."""
        values = self.values
        return min(values[i] for i in self._ahead_list) if self._ahead_list else math.inf

    @property
    def d_left(self) -> float:
        """Distance from the centre to the left wall along the left beam, metres."""
        return self._dist[self.left]

    @property
    def d_right(self) -> float:
        """Distance from the centre to the right wall along the right beam, metres."""
        return self._dist[self.right]

    @property
    def d_front(self) -> float:
        """Nearest thing straight ahead, metres from the centre."""
        dist = self._dist
        return min(dist[i] for i in self._front_list)

    def max_range_at(self, index: int) -> bool:
        """Whether transducer ``index`` reads no echo."""
        return self.values[index] >= self.spec.max_range - 1e-6
