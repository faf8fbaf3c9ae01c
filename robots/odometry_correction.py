"""On-line heading and lateral drift correction in orthogonal corridors (Dedeoglu et al. 1999)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from robots.errors import RobotsError
from schemas import normalize_angle

__all__ = [
    "CorrectorConfig",
    "OdometryCorrectionError",
    "OdometryCorrector",
    "snap_to_axes",
]

QUARTER = math.pi / 2.0


class OdometryCorrectionError(RobotsError):
    """Bad parameters or measurements for the odometry corrector."""


def snap_to_axes(heading: float, reference: float) -> float:
    """The building axis (reference + k * 90 degrees) nearest to ``heading``, radians."""
    k = round((heading - reference) / QUARTER)
    return normalize_angle(reference + k * QUARTER)


def _wrap_quarter(angle: float) -> float:
    """Angle wrapped to [-45, 45) degrees: the deviation from the nearest building axis."""
    return (angle + math.pi / 4.0) % QUARTER - math.pi / 4.0


@dataclass(frozen=True)
class CorrectorConfig:
    """Gains of :class:`OdometryCorrector` (our choices; Dedeoglu et al. 1999 gives no numbers).

    Attributes
    ----------
    heading_gain : float
        Share of a corridor's heading discrepancy corrected at once (0..1].
    bias_gain : float
        Gain of the integral term that learns the gyro's rate bias, per second of
        heading discrepancy per second between observations.
    max_discrepancy : float
        Corridor observations farther than this from any building axis are ignored
        (not a straight corridor of the building grid), radians.
    lateral_gain : float
        Share of a lateral centreline discrepancy corrected at once (0..1].
    compass_gain : float
        Per-frame weight of the compass in a complementary filter on the heading.
    compass_bound : float
        The heading estimate is never let further than this from the compass, radians
        (Dedeoglu et al. 1999: a 2 degree compass; our bound adds noise).
    """

    heading_gain: float = 0.5
    bias_gain: float = 0.1
    max_discrepancy: float = math.radians(15.0)
    lateral_gain: float = 0.5
    compass_gain: float = 0.01
    compass_bound: float = math.radians(5.0)

    def __post_init__(self) -> None:
        for key in ("heading_gain", "lateral_gain"):
            value = getattr(self, key)
            if not 0.0 < value <= 1.0:
                raise OdometryCorrectionError(f"{key} must be in (0, 1], got {value}")
        if self.bias_gain < 0 or self.compass_gain < 0 or self.compass_bound <= 0:
            raise OdometryCorrectionError("bias_gain, compass_gain >= 0 and compass_bound > 0")


class OdometryCorrector:
    """The Odometry Correction behaviour and Position Integrator (Dedeoglu et al. 1999, Figs. 6-7).

    Two assumptions of Dedeoglu et al. 1999 §2.3.1: corridors are straight and orthogonal to each
    other. The first corridor fixes the building's axes in the map frame (``reference``);
    every later corridor observation should lie along one of them, and the discrepancy is
    heading drift. Part of it is corrected at once (``heading_gain``), and an integral
    term learns the gyro's rate bias so that a constant bias is removed altogether. While
    the robot follows one corridor its centreline keeps one lateral coordinate, so a drift
    of the measured centreline is lateral position drift (the "banana" of Dedeoglu et al. 1999 Fig.
    5).
    With a compass, a complementary filter keeps the heading within ``compass_bound`` of
    the compass (Dedeoglu et al. 1999 §2.1: 2 degree resolution).

    The corrector does not own the pose: :meth:`rate_bias` is subtracted from the yaw
    increments by the integrator, and the ``observe_*`` methods return corrections for it to
    apply.

    Parameters
    ----------
    config : CorrectorConfig, optional
    reference : float, optional
        Heading of one building axis in the map frame, radians; learned from the first
        corridor when omitted.
    """

    def __init__(self, config: CorrectorConfig | None = None, reference: float | None = None):
        self.config = config or CorrectorConfig()
        self.reference = None if reference is None else normalize_angle(reference)
        self.bias = 0.0
        """Estimated gyro rate bias, rad/s (subtract from measured yaw rates)."""
        self._last_t: float | None = None
        self.heading_corrections = 0
        self.total_heading_correction = 0.0

    def rate_bias(self) -> float:
        """The current gyro bias estimate, rad/s."""
        return self.bias

    def observe_corridor(self, measured_heading: float, t: float) -> float:
        """A corridor was seen along ``measured_heading`` (map frame, radians) at time t.

        Parameters
        ----------
        measured_heading : float
            Mean heading of the corridor's walls in the map frame, either direction.
        t : float
            Seconds.

        Returns
        -------
        float
            Heading correction to add to the robot's heading estimate, radians; 0 when the
            observation sets the reference or is too far from every axis.
        """
        cfg = self.config
        if self.reference is None:
            self.reference = normalize_angle(measured_heading)
            self._last_t = t
            return 0.0
        error = _wrap_quarter(measured_heading - self.reference)
        if abs(error) > cfg.max_discrepancy:
            return 0.0
        dt = t - self._last_t if self._last_t is not None else 0.0
        self._last_t = t
        if dt > 0.0:
            # The walls appear rotated by +error because the heading estimate drifted by
            # +error: a positive error means the gyro over-reads the yaw rate.
            self.bias += cfg.bias_gain * error / max(dt, 1.0)
        correction = -cfg.heading_gain * error
        self.heading_corrections += 1
        self.total_heading_correction += abs(correction)
        return correction

    def observe_compass(self, heading: float, compass: float) -> float:
        """Heading correction from a compass reading (both radians in the compass frame).

        Returns
        -------
        float
            Correction to add to ``heading``: a small step towards the compass, and
            whatever is needed to bring it within ``compass_bound``.
        """
        cfg = self.config
        diff = normalize_angle(compass - heading)
        step = cfg.compass_gain * diff
        rest = diff - step
        if abs(rest) > cfg.compass_bound:
            step += rest - math.copysign(cfg.compass_bound, rest)
        return step

    def lateral_correction(self, expected: float, measured: float) -> float:
        """Shift along the corridor's normal that brings a measured centreline back.

        Parameters
        ----------
        expected : float
            Lateral coordinate of the corridor's centreline when first seen, metres.
        measured : float
            Lateral coordinate measured now, metres.

        Returns
        -------
        float
            Metres to add to the robot's lateral coordinate.
        """
        return -self.config.lateral_gain * (measured - expected)

    def axis_of(self, heading: float) -> float:
        """The building axis nearest to a heading (the heading itself before any corridor)."""
        if self.reference is None:
            return normalize_angle(heading)
        return snap_to_axes(heading, self.reference)
