"""RobotMapper: sensor frames in, a RobotMap snapshot (nodes, links, grid, trajectory) out."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from robots.errors import RobotsError
from robots.landmark_tracker import LandmarkObservation, LandmarkTracker, TrackerConfig
from robots.laser_grid import InverseLaserModel, LaserGrid
from robots.laser_landmarks import LaserLandmarkConfig, LaserLandmarkTracker
from robots.local_grid import InverseSonarModel, LocalGrid
from robots.odometry_correction import CorrectorConfig, OdometryCorrector
from robots.relocalization import (
    JUNCTION_KINDS,
    RelocalizationConfig,
    find_match,
    kind_from_exits,
)
from robots.scan_matching import ScanMatcher, ScanMatcherConfig
from robots.specular import specular_keep_mask
from robots.topo_map import TopologicalMap, merge_exits
from robots.types import SensorFrame, SonarRingSpec
from schemas import HeadingReference, RobotMap, TrajectoryPose, normalize_angle
from schemas.geometry import compose, relative

__all__ = [
    "DetectionRecord",
    "MapperConfig",
    "MapperError",
    "MapperTruth",
    "RobotMapper",
    "is_laser",
]


def is_laser(spec: SonarRingSpec) -> bool:
    """Whether a sensor is a laser scanner: many beams (60 or more) of 2 degrees or less.

    A laser reaches the mapper as a :class:`~robots.types.SonarRingSpec` whose cone is the
    beam spacing (``robots.replay.laser_spec``); sonar rings have 7-24 wide cones.
    """
    return spec.count >= 60 and spec.cone_width <= math.radians(2.0)


class MapperError(RobotsError):
    """Frames the mapper cannot use (the message says why)."""


@dataclass(frozen=True)
class MapperConfig:
    """Everything that shapes a robot's map.

    Attributes
    ----------
    grid_resolution : float
        Local grid cell, metres.
    specular_rejection : bool
        Drop readings by acceptability/agreeability before the grid (the ConForM report §4.1.1) and
        trim readings that pass through walls the grid knows (trait verification, §4.1.2).
    pose_buckets : bool
        Ignore redundant readings in the grid: repeats from the same transducer pose, and
        more than one reading per pose bucket per cell (the ConForM report §4.2).
    grid_batch : int
        Frames integrated into the grid at once (vectorisation: 25 frames, 2.5 s at 10 Hz,
        run about 25 % faster than 10 on the benchmark).
    correct_odometry : bool
        Apply Dedeoglu et al.'s (1999) straight-and-orthogonal corrections.
    relocalize : bool
        Match new landmarks to old nodes and correct the pose (Dedeoglu et al. 1999 §2.3.2).
    use_compass : bool or None
        Compass-referenced frame when the frames carry a compass; None = whenever they do.
    trajectory_every : float
        Seconds between recorded trajectory poses.
    inverse_model : InverseSonarModel
    tracker : TrackerConfig
    corrector : CorrectorConfig
    relocalization : RelocalizationConfig
    sensor : {"auto", "sonar", "laser"}
        How the frames' sensor is read; ``auto`` takes a laser when :func:`is_laser`.
    laser_model : InverseLaserModel
        The grid's inverse model for a laser.
    scan_matcher : ScanMatcherConfig
        Scan matching of a laser robot (its pose correction; with ``correct_odometry``).
    laser_landmarks : LaserLandmarkConfig
    landmark_pose_correction : bool or None
        Whether a relocalized landmark moves the pose estimate; None = for a sonar ring
        yes (Dedeoglu et al. 1999 §2.3.2), for a laser no: its scan matcher corrects the pose better
        (on the Intel log, 2 windows: final error 0.57 and 2.77 m without, 2.39 and
        7.01 m with landmark corrections), and revisits are still counted.
    """

    grid_resolution: float = 0.1
    specular_rejection: bool = True
    pose_buckets: bool = True
    grid_batch: int = 25
    correct_odometry: bool = True
    relocalize: bool = True
    use_compass: bool | None = None
    trajectory_every: float = 0.5
    inverse_model: InverseSonarModel = field(default_factory=InverseSonarModel)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    corrector: CorrectorConfig = field(default_factory=CorrectorConfig)
    relocalization: RelocalizationConfig = field(default_factory=RelocalizationConfig)
    sensor: str = "auto"
    laser_model: InverseLaserModel = field(default_factory=InverseLaserModel)
    scan_matcher: ScanMatcherConfig = field(default_factory=ScanMatcherConfig)
    laser_landmarks: LaserLandmarkConfig = field(default_factory=LaserLandmarkConfig)
    landmark_pose_correction: bool | None = None


@dataclass(frozen=True)
class DetectionRecord:
    """One landmark decision, with ground truth for benchmarks.

    Attributes
    ----------
    t : float
        Seconds.
    node_id : str
        The node it created or counted again.
    kind : str
        Kind as observed (before any merge with the node).
    x, y : float
        Position in the map frame, metres.
    new : bool
        True if it created the node, False if it matched an existing one.
    true_xy : tuple of float or None
        The detection placed in the world by the robot's true pose at this moment
        (None when the frames carry no true pose).
    """

    t: float
    node_id: str
    kind: str
    x: float
    y: float
    new: bool
    true_xy: tuple[float, float] | None


@dataclass
class MapperTruth:
    """Ground truth recorded alongside the map, for benchmarks only (never used to map).

    Attributes
    ----------
    world_from_map : ndarray of shape (3,) or None
        True pose of the map frame in the world: true_pose(t0) (+) inverse(estimate(t0)).
    world_from_odom : ndarray of shape (3,) or None
        True pose of the raw odometry frame in the world.
    detections : list of DetectionRecord
    samples : list of tuple
        ``(t, true x, true y, estimated x, estimated y, odom x, odom y, distance)`` every
        trajectory interval; estimated in the map frame, odometry in its own frame.
    """

    world_from_map: NDArray[np.float64] | None = None
    world_from_odom: NDArray[np.float64] | None = None
    detections: list[DetectionRecord] = field(default_factory=list)
    samples: list[tuple[float, float, float, float, float, float, float, float]] = field(
        default_factory=list
    )

    def node_true_positions(self) -> dict[str, tuple[float, float]]:
        """Where each node was first detected, in the world (by the true pose)."""
        out: dict[str, tuple[float, float]] = {}
        for d in self.detections:
            if d.new and d.true_xy is not None:
                out[d.node_id] = d.true_xy
        return out

    def worst_error(self, min_distance: float = 20.0) -> tuple[float, float]:
        """Largest corrected position error during the run, metres and as a share of the
        distance travelled so far (samples after ``min_distance`` metres only)."""
        if not self.samples or self.world_from_map is None:
            return (math.nan, math.nan)
        worst, worst_ratio = 0.0, 0.0
        for _, tx, ty, ex, ey, _, _, dist in self.samples:
            est = np.array(compose(self.world_from_map, [ex, ey, 0.0]))
            err = math.hypot(est[0] - tx, est[1] - ty)
            worst = max(worst, err)
            if dist >= min_distance:
                worst_ratio = max(worst_ratio, err / dist)
        return (worst, worst_ratio)

    def position_errors(self) -> tuple[float, float, float]:
        """Final (raw, corrected) position error and distance travelled, metres."""
        if not self.samples or self.world_from_map is None or self.world_from_odom is None:
            return (math.nan, math.nan, 0.0)
        _, tx, ty, ex, ey, ox, oy, dist = self.samples[-1]
        est = np.array(compose(self.world_from_map, [ex, ey, 0.0]))
        raw = np.array(compose(self.world_from_odom, [ox, oy, 0.0]))
        return (
            math.hypot(raw[0] - tx, raw[1] - ty),
            math.hypot(est[0] - tx, est[1] - ty),
            dist,
        )


class RobotMapper:
    """Builds one robot's map from its sensor frames, on line.

    Each frame's odometry increment moves the pose estimate (with the learned gyro bias
    removed); the compass, corridor headings and corridor centre lines correct it (seed
    001 §2.3.1); the sonar readings, after specular rejection, go into the local grid (seed
    003, the ConForM report); the landmark tracker decides landmarks as the robot passes them (seed
    001 §2.2.3), and each is matched against the map's nodes to count revisits and correct
    the pose (§2.3.2) or added as a new node linked to the previous one (§2.2.2).

    ``frame.true_pose`` is never used to map; it is only copied into :attr:`truth` for
    benchmarks.

    Parameters
    ----------
    robot_id : str
        Id written into snapshots.
    config : MapperConfig, optional
    frame_id : str
        Name of the map frame in snapshots.
    """

    def __init__(
        self, robot_id: str, config: MapperConfig | None = None, frame_id: str = "map"
    ) -> None:
        self.robot_id = robot_id
        self.config = cfg = config or MapperConfig()
        self.frame_id = frame_id
        self.grid = LocalGrid(
            cfg.grid_resolution,
            cfg.inverse_model,
            pose_buckets=cfg.pose_buckets,
            trait_verification=cfg.specular_rejection,
        )
        self.topo = TopologicalMap()
        self.corrector = OdometryCorrector(cfg.corrector)
        self.truth = MapperTruth()
        self.tracker: LandmarkTracker | None = None
        self.spec: SonarRingSpec | None = None
        self.heading_reference: HeadingReference = "odometry"
        self.pose = np.zeros(3)
        self.frames = 0
        self.distance = 0.0
        self.observations: list[LandmarkObservation] = []
        self.trajectory: list[TrajectoryPose] = []
        self._odom: NDArray[np.float64] | None = None
        self._t: float | None = None
        self._t0 = 0.0
        self._batch_poses: list[NDArray[np.float64]] = []
        self._batch_ranges: list[NDArray[np.float64]] = []
        self._next_sample = 0.0
        self._last_node: str | None = None
        self._distance_at_node = 0.0
        self._compass_at_node: list[float] = []
        self._distance_at_fix = 0.0
        self.laser = False
        """Whether the frames come from a laser scanner (decided on the first frame)."""
        self.matcher: ScanMatcher | None = None
        self.laser_tracker: LaserLandmarkTracker | None = None

    # ------------------------------------------------------------------ frames
    def process(self, frame: SensorFrame) -> list[LandmarkObservation]:
        """Consume one frame; return the landmarks it decided.

        Raises
        ------
        MapperError
            Frames out of time order, with a different ring, or a malformed pose.
        """
        odom = np.asarray(frame.odom_pose, dtype=np.float64)
        if odom.shape != (3,) or not np.isfinite(odom).all():
            raise MapperError(f"odom_pose must be three finite numbers, got {frame.odom_pose!r}")
        if self._t is not None and frame.t < self._t:
            raise MapperError(f"frame time {frame.t} is before the previous frame's {self._t}")
        if self.spec is None:
            self._start(frame, odom)
        elif frame.sonar is not self.spec and frame.sonar.count != self.spec.count:
            raise MapperError("all frames must come from the same sonar ring")
        if self.laser:
            return self._process_laser(frame, odom)
        assert self.tracker is not None
        dt = 0.0 if self._t is None else frame.t - self._t
        self._t = frame.t
        self._integrate(odom, dt, frame.compass)
        ranges = np.asarray(frame.ranges, dtype=np.float64)
        self._grid_frame(ranges)
        axis = self.corrector.axis_of(float(self.pose[2]))
        out = self.tracker.update(frame.t, self.pose, ranges, axis_of=axis)
        if out.corridor is not None and self.config.correct_odometry:
            # Both corrections when a corridor is seen: the heading from the walls'
            # direction, then the position from the walls' centre line (applied between
            # wall buffers, so that the segments still show any heading drift).
            self._correct_heading(out.corridor.heading, frame.t)
            stretch = self.tracker.stretch
            if out.centreline is not None and stretch is not None and stretch.centre0 is not None:
                self._correct_lateral(out.centreline, stretch.centre0)
        for obs in out.landmarks:
            self._landmark(obs, frame)
        self._record(frame)
        self.frames += 1
        return out.landmarks

    def _process_laser(
        self, frame: SensorFrame, odom: NDArray[np.float64]
    ) -> list[LandmarkObservation]:
        """A laser frame: odometry increment, scan matching, grid, laser landmarks."""
        assert self.spec is not None
        assert self.laser_tracker is not None
        dt = 0.0 if self._t is None else frame.t - self._t
        self._t = frame.t
        self._integrate(odom, dt, frame.compass)
        ranges = np.asarray(frame.ranges, dtype=np.float64)
        if self.matcher is not None:
            # the matched pose replaces the odometry's (the scan matcher is seeded by it)
            self.pose = self.matcher.match(ranges, self.spec, self.pose).pose.copy()
        self._grid_frame(ranges)
        out = self.laser_tracker.update(frame.t, self.pose, ranges)
        for obs in out:
            self._landmark(obs, frame)
        self._record(frame)
        self.frames += 1
        return out

    def _start(self, frame: SensorFrame, odom: NDArray[np.float64]) -> None:
        cfg = self.config
        self.spec = frame.sonar
        if cfg.sensor not in ("auto", "sonar", "laser"):
            raise MapperError(f"sensor must be auto, sonar or laser, got {cfg.sensor!r}")
        self.laser = cfg.sensor == "laser" or (cfg.sensor == "auto" and is_laser(frame.sonar))
        if self.laser:
            self.grid = LaserGrid(cfg.grid_resolution, cfg.laser_model)
            self.laser_tracker = LaserLandmarkTracker(frame.sonar, cfg.laser_landmarks)
            if cfg.correct_odometry:
                self.matcher = ScanMatcher(cfg.scan_matcher)
        else:
            self.tracker = LandmarkTracker(frame.sonar, cfg.tracker)
        use_compass = cfg.use_compass
        if use_compass is None:
            use_compass = frame.compass is not None
        if use_compass and frame.compass is None:
            raise MapperError("use_compass=True but the first frame carries no compass reading")
        self.heading_reference = "compass" if use_compass else "odometry"
        # Frame of the map: the start position, aligned with the compass (x east, y north)
        # or with the start pose.
        heading = float(frame.compass) if use_compass and frame.compass is not None else 0.0
        self.pose = np.array([0.0, 0.0, heading])
        self._odom = odom.copy()
        self._t0 = frame.t
        if frame.true_pose is not None:
            true0 = np.asarray(frame.true_pose, dtype=np.float64)
            self.truth.world_from_map = np.array(compose(true0, relative(self.pose, np.zeros(3))))
            self.truth.world_from_odom = np.array(compose(true0, relative(odom, np.zeros(3))))

    def _integrate(self, odom: NDArray[np.float64], dt: float, compass: float | None) -> None:
        assert self._odom is not None
        step = np.array(relative(self._odom, odom))
        self._odom = odom.copy()
        self.distance += math.hypot(step[0], step[1])
        if self.config.correct_odometry:
            step[2] -= self.corrector.rate_bias() * dt
        self.pose = np.array(compose(self.pose, step))
        if self.heading_reference == "compass" and compass is not None:
            self.pose[2] = normalize_angle(
                self.pose[2] + self.corrector.observe_compass(float(self.pose[2]), compass)
            )

    def _correct_heading(self, corridor_heading: float, t: float) -> None:
        delta = self.corrector.observe_corridor(corridor_heading, t)
        if delta != 0.0:
            self.pose[2] = normalize_angle(self.pose[2] + delta)
            if abs(delta) > math.radians(0.5) and self.tracker is not None:
                self.tracker.rotated()

    def _correct_lateral(self, measured: float, expected: float) -> None:
        assert self.tracker is not None
        assert self.tracker.stretch is not None
        shift = self.corrector.lateral_correction(expected, measured)
        if abs(shift) < 0.01:
            return
        _, n = self.tracker.stretch.frame()
        # the robot moves; the walls it saw (the stretch's wall lines) stay where they are
        self.pose[:2] += shift * n
        for stream in self.tracker.stretch.streams:
            if stream.wall is not None:
                stream.wall += shift
        self.tracker.rotated()  # buffered hit points straddle the jump: start afresh

    # ------------------------------------------------------------------ grid
    def _grid_frame(self, ranges: NDArray[np.float64]) -> None:
        self._batch_poses.append(self.pose.copy())
        self._batch_ranges.append(ranges.copy())
        if len(self._batch_poses) >= self.config.grid_batch:
            self.flush_grid()

    def flush_grid(self) -> None:
        """Integrate the buffered frames into the grid now."""
        if not self._batch_poses or self.spec is None:
            return
        poses = np.array(self._batch_poses)
        ranges = np.array(self._batch_ranges)
        self._batch_poses, self._batch_ranges = [], []
        if isinstance(self.grid, LaserGrid):
            self.grid.integrate_scans(poses, ranges, self.spec)
            return
        keep = specular_keep_mask(ranges, self.spec) if self.config.specular_rejection else None
        self.grid.integrate(poses, ranges, self.spec, keep)

    # ------------------------------------------------------------------ landmarks
    def _landmark(self, obs: LandmarkObservation, frame: SensorFrame) -> None:
        self.observations.append(obs)
        cfg = self.config
        true_xy = None
        if frame.true_pose is not None:
            # the observation was made relative to the pose estimate of this moment, before
            # any correction this match may bring
            rel = np.array(relative(self.pose, np.array([obs.x, obs.y, 0.0])))
            world = np.array(compose(np.asarray(frame.true_pose, dtype=np.float64), rel))
            true_xy = (float(world[0]), float(world[1]))
        exclude = frozenset({self._last_node}) if self._last_node else frozenset()
        match = None
        if cfg.relocalize:
            match = find_match(
                self.topo,
                obs.kind,
                obs.x,
                obs.y,
                list(obs.exits),
                travelled=self.distance - self._distance_at_fix,
                config=cfg.relocalization,
                exclude=exclude,
            )
        if match is not None:
            node = self.topo.node(match.node_id)
            merged = merge_exits(node.exits, list(obs.exits))[:8]
            self.topo.redetect(node.id, list(obs.exits), visited=obs.visited)
            if node.kind in JUNCTION_KINDS and obs.kind in JUNCTION_KINDS:
                node.kind = kind_from_exits(merged) if len(merged) >= 2 else node.kind
            corrects = cfg.landmark_pose_correction
            if corrects is None:
                corrects = not self.laser
            if match.corrects_pose and corrects:
                delta = np.array([node.x - obs.x, node.y - obs.y])
                self.pose[:2] += delta
                if self.tracker is not None:
                    self.tracker.shift(delta)
                if self.laser_tracker is not None:
                    self.laser_tracker.shift(delta)
                if self.matcher is not None:
                    self.matcher.shift(delta)
                self._distance_at_fix = self.distance
            node_id, new = node.id, False
        else:
            node = self.topo.add_node(
                obs.kind,
                obs.x,
                obs.y,
                list(obs.exits),
                visited=obs.visited,
                attributes={"width": round(obs.width, 3)},
                sigma=self._position_sigma(),
            )
            node_id, new = node.id, True
        if self._last_node is not None and self._last_node != node_id:
            compass = None
            if self._compass_at_node:
                c = np.mean(np.cos(self._compass_at_node))
                s = np.mean(np.sin(self._compass_at_node))
                compass = math.atan2(float(s), float(c))
            self.topo.traverse(
                self._last_node,
                node_id,
                self.distance - self._distance_at_node,
                compass=compass,
            )
        self._last_node = node_id
        self._distance_at_node = self.distance
        self._compass_at_node = []
        self.truth.detections.append(
            DetectionRecord(frame.t, node_id, obs.kind, obs.x, obs.y, new, true_xy)
        )

    def _position_sigma(self) -> float:
        """Position uncertainty of a new node, metres.

        A heuristic, not a filter's covariance: 0.2 m of detection error (``bench
        landmarks`` measures a 95th percentile of about 0.1 m) plus 2 % of the distance
        travelled since the last pose correction by relocalization (the corrected
        odometry's drift, under 1 % in ``bench landmarks``, doubled).
        """
        return math.hypot(0.2, 0.02 * (self.distance - self._distance_at_fix))

    # ------------------------------------------------------------------ records
    def _record(self, frame: SensorFrame) -> None:
        if frame.compass is not None:
            self._compass_at_node.append(float(frame.compass))
        t = frame.t - self._t0
        if t + 1e-9 < self._next_sample:
            return
        self._next_sample = t + self.config.trajectory_every
        self.trajectory.append(
            TrajectoryPose(
                t=max(0.0, t),
                x=float(self.pose[0]),
                y=float(self.pose[1]),
                theta=float(self.pose[2]),
            )
        )
        if frame.true_pose is not None and self._odom is not None:
            tp = frame.true_pose
            self.truth.samples.append(
                (
                    t,
                    float(tp[0]),
                    float(tp[1]),
                    float(self.pose[0]),
                    float(self.pose[1]),
                    float(self._odom[0]),
                    float(self._odom[1]),
                    self.distance,
                )
            )

    # ------------------------------------------------------------------ output
    def snapshot(self, seq: int = 0, stamp: float | None = None, *, grid: bool = True) -> RobotMap:
        """The map so far as a full :class:`schemas.RobotMap`.

        Parameters
        ----------
        seq : int
            Snapshot number.
        stamp : float, optional
            Seconds on the robot's clock; the last frame's time when omitted.
        grid : bool
            Include the occupancy grid.
        """
        if grid:
            self.flush_grid()
        nodes, links = self.topo.to_schema()
        when = stamp if stamp is not None else (self._t - self._t0 if self._t is not None else 0.0)
        return RobotMap(
            robot_id=self.robot_id,
            seq=seq,
            stamp=max(0.0, float(when)),
            frame_id=self.frame_id,
            heading_reference=self.heading_reference,
            nodes=nodes,
            links=links,
            grid=self.grid.to_occupancy_grid() if grid else None,
            # The landmark graph is this robot's own, even before its first landmark: the
            # service must not derive one from the grid instead.
            topology_source="robot",
            trajectory=list(self.trajectory[-100_000:]),
        )
