"""The command integrator of Dedeoglu et al. 1999 Fig. 2: the safe navigator has priority."""

from __future__ import annotations

from robots.behaviours.command import Command
from robots.behaviours.explorer import Explorer
from robots.behaviours.safe_navigator import SafeNavigator
from robots.types import SensorFrame

__all__ = ["CommandIntegrator"]


class CommandIntegrator:
    """Merges behaviours: the safe navigator wins when active (Dedeoglu et al. 1999, Fig. 2).

    Parameters
    ----------
    explorer : Explorer
    safe : SafeNavigator, optional
        Defaults to one with :class:`SafetyConfig` defaults.
    """

    def __init__(self, explorer: Explorer, safe: SafeNavigator | None = None) -> None:
        self.explorer = explorer
        self.safe = safe or SafeNavigator()
        self.safe_active = False
        self.overrides = 0

    def command(self, frame: SensorFrame) -> Command:
        """The command for this frame (``frame.true_pose`` is never read)."""
        wish = self.explorer.command(frame, self.safe_active)
        avoid = self.safe.command(self.explorer.view, frame.odom_pose)
        self.safe_active = avoid is not None
        chosen = wish
        if avoid is not None:
            self.overrides += 1
            chosen = avoid
        self.safe.note(chosen)
        return chosen
