"""Value types passed from the simulator (or a log) to the robot's mapper.

This is the one interface between the two halves of :mod:`robots`: the simulation
(world, kinematics, sensors, behaviours) produces :class:`SensorFrame` objects, and the
mapping side (local grid, landmark detectors, topological map) consumes them. A log
replay produces the same frames, so the mapper cannot tell a simulated robot from a
recorded one.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["GroundTruthLandmark", "SensorFrame", "SonarRingSpec"]


@dataclass(frozen=True)
class SonarRingSpec:
    """Geometry and limits of a ring of sonar transducers.

    Attributes
    ----------
    angles : ndarray of shape (n,), float
        Pointing direction of each transducer in the robot frame, radians (0 = forward,
        positive = left, REP 103).
    offsets : ndarray of shape (n, 2), float
        Position of each transducer in the robot frame, metres.
    cone_width : float
        Full opening angle of each beam, radians (the CRS report uses 50 degrees).
    min_range, max_range : float
        Closest and farthest range the transducer reports, metres. A reading equal to
        ``max_range`` means "no echo".
    """

    angles: NDArray[np.float64]
    offsets: NDArray[np.float64]
    cone_width: float
    min_range: float
    max_range: float

    @property
    def count(self) -> int:
        """Number of transducers."""
        return int(self.angles.shape[0])


@dataclass(frozen=True)
class SensorFrame:
    """Everything a robot senses at one instant.

    Attributes
    ----------
    t : float
        Time, seconds since the robot started.
    odom_pose : ndarray of shape (3,), float
        The robot's dead-reckoned pose (x m, y m, theta rad) in its odometry frame, which
        is its start pose; drifts with wheel slip and gyro bias.
    ranges : ndarray of shape (n,), float
        One range per transducer of ``sonar``, metres; ``sonar.max_range`` means no echo,
        NaN means the transducer did not fire (dropout).
    sonar : SonarRingSpec
        The ring that produced ``ranges``.
    compass : float or None
        Compass heading, radians in the world's compass frame (x east, y north),
        quantised to the compass resolution; None when the robot has no compass.
    true_pose : ndarray of shape (3,) or None
        Ground-truth pose in the world frame. For benchmarks and tests only: the mapper
        must never read it.
    """

    t: float
    odom_pose: NDArray[np.float64]
    ranges: NDArray[np.float64]
    sonar: SonarRingSpec
    compass: float | None = None
    true_pose: NDArray[np.float64] | None = None


@dataclass(frozen=True)
class GroundTruthLandmark:
    """A landmark that truly exists in a world, for scoring detections.

    Attributes
    ----------
    id : str
        Unique within the world.
    kind : str
        One of :data:`schemas.NODE_KINDS`.
    x, y : float
        World position, metres.
    exits : tuple of float
        Headings of the corridors leaving it, radians in the world frame.
    attributes : mapping of str to str, int, float or bool
        Extra facts (docs/worlds.md): doors carry ``state`` ("open" or "closed") and
        ``detectable`` (False for closed doors, which a sonar cannot see). Not part of
        the hash, so landmarks stay usable in sets.
    """

    id: str
    kind: str
    x: float
    y: float
    exits: tuple[float, ...] = field(default_factory=tuple)
    attributes: Mapping[str, str | int | float | bool] = field(default_factory=dict, hash=False)

    @property
    def detectable(self) -> bool:
        """Whether a sonar robot can detect it (False for closed doors)."""
        return bool(self.attributes.get("detectable", True))
