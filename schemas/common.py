"""Shared field types, limits and the planar pose used across the wire format."""

from __future__ import annotations

import re
from typing import Annotated, Final

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from schemas.geometry import normalize_angle

__all__ = [
    "MAX_ANGLE",
    "MAX_ATTRIBUTES",
    "MAX_ATTRIBUTE_NUMBER",
    "MAX_COORDINATE",
    "MAX_COUNT",
    "MAX_COVARIANCE",
    "MAX_EXITS",
    "MAX_GRID_CELLS",
    "MAX_GRID_SIDE",
    "MAX_LENGTH",
    "MAX_LINKS",
    "MAX_NODES",
    "MAX_ROBOTS_PER_SPACE",
    "MAX_TIME",
    "MAX_TRAJECTORY_POSES",
    "SLUG_PATTERN",
    "Angle",
    "Coordinate",
    "Count",
    "FiniteFloat",
    "Identifier",
    "MergedIdentifier",
    "NonNegativeFloat",
    "Pose2D",
    "Seconds",
    "Slug",
    "WireModel",
    "is_slug",
    "normalize_angle",
]

# Size limits. They are part of the API contract and documented in docs/ARCHITECTURE.md:
# a map beyond any of them is refused with a 422 naming the field, before anything is stored.
MAX_NODES: Final = 5_000
"""Most nodes in one robot's topological map."""
MAX_LINKS: Final = 20_000
"""Most links in one robot's topological map."""
MAX_EXITS: Final = 8
"""Most exit headings on one node."""
MAX_ATTRIBUTES: Final = 32
"""Most free-form attributes on one node."""
MAX_GRID_SIDE: Final = 8_192
"""Most cells along one side of an occupancy grid."""
MAX_GRID_CELLS: Final = 16_777_216
"""Most cells in one occupancy grid (4096 x 4096; 819 m square at 0.2 m, 204 m at 0.05 m)."""
MAX_TRAJECTORY_POSES: Final = 100_000
"""Most poses in one posted trajectory."""
MAX_ROBOTS_PER_SPACE: Final = 128
"""Most robots merged together in one space."""

# Value bounds. Every number on the wire has one, so that no posted value can overflow
# the engine's float arithmetic (a count of 10**400 once made every merge of its space
# fail); each is far beyond what a robot in a building can measure.
MAX_COORDINATE: Final = 1e5
"""Largest |x| or |y| of a position or a frame offset, metres (100 km: no building is that
large, and squares of differences stay far from float overflow)."""
MAX_LENGTH: Final = 1e6
"""Longest distance travelled along one link, metres."""
MAX_COVARIANCE: Final = 1e10
"""Largest |entry| of a position covariance, square metres (a standard deviation of
100 km)."""
MAX_COUNT: Final = 1_000_000_000
"""Largest detection, visit or traversal count (one a second for 30 years)."""
MAX_ANGLE: Final = 1e4
"""Largest |angle| accepted before wrapping to (-pi, pi], radians (about 1,600 turns, for
headings a gyro integrated without wrapping)."""
MAX_TIME: Final = 1e10
"""Latest time stamp, seconds (Unix time in the year 2286; robot clocks count from 0)."""
MAX_ATTRIBUTE_NUMBER: Final = 1e15
"""Largest |value| of a numeric node attribute."""


FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
"""A finite float: NaN and infinities are refused."""

NonNegativeFloat = Annotated[float, Field(allow_inf_nan=False, ge=0.0)]
"""A finite float >= 0."""

Angle = Annotated[
    float,
    Field(allow_inf_nan=False, ge=-MAX_ANGLE, le=MAX_ANGLE),
    AfterValidator(normalize_angle),
]
"""An angle in radians; any value with |angle| <= MAX_ANGLE is accepted and wrapped to
(-pi, pi]."""

Coordinate = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_COORDINATE, le=MAX_COORDINATE)]
"""A position along one axis, metres, |value| <= MAX_COORDINATE (100 km)."""

Count = Annotated[int, Field(ge=0, le=MAX_COUNT)]
"""A count, 0..MAX_COUNT (10**9)."""

Seconds = Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=MAX_TIME)]
"""A time stamp, seconds, 0..MAX_TIME (1e10)."""

SLUG_PATTERN: Final = r"^[a-z0-9][a-z0-9_-]{0,63}$"
"""Robot ids and space names: 1 to 64 lower-case letters, digits, '-' and '_', starting
with a letter or digit. The one definition; :func:`is_slug` tests a string against it."""


def is_slug(text: str) -> bool:
    """Whether ``text`` matches :data:`SLUG_PATTERN`."""
    return re.fullmatch(SLUG_PATTERN, text) is not None


Slug = Annotated[
    str,
    Field(
        min_length=1,
        max_length=64,
        pattern=SLUG_PATTERN,
        description="Lower-case letters, digits, '-' and '_', starting with a letter or digit.",
    ),
]
"""An identifier safe in URLs: robot ids and space names."""

Identifier = Annotated[
    str,
    Field(
        min_length=1,
        max_length=64,
        pattern=r"^[A-Za-z0-9_.:/-]+$",
        description="Letters, digits and '_', '.', ':', '/', '-'.",
    ),
]
"""A node id inside one map."""

MergedIdentifier = Annotated[
    str,
    Field(
        min_length=1,
        max_length=129,
        pattern=r"^[A-Za-z0-9_./:-]+$",
        description="'<robot_id>/<node_id>' of the node's first member.",
    ),
]
"""A merged node id: a robot id and one of its node ids, joined by '/'."""


class WireModel(BaseModel):
    """Base of every wire type: strict types, unknown fields refused."""

    model_config = ConfigDict(strict=True, extra="forbid", validate_default=True)


class Pose2D(WireModel):
    """A planar pose: position in metres and yaw in radians (REP 103: x forward, y left)."""

    x: Coordinate = Field(0.0, description="Position along x, metres, |x| <= 1e5.")
    y: Coordinate = Field(0.0, description="Position along y, metres, |y| <= 1e5.")
    theta: Angle = Field(0.0, description="Yaw, radians, counter-clockwise from x, (-pi, pi].")

    @classmethod
    def of(cls, pose: tuple[float, float, float]) -> Pose2D:
        """The wire form of a pose ``(x, y, theta)`` (``schemas.geometry.Pose``)."""
        return cls(x=float(pose[0]), y=float(pose[1]), theta=float(pose[2]))

    def as_pose(self) -> tuple[float, float, float]:
        """This pose as ``(x, y, theta)`` (``schemas.geometry.Pose``)."""
        return (self.x, self.y, self.theta)
