"""The demo's robots: each a simulated robot, its own mapper, and a poster of snapshots."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from robots.client import MapClient, SnapshotPoster
from robots.mapper import RobotMapper
from robots.simulation import SimulatedRobot
from robots.world import World
from schemas import RobotMap
from schemas.common import is_slug

__all__ = ["DemoRobot", "build_fleet", "choose_starts"]


@dataclass
class DemoRobot:
    """One robot of the demo.

    Attributes
    ----------
    robot_id : str
        The id it posts under.
    start : str
        The world's name of its start pose (``random`` for a drawn one).
    sim : SimulatedRobot
        The simulated body and sensors (ground truth lives here).
    mapper : RobotMapper
        Builds its map from its own sensor frames only; ``mapper.truth`` records the true
        pose of the map frame, for scoring.
    poster : SnapshotPoster or None
        Posts full snapshots; set by :func:`build_fleet`.
    stamps : dict of int to float
        Simulated time of each posted seq, seconds.
    last : RobotMap or None
        The last snapshot made.
    """

    robot_id: str
    start: str
    sim: SimulatedRobot
    mapper: RobotMapper
    poster: SnapshotPoster | None = None
    stamps: dict[int, float] = field(default_factory=dict)
    last: RobotMap | None = None

    @property
    def has_landmarks(self) -> bool:
        """True once the mapper has decided a landmark."""
        return bool(self.mapper.topo.nodes)

    def step(self) -> None:
        """Sense, move one step, and feed the frame to the mapper."""
        self.mapper.process(self.sim.step())

    def snapshot(self, seq: int, stamp: float) -> RobotMap:
        """The map so far (``SnapshotPoster``'s ``make_snapshot``), remembered as ``last``."""
        self.last = self.mapper.snapshot(seq, stamp)
        self.stamps[seq] = stamp
        return self.last

    @property
    def world_from_map(self) -> NDArray[np.float64]:
        """True pose of the robot's map frame in the world, ``x, y, theta`` (scoring only)."""
        pose = self.mapper.truth.world_from_map
        if pose is None:  # pragma: no cover - set by the first frame, which carries truth
            raise RuntimeError(f"robot {self.robot_id!r} has not sensed yet")
        return pose


def choose_starts(
    world: World, count: int, rng: np.random.Generator
) -> list[tuple[str, NDArray[np.float64]]]:
    """Start poses for ``count`` robots: the world's named ones in order, then drawn ones.

    For ``hospital`` the first two are ``west`` and ``east``: one robot in each wing,
    as in Dedeoglu et al. 1999 §4.1 (Vespucci in the west wing, Milka in the east wing, heading
    west).

    Parameters
    ----------
    world : World
    count : int
    rng : Generator
        Draws the poses beyond the named ones (free, 0.6 m from walls).

    Returns
    -------
    list of (str, ndarray of shape (3,))
        Name and pose ``x, y, theta`` (metres, radians, world frame).
    """
    starts = [(name, pose.copy()) for name, pose in world.start_poses.items()][:count]
    while len(starts) < count:
        starts.append(("random", world.random_free_pose(rng, clearance=0.6)))
    return starts


def build_fleet(
    world: World,
    count: int,
    seed: int,
    client: MapClient,
    *,
    post_every: float = 10.0,
    sonar: str = "pioneer_at",
) -> list[DemoRobot]:
    """The robots of one run, each with independent random streams from ``seed``.

    Parameters
    ----------
    world : World
    count : int
        Number of robots.
    seed : int
        Seeds the start poses drawn and every robot's sensors, odometry and exploration.
    client : MapClient
        Posts every robot's snapshots (one space).
    post_every : float
        Simulated seconds between two snapshots of one robot.
    sonar : str
        Sonar preset.

    Returns
    -------
    list of DemoRobot
        Ids are the start pose names (``west``, ``east``, ...) or ``robot<i>``.
    """
    base = np.random.default_rng(seed)
    starts_rng, *robot_rngs = base.spawn(count + 1)
    fleet: list[DemoRobot] = []
    used: set[str] = set()
    for i, ((name, pose), rng) in enumerate(
        zip(choose_starts(world, count, starts_rng), robot_rngs, strict=True)
    ):
        named = name != "random" and is_slug(name) and name not in used
        robot_id = name if named else f"robot{i + 1}"
        used.add(robot_id)
        sim = SimulatedRobot(world, pose, sonar=sonar, rng=rng)
        robot = DemoRobot(robot_id, name, sim, RobotMapper(robot_id))
        robot.poster = SnapshotPoster(client, robot.snapshot, period=post_every)
        fleet.append(robot)
    return fleet
