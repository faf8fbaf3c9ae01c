"""Simulated sonar robots driving in a world and producing :class:`SensorFrame` objects."""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robots.behaviours import (
    Command,
    CommandIntegrator,
    Explorer,
    ExplorerConfig,
    SafeNavigator,
    SafetyConfig,
)
from robots.errors import RobotsError
from robots.kinematics import accelerate, arc_step
from robots.sensors import (
    Compass,
    CompassConfig,
    Odometry,
    OdometryConfig,
    SonarConfig,
    SonarModel,
    sonar_preset,
)
from robots.types import SensorFrame, SonarRingSpec
from robots.world import World
from robots.world_json import load_world
from schemas import normalize_angle
from schemas.geometry import compose

__all__ = [
    "Controller",
    "DriftReport",
    "RobotConfig",
    "SimulatedRobot",
    "SpeedReport",
    "measure_odometry_drift",
    "measure_simulator_speed",
    "run_robots",
]


class Controller(Protocol):
    """Anything that turns what a robot senses into a motion command."""

    def command(self, frame: SensorFrame) -> Command:
        """The command for this frame; ``frame.true_pose`` is always None here."""
        ...


@dataclass(frozen=True)
class RobotConfig:
    """Body, motion limits and every sensor and behaviour setting of a simulated robot.

    Attributes
    ----------
    radius : float
        The body is a disc of this radius, metres (a Pioneer AT is about 0.5 m across).
    max_speed : float
        m/s.
    max_turn_rate : float
        rad/s.
    max_accel : float
        m/s^2 (the CRS report eq. 15's u2 is limited to this).
    dt : float
        Seconds per step (10 Hz by default).
    sonar, odometry : SonarConfig, OdometryConfig
    compass : CompassConfig or None
        None: the robot has no compass (frames carry ``compass=None``).
    explorer, safety : ExplorerConfig, SafetyConfig
    """

    radius: float = 0.25
    max_speed: float = 0.5
    max_turn_rate: float = 1.0
    max_accel: float = 0.5
    dt: float = 0.1
    sonar: SonarConfig = field(default_factory=SonarConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    compass: CompassConfig | None = field(default_factory=CompassConfig)
    explorer: ExplorerConfig = field(default_factory=ExplorerConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)

    def __post_init__(self) -> None:
        if not (self.dt > 0 and self.radius > 0 and self.max_speed > 0):
            raise RobotsError("dt, radius and max_speed must be > 0")

    @classmethod
    def noiseless(cls, specular: bool = False, **overrides: object) -> RobotConfig:
        """Perfect sensors (no noise, dropouts, slip or drift; optionally no specular)."""
        return cls(
            sonar=SonarConfig.noiseless(specular=specular),
            odometry=OdometryConfig.noiseless(),
            compass=CompassConfig.noiseless(),
            **overrides,  # type: ignore[arg-type]
        )


class SimulatedRobot:
    """A sonar robot in a world, stepped at a fixed rate.

    Parameters
    ----------
    world : World or str
        The world, or a spec for :func:`~robots.world_json.load_world`.
    start : str, array_like of shape (3,), or None
        A start pose name of the world, a pose ``x, y, theta``, or None for the world's
        first start pose (a random free pose if it has none).
    sonar : SonarRingSpec or str
        The ring, or a preset name (:data:`~robots.sensors.SONAR_PRESETS`).
    config : RobotConfig
    rng : Generator, int or None
        Seeds independent streams for the sonar, odometry, compass and explorer.
    controller : Controller, optional
        Replaces the default behaviours (explorer under the safe navigator).

    Attributes
    ----------
    t : float
        Seconds since the start.
    true_pose : ndarray of shape (3,)
        Ground truth in the world frame (benchmarks only).
    odometry : Odometry
        Dead reckoning; ``odometry.pose`` is in the start frame.
    distance_travelled : float
        Metres actually driven.
    contacts : int
        Steps in which the body would have entered a wall and was stopped.
    """

    def __init__(
        self,
        world: World | str,
        start: str | ArrayLike | None = None,
        sonar: SonarRingSpec | str = "pioneer_at",
        config: RobotConfig | None = None,
        rng: np.random.Generator | int | None = None,
        controller: Controller | None = None,
    ) -> None:
        self.world = load_world(world) if isinstance(world, str) else world
        self.config = config or RobotConfig()
        base = np.random.default_rng(rng)
        r_sonar, r_odom, r_compass, r_explore, r_start = base.spawn(5)
        if start is None:
            if self.world.start_poses:
                pose = next(iter(self.world.start_poses.values())).copy()
            else:
                pose = self.world.random_free_pose(r_start, clearance=0.6)
        elif isinstance(start, str):
            pose = self.world.start_pose(start)
        else:
            pose = np.asarray(start, dtype=np.float64).reshape(3).copy()
        clear = float(self.world.clearance(pose[None, :2])[0])
        if clear < self.config.radius:
            raise RobotsError(
                f"start pose {tuple(np.round(pose, 3))} is within {self.config.radius} m of a wall"
            )
        self.start = pose.copy()
        self.true_pose = pose.copy()
        self._pose = (float(pose[0]), float(pose[1]), float(pose[2]))
        self.spec = sonar_preset(sonar) if isinstance(sonar, str) else sonar
        self.sonar = SonarModel(self.spec, self.config.sonar)
        self._sonar_rng = r_sonar
        self.odometry = Odometry(self.config.odometry, r_odom)
        self.compass = (
            Compass(self.config.compass, r_compass) if self.config.compass is not None else None
        )
        self.controller: Controller = controller or CommandIntegrator(
            Explorer(self.spec, self.config.explorer, r_explore),
            SafeNavigator(self.config.safety),
        )
        self.t = 0.0
        self._steps = 0
        self.speed = 0.0
        self.distance_travelled = 0.0
        self.contacts = 0
        self._clearance_bound = clear  # a lower bound on the distance to the nearest wall
        self._trajectory: list[tuple[float, float, float, float]] = [(0.0, *self._pose)]
        self._odom_trajectory: list[tuple[float, float, float, float]] = [(0.0, 0.0, 0.0, 0.0)]

    # ---------------------------------------------------------------- stepping
    def sense(self) -> SensorFrame:
        """What the robot senses now, with the true pose attached (does not move)."""
        ranges = self.sonar.measure(self.world, self.true_pose, self._sonar_rng)
        heading = self.compass.read(float(self.true_pose[2])) if self.compass else None
        return SensorFrame(
            t=self.t,
            odom_pose=self.odometry.pose.copy(),
            ranges=ranges,
            sonar=self.spec,
            compass=heading,
            true_pose=self.true_pose.copy(),
        )

    def step(self) -> SensorFrame:
        """Sense, let the controller decide, and move for one ``dt``.

        Returns
        -------
        SensorFrame
            The frame sensed at the start of the step (time ``t`` before the move).
        """
        frame = self.sense()
        percept = SensorFrame(
            frame.t, frame.odom_pose, frame.ranges, frame.sonar, frame.compass, None
        )
        self.move(self.controller.command(percept))
        return frame

    def move(self, command: Command) -> None:
        """Apply a command for one ``dt``: limits, collision, odometry, trajectory."""
        cfg = self.config
        dt = cfg.dt
        v_cmd = max(-cfg.max_speed, min(cfg.max_speed, float(command.v)))
        omega = max(-cfg.max_turn_rate, min(cfg.max_turn_rate, float(command.omega)))
        self.speed = accelerate(self.speed, v_cmd, cfg.max_accel, dt)
        x, y, theta = self._pose
        nx, ny, ntheta = arc_step(x, y, theta, self.speed, omega, dt)
        distance = self.speed * dt
        if distance:
            step = math.hypot(nx - x, ny - y)
            # clearance can shrink by at most the distance moved: recompute it only when
            # that bound no longer proves the body clear of every wall
            if self._clearance_bound - step < cfg.radius:
                clear = float(self.world.clearance([(nx, ny)])[0])
                if clear < cfg.radius:
                    # the body would touch a wall: stop the motion into it, keep the turn
                    nx, ny = x, y
                    distance = 0.0
                    self.speed = 0.0
                    self.contacts += 1
                else:
                    self._clearance_bound = clear
            else:
                self._clearance_bound -= step
        turn = normalize_angle(ntheta - theta)
        self._pose = (nx, ny, ntheta)
        self.true_pose = np.array(self._pose)
        odom = self.odometry.update(distance, turn, dt)
        self.distance_travelled += abs(distance)
        self._steps += 1
        self.t = self._steps * dt
        self._trajectory.append((self.t, nx, ny, ntheta))
        self._odom_trajectory.append((self.t, float(odom[0]), float(odom[1]), float(odom[2])))

    def run(self, seconds: float) -> Iterator[SensorFrame]:
        """Step for ``seconds`` (rounded to whole steps), yielding every frame."""
        for _ in range(round(seconds / self.config.dt)):
            yield self.step()

    # --------------------------------------------------------------- for benchmarks
    @property
    def true_trajectory(self) -> NDArray[np.float64]:
        """``t, x, y, theta`` of every step so far, shape (k, 4), world frame."""
        return np.asarray(self._trajectory)

    @property
    def odom_trajectory(self) -> NDArray[np.float64]:
        """``t, x, y, theta`` of the dead-reckoned pose, shape (k, 4), start frame."""
        return np.asarray(self._odom_trajectory)

    def odometry_in_world(self) -> NDArray[np.float64]:
        """The dead-reckoned pose expressed in the world frame (start pose (+) odometry)."""
        return np.array(compose(self.start, self.odometry.pose))

    def odometry_error(self) -> float:
        """Distance between the dead-reckoned and the true position now, metres."""
        est = self.odometry_in_world()
        return float(math.hypot(est[0] - self.true_pose[0], est[1] - self.true_pose[1]))


def run_robots(robots: Sequence[SimulatedRobot], seconds: float) -> Iterator[list[SensorFrame]]:
    """Step several robots together (robots do not see each other).

    Yields
    ------
    list of SensorFrame
        One frame per robot, in order, per step. All robots need the same ``dt``.
    """
    if not robots:
        return
    dts = {r.config.dt for r in robots}
    if len(dts) != 1:
        raise RobotsError(f"robots stepping together need one dt, got {sorted(dts)}")
    for _ in range(round(seconds / dts.pop())):
        yield [r.step() for r in robots]


# ------------------------------------------------------------------ measurements
@dataclass(frozen=True)
class SpeedReport:
    """How fast the simulator ran.

    Attributes
    ----------
    world, sonar : str
    steps : int
    simulated_seconds, wall_seconds : float
    cpu_seconds : float
        Processor time of this process over the run (less sensitive to a busy machine).
    realtime_factor : float
        Simulated seconds per wall-clock second.
    cpu_realtime_factor : float
        Simulated seconds per processor second.
    """

    world: str
    sonar: str
    steps: int
    simulated_seconds: float
    wall_seconds: float
    cpu_seconds: float
    realtime_factor: float
    cpu_realtime_factor: float


def measure_simulator_speed(
    world: World | str = "hospital",
    sonar: str = "pioneer16",
    seconds: float = 600.0,
    seed: int = 0,
    start: str | None = None,
) -> SpeedReport:
    """Time one robot exploring (simulation only, no mapping).

    Parameters
    ----------
    world : World or str
    sonar : str
        Preset name.
    seconds : float
        Simulated duration.
    seed : int
    start : str, optional
        Start pose name.
    """
    w = load_world(world) if isinstance(world, str) else world
    robot = SimulatedRobot(w, start, sonar=sonar, rng=seed)
    robot.step()  # build the spatial index outside the timing
    begin, cpu_begin = time.perf_counter(), time.process_time()
    steps = 0
    for _ in robot.run(seconds):
        steps += 1
    wall = time.perf_counter() - begin
    cpu = time.process_time() - cpu_begin
    simulated = steps * robot.config.dt
    return SpeedReport(
        w.name,
        sonar,
        steps,
        simulated,
        wall,
        cpu,
        simulated / max(wall, 1e-12),
        simulated / max(cpu, 1e-12),
    )


@dataclass(frozen=True)
class DriftReport:
    """Raw odometry error over several runs.

    Attributes
    ----------
    errors, distances : tuple of float
        Final position error and distance travelled of each run, metres.
    ratios : tuple of float
        error / distance per run.
    median_ratio, mean_ratio : float
    """

    errors: tuple[float, ...]
    distances: tuple[float, ...]
    ratios: tuple[float, ...]
    median_ratio: float
    mean_ratio: float


def measure_odometry_drift(
    world: World | str = "hospital",
    seconds: float = 600.0,
    seeds: Iterable[int] = range(8),
    sonar: str = "pioneer_at",
    config: RobotConfig | None = None,
) -> DriftReport:
    """Run the explorer from each start pose in turn and report raw odometry error.

    The error is the distance between the dead-reckoned position (start pose composed
    with the odometry) and the true position at the end, divided by the distance driven
    (Dedeoglu et al. 1999 §2.3.1 reports about 15 %).
    """
    w = load_world(world) if isinstance(world, str) else world
    names: list[str | None] = [*sorted(w.start_poses)] or [None]
    errors, distances = [], []
    for i, seed in enumerate(seeds):
        robot = SimulatedRobot(w, names[i % len(names)], sonar=sonar, config=config, rng=seed)
        for _ in robot.run(seconds):
            pass
        errors.append(robot.odometry_error())
        distances.append(robot.distance_travelled)
    ratios = [e / d if d > 0 else math.nan for e, d in zip(errors, distances, strict=True)]
    return DriftReport(
        tuple(errors),
        tuple(distances),
        tuple(ratios),
        float(np.nanmedian(ratios)),
        float(np.nanmean(ratios)),
    )
