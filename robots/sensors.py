"""Simulated sensors: a sonar ring with specular reflection, drifting odometry, a compass.

Every random effect draws from an injected generator, and every figure is a field of a
frozen config with a ``noiseless()`` variant for tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robots.errors import RobotsError
from robots.types import SonarRingSpec
from robots.world import World
from schemas import normalize_angle

__all__ = [
    "SONAR_PRESETS",
    "Compass",
    "CompassConfig",
    "Odometry",
    "OdometryConfig",
    "SonarConfig",
    "SonarModel",
    "pioneer16_ring",
    "pioneer_at_ring",
    "sonar_preset",
    "uniform_ring",
]

_DEG = math.pi / 180.0

DEFAULT_CONE = 30.0 * _DEG
"""Full beam opening of the presets: about the 30 degree main lobe of the Polaroid
transducers on Pioneer robots (the CRS report uses 50 degrees for its SRF05; configurable)."""
DEFAULT_MIN_RANGE = 0.03
"""Metres, the CRS report §III.B."""
DEFAULT_MAX_RANGE = 5.0
"""Metres; the CRS report uses 4 m, Pioneer sonars reach about 5 m."""


def _ring(
    angles_deg: ArrayLike,
    offsets: ArrayLike,
    cone_width: float,
    min_range: float,
    max_range: float,
) -> SonarRingSpec:
    if not 0 < cone_width < math.pi:
        raise RobotsError(f"cone_width must be in (0, pi) radians, got {cone_width}")
    if not 0 <= min_range < max_range:
        raise RobotsError(f"need 0 <= min_range < max_range, got {min_range}, {max_range}")
    return SonarRingSpec(
        angles=np.array([normalize_angle(a * _DEG) for a in np.asarray(angles_deg, float)]),
        offsets=np.asarray(offsets, dtype=np.float64).reshape(-1, 2),
        cone_width=float(cone_width),
        min_range=float(min_range),
        max_range=float(max_range),
    )


def pioneer_at_ring(
    cone_width: float = DEFAULT_CONE,
    min_range: float = DEFAULT_MIN_RANGE,
    max_range: float = DEFAULT_MAX_RANGE,
) -> SonarRingSpec:
    """Dedeoglu et al.'s (1999) Pioneer AT: 7 transducers pointing to the sides and front (§2.1).

    The paper gives the count and coverage only; the angles follow the Pioneer 1/AT
    layout (five forward at 15 degree spacing, one per side): -90, -30, -15, 0, 15, 30,
    90 degrees. Transducers sit on a 0.2 m arc around the centre (our choice).
    """
    angles = np.array([-90.0, -30.0, -15.0, 0.0, 15.0, 30.0, 90.0])
    rad = angles * _DEG
    offsets = np.column_stack([0.2 * np.cos(rad), 0.2 * np.sin(rad)])
    return _ring(angles, offsets, cone_width, min_range, max_range)


def pioneer16_ring(
    cone_width: float = DEFAULT_CONE,
    min_range: float = DEFAULT_MIN_RANGE,
    max_range: float = DEFAULT_MAX_RANGE,
) -> SonarRingSpec:
    """A 16-transducer ring laid out like a Pioneer 2/3 (two arrays of eight).

    Front array at 90, 50, 30, 10, -10, -30, -50, -90 degrees, rear array mirrored
    (90, 130, 150, 170, -170, -150, -130, -90). Offsets approximate a 0.4 x 0.36 m body.
    """
    front = np.array([90.0, 50.0, 30.0, 10.0, -10.0, -30.0, -50.0, -90.0])
    rear = np.array([-90.0, -130.0, -150.0, -170.0, 170.0, 150.0, 130.0, 90.0])
    angles = np.r_[front, rear]
    rad = angles * _DEG
    centre_x = np.r_[np.full(8, 0.1), np.full(8, -0.1)]
    offsets = np.column_stack([centre_x + 0.1 * np.cos(rad), 0.18 * np.sin(rad)])
    return _ring(angles, offsets, cone_width, min_range, max_range)


def uniform_ring(
    count: int = 24,
    radius: float = 0.2,
    cone_width: float = DEFAULT_CONE,
    min_range: float = DEFAULT_MIN_RANGE,
    max_range: float = DEFAULT_MAX_RANGE,
) -> SonarRingSpec:
    """``count`` transducers evenly around a circle (a B21- or Nomad-style ring).

    Transducer 0 points forward; the rest follow counter-clockwise.
    """
    if count < 1:
        raise RobotsError(f"a sonar ring needs at least one transducer, got {count}")
    angles = np.arange(count) * (360.0 / count)
    angles = np.where(angles > 180.0, angles - 360.0, angles)
    rad = angles * _DEG
    offsets = np.column_stack([radius * np.cos(rad), radius * np.sin(rad)])
    return _ring(angles, offsets, cone_width, min_range, max_range)


SONAR_PRESETS: tuple[str, ...] = ("pioneer_at", "pioneer16", "ring16", "ring24")
"""Names :func:`sonar_preset` knows: 7, 16, 16 and 24 transducers."""


def sonar_preset(name: str, cone_width: float = DEFAULT_CONE) -> SonarRingSpec:
    """A named sonar ring (see :data:`SONAR_PRESETS`).

    Parameters
    ----------
    name : str
        ``pioneer_at`` (7, Dedeoglu et al. 1999), ``pioneer16`` (Pioneer 2/3 layout), ``ring16`` or
        ``ring24`` (uniform rings).
    cone_width : float
        Full beam opening, radians.
    """
    if name == "pioneer_at":
        return pioneer_at_ring(cone_width)
    if name == "pioneer16":
        return pioneer16_ring(cone_width)
    if name == "ring16":
        return uniform_ring(16, cone_width=cone_width)
    if name == "ring24":
        return uniform_ring(24, cone_width=cone_width)
    raise RobotsError(f"unknown sonar preset {name!r}; choose one of {', '.join(SONAR_PRESETS)}")


# ------------------------------------------------------------------------ sonar
@dataclass(frozen=True)
class SonarConfig:
    """How a sonar beam turns geometry into a reading.

    Attributes
    ----------
    rays_per_cone : int
        Rays sampling each beam's cone, spread evenly across it; the nearest echo wins.
    range_noise : float
        Standard deviation of Gaussian range noise, metres (the CRS report §III.B: 0.01 m).
    critical_angle : float
        A ray meeting a surface farther than this from the normal is reflected away
        (specular reflection, the ConForM report §3) and returns no echo, radians. Our choice, 30
        degrees (the seeds give no figure); ``pi / 2`` turns specular reflection off.
    multipath_probability : float
        When every ray of a beam is reflected away, the chance that the reflected sound
        comes back off a second surface, giving a too-long reading (the path length);
        otherwise the beam reads ``max_range``.
    dropout_probability : float
        Chance that a transducer does not fire at all (reading NaN).
    bounce_interval : int
        The second leg of a bounced path is recomputed every this many readings (and
        whenever a beam needs one it has not got); in between the first leg is exact
        and the second is up to ``bounce_interval - 1`` readings old (a few cm of motion
        at 10 Hz). 1 recomputes every time.
    """

    rays_per_cone: int = 5
    range_noise: float = 0.01
    critical_angle: float = 30.0 * _DEG
    multipath_probability: float = 0.3
    dropout_probability: float = 0.01
    bounce_interval: int = 3

    def __post_init__(self) -> None:
        if self.rays_per_cone < 1:
            raise RobotsError(f"rays_per_cone must be >= 1, got {self.rays_per_cone}")
        if self.bounce_interval < 1:
            raise RobotsError(f"bounce_interval must be >= 1, got {self.bounce_interval}")
        if self.range_noise < 0:
            raise RobotsError(f"range_noise must be >= 0 metres, got {self.range_noise}")
        if not 0 <= self.critical_angle <= 0.5 * math.pi:
            raise RobotsError(f"critical_angle must be in [0, pi/2], got {self.critical_angle}")
        for key in ("multipath_probability", "dropout_probability"):
            value = getattr(self, key)
            if not 0 <= value <= 1:
                raise RobotsError(f"{key} must be in [0, 1], got {value}")

    @classmethod
    def noiseless(cls, rays_per_cone: int = 5, specular: bool = True) -> SonarConfig:
        """No random effects; ``specular=False`` also turns specular reflection off."""
        return cls(
            rays_per_cone=rays_per_cone,
            range_noise=0.0,
            critical_angle=cls.critical_angle if specular else 0.5 * math.pi,
            multipath_probability=0.0,
            dropout_probability=0.0,
        )


class SonarModel:
    """Fires a sonar ring in a world.

    Keeps the second legs of recent multipath bounces (see
    :attr:`SonarConfig.bounce_interval`), so use one model per robot.

    Parameters
    ----------
    spec : SonarRingSpec
        Transducer geometry and range limits.
    config : SonarConfig
        Noise and reflection model.
    """

    def __init__(self, spec: SonarRingSpec, config: SonarConfig | None = None) -> None:
        self.spec = spec
        self.config = config or SonarConfig()
        k = self.config.rays_per_cone
        if spec.offsets.shape != (spec.count, 2):
            raise RobotsError(
                f"sonar offsets must have shape ({spec.count}, 2), got {spec.offsets.shape}"
            )
        if float(np.max(np.hypot(spec.offsets[:, 0], spec.offsets[:, 1]), initial=0.0)) > 1.0:
            raise RobotsError("sonar transducers must sit within 1 m of the robot's centre")
        # rays evenly across each cone, its edges included; ray j of beam b is row j*n + b
        spread = np.linspace(-0.5, 0.5, k) * spec.cone_width if k > 1 else np.zeros(1)
        angles = (spread[:, None] + spec.angles[None, :]).ravel()
        ray_dirs = np.column_stack([np.cos(angles), np.sin(angles)])
        self._rays = np.ascontiguousarray(np.vstack([np.tile(spec.offsets, (k, 1)), ray_dirs]))
        self._k = k
        self._n = spec.count
        self._cos_critical = math.cos(self.config.critical_angle)
        cfg = self.config
        self._noisy = (
            cfg.range_noise > 0 or cfg.multipath_probability > 0 or cfg.dropout_probability > 0
        )
        self._legs: dict[int, float] = {}  # second bounce legs per beam, recomputed
        self._legs_age = 0  # every bounce_interval readings

    def measure(
        self, world: World, pose: ArrayLike, rng: np.random.Generator | None = None
    ) -> NDArray[np.float64]:
        """Ranges of every transducer from ``pose``.

        Each beam casts ``rays_per_cone`` rays across its cone. A ray echoes when it
        meets a surface within ``critical_angle`` of the normal; the beam reads the
        nearest echo. A beam with no echo although its rays hit something was reflected
        away (specular, the ConForM report §3): it reads ``max_range``, or with
        ``multipath_probability`` the longer path of a second bounce.

        Parameters
        ----------
        world : World
        pose : array_like of shape (3,)
            True pose ``x, y, theta`` of the robot in the world, metres and radians.
        rng : Generator, optional
            Needed unless the config is noiseless.

        Returns
        -------
        ndarray of shape (n,)
            Metres in [min_range, max_range]; ``max_range`` = no echo; NaN = dropout.
        """
        spec, cfg, k, n = self.spec, self.config, self._k, self._n
        if rng is None and self._noisy:
            raise RobotsError("a noisy sonar config needs an rng")
        p = pose if isinstance(pose, np.ndarray) else np.asarray(pose, dtype=np.float64)
        x, y, theta = float(p[0]), float(p[1]), float(p[2])
        c, s = math.cos(theta), math.sin(theta)
        rot_t = np.array([[c, s], [-s, c]])  # row vectors times R^T rotate by theta
        rays = self._rays @ rot_t  # origins over directions, robot frame to world
        count = self._rays.shape[0] // 2
        rays[:count] += (x, y)
        origins, dirs = rays[:count], rays[count:]
        multipath = cfg.multipath_probability > 0
        cast = world.cast_rays(rays, spec.max_range, (x, y), normals=multipath)
        ranges, cos_inc = cast[0], cast[1]
        # a ray echoes when it meets a surface within the critical angle of its normal
        echo = np.where(cos_inc >= self._cos_critical - 1e-12, ranges, np.inf).reshape(k, n)
        best = echo.min(axis=0)
        out = np.minimum(best, spec.max_range)
        valid = best < np.inf
        if multipath and rng is not None:
            first = ranges.reshape(k, n).min(axis=0)
            specular = ~valid & (first < np.inf)
            bounce = specular & (rng.random(n) < cfg.multipath_probability)
            self._legs_age += 1
            if bounce.any():
                wanted = np.flatnonzero(bounce).tolist()
                if self._legs_age >= cfg.bounce_interval or any(
                    b not in self._legs for b in wanted
                ):
                    self._legs = self._second_legs(
                        world, origins, dirs, ranges, cast[2], specular, (x, y)
                    )
                    self._legs_age = 0
                out[bounce] = np.minimum(
                    first[bounce] + np.array([self._legs[b] for b in wanted]), spec.max_range
                )
        if cfg.range_noise > 0 and rng is not None:
            out += rng.normal(0.0, cfg.range_noise, n) * valid  # echoes only
        np.clip(out, spec.min_range, spec.max_range, out=out)
        if cfg.dropout_probability > 0 and rng is not None:
            out[rng.random(n) < cfg.dropout_probability] = np.nan
        result: NDArray[np.float64] = out
        return result

    def _second_legs(
        self,
        world: World,
        origins: NDArray[np.float64],
        dirs: NDArray[np.float64],
        ranges: NDArray[np.float64],
        normals: NDArray[np.float64],
        beams: NDArray[np.bool_],
        centre: tuple[float, float],
    ) -> dict[int, float]:
        """Second leg of the path of each given beam's sound after a mirror bounce.

        The ray with the nearest first hit is mirrored about that wall (r = d - 2 (d.n) n);
        if the mirrored ray meets a surface within the critical angle, the echo comes
        back the same way and the transducer reads the path length r1 + r2. Returns r2
        per beam index (inf when the bounced sound does not come back).
        """
        k, n = self._k, self._n
        # a few beams at most: plain Python beats numpy calls on arrays this small
        r_all = ranges.tolist()
        index, hits, mirrored = [], [], []
        for b in np.flatnonzero(beams).tolist():
            ray = min((r_all[j * n + b], j * n + b) for j in range(k))[1]
            r1 = r_all[ray]
            dx, dy = float(dirs[ray, 0]), float(dirs[ray, 1])
            nx, ny = float(normals[ray, 0]), float(normals[ray, 1])
            dot = dx * nx + dy * ny
            back = r1 - 1e-6
            hits.append((float(origins[ray, 0]) + back * dx, float(origins[ray, 1]) + back * dy))
            mirrored.append((dx - 2.0 * dot * nx, dy - 2.0 * dot * ny))
            index.append(b)
        max_range = self.spec.max_range
        # every bounce starts within max_range (+ the ring's size) of the robot
        r2, cos2 = world.cast(
            np.array(hits), np.array(mirrored), max_range, centre, spread=max_range + 1.0
        )
        good = (r2 < np.inf) & (cos2 >= self._cos_critical - 1e-12)
        legs = np.where(good, r2, np.inf).tolist()
        return dict(zip(index, legs, strict=True))


# -------------------------------------------------------------------- odometry
@dataclass(frozen=True)
class OdometryConfig:
    """Dead reckoning from wheel encoders and a gyro (Dedeoglu et al. 1999 §2.3.1).

    Attributes
    ----------
    slip_sigma : float
        Wheel slip: each step's measured distance is off by a Gaussian fraction with this
        standard deviation.
    distance_scale_sigma : float
        Per-robot constant scale error of the measured distance (wheel radius), drawn
        once: standard deviation of the fraction.
    gyro_bias : float
        Magnitude of the gyro's constant rate bias, rad/s, with a random sign per robot.
        This is what bends straight corridors into bananas (Dedeoglu et al. 1999 Fig. 5). The
        default,
        0.25 deg/s, is calibrated so that raw odometry is off by about 15 % of the
        distance travelled over a 10-minute exploration (Dedeoglu et al. 1999 §2.3.1): measured by
        :func:`robots.simulation.measure_odometry_drift` (600 s, 8 runs per shipped
        world), the final error was 11-22 % of the distance driven (median per world),
        16 % on average over all 32 runs (median 15 %).
    gyro_bias_walk : float
        Random walk of the bias, rad/s per sqrt(second).
    gyro_noise : float
        White noise on the measured yaw rate, rad/s per sqrt(Hz) (angle random walk).
    """

    slip_sigma: float = 0.03
    distance_scale_sigma: float = 0.01
    gyro_bias: float = 0.25 * _DEG
    gyro_bias_walk: float = 0.002 * _DEG
    gyro_noise: float = 0.1 * _DEG

    def __post_init__(self) -> None:
        for key in ("slip_sigma", "distance_scale_sigma", "gyro_bias_walk", "gyro_noise"):
            if getattr(self, key) < 0:
                raise RobotsError(f"{key} must be >= 0, got {getattr(self, key)}")

    @classmethod
    def noiseless(cls) -> OdometryConfig:
        """Perfect dead reckoning."""
        return cls(0.0, 0.0, 0.0, 0.0, 0.0)


class Odometry:
    """Integrates noisy distance and yaw increments into a pose in the start frame.

    Parameters
    ----------
    config : OdometryConfig
    rng : Generator, int or None
        Draws the per-robot scale error and bias sign, then every step's noise.
    """

    def __init__(
        self, config: OdometryConfig | None = None, rng: np.random.Generator | int | None = None
    ) -> None:
        self.config = config or OdometryConfig()
        self._rng = np.random.default_rng(rng)
        cfg = self.config
        self.scale = 1.0 + (
            self._rng.normal(0.0, cfg.distance_scale_sigma) if cfg.distance_scale_sigma else 0.0
        )
        sign = 1.0 if self._rng.random() < 0.5 else -1.0
        self.bias = sign * cfg.gyro_bias
        self.pose = np.zeros(3)
        self._xyt = (0.0, 0.0, 0.0)
        self._noise = _NormalBlocks(self._rng, 3)

    def update(self, distance: float, turn: float, dt: float) -> NDArray[np.float64]:
        """Add one step of true motion as the encoders and gyro would measure it.

        Parameters
        ----------
        distance : float
            True signed distance along the heading this step, metres.
        turn : float
            True heading change this step, radians.
        dt : float
            Seconds.

        Returns
        -------
        ndarray of shape (3,)
            The dead-reckoned pose ``x, y, theta`` in the start frame (also ``self.pose``;
            do not modify it).
        """
        cfg = self.config
        slip, gyro, walk = self._noise.next()
        ds = distance * self.scale
        if cfg.slip_sigma and distance:
            ds += abs(distance) * cfg.slip_sigma * slip
        dtheta = turn + self.bias * dt
        root_dt = math.sqrt(dt)
        if cfg.gyro_noise:
            dtheta += cfg.gyro_noise * root_dt * gyro
        if cfg.gyro_bias_walk:
            self.bias += cfg.gyro_bias_walk * root_dt * walk
        x, y, theta = self._xyt
        # The CRS report eqs. 12-14 integrated over the step as an arc: the chord is ds times
        # sinc(dtheta / 2), along the midpoint heading
        half = 0.5 * dtheta
        chord = ds * (math.sin(half) / half if abs(half) > 1e-9 else 1.0)
        mid = theta + half
        self._xyt = (
            x + chord * math.cos(mid),
            y + chord * math.sin(mid),
            normalize_angle(theta + dtheta),
        )
        self.pose = np.array(self._xyt)
        return self.pose


class _NormalBlocks:
    """Standard normal draws taken from the generator a block at a time (fewer calls)."""

    def __init__(self, rng: np.random.Generator, width: int, rows: int = 512) -> None:
        self._rng = rng
        self._width = width
        self._rows = rows
        self._block: list[list[float]] = []
        self._next = 0

    def next(self) -> list[float]:
        if self._next >= len(self._block):
            self._block = self._rng.standard_normal((self._rows, self._width)).tolist()
            self._next = 0
        row = self._block[self._next]
        self._next += 1
        return row


# --------------------------------------------------------------------- compass
@dataclass(frozen=True)
class CompassConfig:
    """An electronic compass (Dedeoglu et al. 1999 §2.1: resolution 2 degrees).

    Attributes
    ----------
    resolution : float
        Readings are rounded to multiples of this, radians (Dedeoglu et al. 1999: 2 degrees).
    noise : float
        Gaussian noise before rounding, radians (our choice: 1 degree).
    offset : float
        Constant error (e.g. uncorrected declination), radians.
    """

    resolution: float = 2.0 * _DEG
    noise: float = 1.0 * _DEG
    offset: float = 0.0

    def __post_init__(self) -> None:
        if self.resolution < 0 or self.noise < 0:
            raise RobotsError("compass resolution and noise must be >= 0")

    @classmethod
    def noiseless(cls, resolution: float = 2.0 * _DEG) -> CompassConfig:
        """Rounding only."""
        return cls(resolution=resolution, noise=0.0, offset=0.0)


class Compass:
    """Heading in the world's compass frame (x east, y north), quantised.

    Parameters
    ----------
    config : CompassConfig
    rng : Generator, int or None
    """

    def __init__(
        self, config: CompassConfig | None = None, rng: np.random.Generator | int | None = None
    ) -> None:
        self.config = config or CompassConfig()
        self._rng = np.random.default_rng(rng)

    def read(self, true_heading: float) -> float:
        """The compass reading for a true world heading (radians), wrapped to (-pi, pi]."""
        cfg = self.config
        value = true_heading + cfg.offset
        if cfg.noise:
            value += cfg.noise * self._rng.normal()
        if cfg.resolution:
            value = cfg.resolution * round(value / cfg.resolution)
        return normalize_angle(value)
