"""What a demo run is asked to do: world, robots, seed, simulated minutes, service, output."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from schemas.common import is_slug
from topomerge.demo.errors import DemoError

__all__ = ["MAX_ROBOTS", "MIN_ROBOTS", "DemoConfig"]

MIN_ROBOTS = 2
MAX_ROBOTS = 10


@dataclass(frozen=True)
class DemoConfig:
    """Settings of one demo run.

    Attributes
    ----------
    world : str
        A shipped world name (``hospital``, ...) or a world file (``.json``, ``.png``).
    robots : int
        How many robots explore, 2 to 10.
    seed : int
        Seeds every random choice (sensors, odometry, exploration, extra start poses).
    minutes : float
        Simulated exploration time, minutes (> 0).
    server : str or None
        Base URL of a running service; None starts one in this process on a free port
        with SQLite in a temporary folder.
    out : Path
        Folder the pictures, merged.json and ROS files are written to.
    space : str or None
        Space to post to; None: the world's name for the embedded service, a fresh
        ``<world>-<time>`` name on a running one (so earlier robots are not mixed in).
    token : str or None
        Bearer token for a service that needs one.
    post_every : float
        Simulated seconds between two snapshots of one robot.
    sonar : str
        Sonar ring preset of every robot (``pioneer_at``: Dedeoglu et al.'s (1999) 7 transducers).
    settle_timeout : float
        Wall seconds to wait, after the exploration, for the merge of the last snapshots.
    """

    world: str = "hospital"
    robots: int = 2
    seed: int = 1
    minutes: float = 10.0
    server: str | None = None
    out: Path = Path("out")
    space: str | None = None
    token: str | None = None
    post_every: float = 10.0
    sonar: str = "pioneer_at"
    settle_timeout: float = 30.0

    def __post_init__(self) -> None:
        if not MIN_ROBOTS <= self.robots <= MAX_ROBOTS:
            raise DemoError(
                f"--robots must be between {MIN_ROBOTS} and {MAX_ROBOTS}, got {self.robots}"
            )
        if not self.minutes > 0:
            raise DemoError(f"--minutes must be > 0, got {self.minutes}")
        if not self.post_every > 0:
            raise DemoError(f"post_every must be > 0 simulated seconds, got {self.post_every}")
        if self.server is not None and not self.server.startswith(("http://", "https://")):
            raise DemoError(f"--server must be an http:// or https:// URL, got {self.server!r}")
        if self.space is not None and not is_slug(self.space):
            raise DemoError(
                f"--space {self.space!r} must be a lower-case slug (a-z, 0-9, '_', '-'; "
                "at most 64 characters)"
            )

    @property
    def seconds(self) -> float:
        """Simulated exploration time, seconds."""
        return 60.0 * self.minutes
