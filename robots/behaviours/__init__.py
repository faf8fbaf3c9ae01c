"""Navigation behaviours (Dedeoglu et al. 1999 §2.2.1, Fig. 2): safe navigator, explorer,
point-to-point
navigation and the command integrator that gives the safe navigator priority.

Behaviours see only what the robot senses: the sonar ranges and its own odometry (a
:class:`~robots.types.SensorFrame` whose ``true_pose`` is withheld). They never see the
world or the true pose. One module per behaviour; this package exports them all.
"""

from robots.behaviours.command import Command
from robots.behaviours.explorer import Explorer, ExplorerConfig
from robots.behaviours.integrator import CommandIntegrator
from robots.behaviours.point_to_point import PointToPoint
from robots.behaviours.safe_navigator import SafeNavigator, SafetyConfig
from robots.behaviours.sonar_view import SonarView

__all__ = [
    "Command",
    "CommandIntegrator",
    "Explorer",
    "ExplorerConfig",
    "PointToPoint",
    "SafeNavigator",
    "SafetyConfig",
    "SonarView",
]
