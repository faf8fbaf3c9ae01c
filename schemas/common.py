"""Shared field types, limits and the planar pose used across the wire format."""

from __future__ import annotations

from typing import Annotated, Final

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from schemas.geometry import normalize_angle

__all__ = [
    "MAX_ATTRIBUTES",
    "MAX_EXITS",
    "MAX_GRID_CELLS",
    "MAX_GRID_SIDE",
    "MAX_LINKS",
    "MAX_NODES",
    "MAX_ROBOTS_PER_SPACE",
    "MAX_TRAJECTORY_POSES",
    "Angle",
    "FiniteFloat",
    "Identifier",
    "MergedIdentifier",
    "NonNegativeFloat",
    "Pose2D",
    "Slug",
    "WireModel",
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
MAX_ROBOTS_PER_SPACE: Final = 64
"""Most robots merged together in one space."""


FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
"""A finite float: NaN and infinities are refused."""

NonNegativeFloat = Annotated[float, Field(allow_inf_nan=False, ge=0.0)]
"""A finite float >= 0."""

Angle = Annotated[float, Field(allow_inf_nan=False), AfterValidator(normalize_angle)]
"""An angle in radians; any finite value is accepted and wrapped to (-pi, pi]."""

Slug = Annotated[
    str,
    Field(
        min_length=1,
        max_length=64,
        pattern=r"^[a-z0-9][a-z0-9_-]*$",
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

    x: FiniteFloat = Field(0.0, description="Position along x, metres.")
    y: FiniteFloat = Field(0.0, description="Position along y, metres.")
    theta: Angle = Field(0.0, description="Yaw, radians, counter-clockwise from x, (-pi, pi].")

    @classmethod
    def of(cls, pose: tuple[float, float, float]) -> Pose2D:
        """The wire form of a pose ``(x, y, theta)`` (``schemas.geometry.Pose``)."""
        return cls(x=float(pose[0]), y=float(pose[1]), theta=float(pose[2]))

    def as_pose(self) -> tuple[float, float, float]:
        """This pose as ``(x, y, theta)`` (``schemas.geometry.Pose``)."""
        return (self.x, self.y, self.theta)
