"""One robot's map as it posts it: landmarks, links, an optional grid and trajectory."""

from __future__ import annotations

import itertools
import math
from typing import Annotated, Literal, Self

from pydantic import Field, field_validator, model_validator

from schemas.common import (
    MAX_ATTRIBUTE_NUMBER,
    MAX_ATTRIBUTES,
    MAX_COUNT,
    MAX_COVARIANCE,
    MAX_EXITS,
    MAX_LENGTH,
    MAX_LINKS,
    MAX_NODES,
    MAX_TRAJECTORY_POSES,
    Angle,
    Coordinate,
    Identifier,
    Seconds,
    Slug,
    WireModel,
)
from schemas.grid import OccupancyGrid

__all__ = [
    "HEADING_REFERENCES",
    "LINK_KINDS",
    "NODE_KINDS",
    "TOPOLOGY_SOURCES",
    "HeadingReference",
    "Link",
    "LinkKind",
    "Node",
    "NodeKind",
    "RobotMap",
    "TopologySource",
    "TrajectoryPose",
]

NodeKind = Literal[
    "corner", "t_junction", "x_junction", "dead_end", "door", "opening", "room", "unknown"
]
"""What a landmark is (Dedeoglu et al. 1999 §2.2.2, Fig. 3; the CRS report Fig. 6).

- ``corner``: a corridor turns (two exits at about 90 degrees).
- ``t_junction``: three exits.
- ``x_junction``: four exits.
- ``dead_end``: end of a corridor, one exit.
- ``door``: a door in a corridor wall (open or closed; see ``attributes["state"]``).
- ``opening``: a gap in a corridor wall that is not known to be a door.
- ``room``: the centre of a room or area (grid-derived maps, Bahrman et al.).
- ``unknown``: detected but not classified.
"""
NODE_KINDS: tuple[NodeKind, ...] = (
    "corner",
    "t_junction",
    "x_junction",
    "dead_end",
    "door",
    "opening",
    "room",
    "unknown",
)

LinkKind = Literal["corridor", "door", "open_space", "barrier"]
"""What connects two landmarks (Dedeoglu et al. 1999 §2.2.2)."""
LINK_KINDS: tuple[LinkKind, ...] = ("corridor", "door", "open_space", "barrier")

TopologySource = Literal["auto", "robot", "grid"]
"""Where the merge takes a map's graph from.

- ``robot``: ``nodes`` and ``links`` are the robot's own landmark graph, even when empty
  (a mapping robot that has not found a landmark yet).
- ``grid``: the robot sends only a grid; the service derives the graph from it (seeds
  000, 002, 003). ``nodes`` and ``links`` must be empty.
- ``auto`` (default): the robot's graph when it has nodes, else derived from the grid.
"""
TOPOLOGY_SOURCES: tuple[TopologySource, ...] = ("auto", "robot", "grid")

HeadingReference = Literal["compass", "odometry"]
"""How a map's headings are referenced (see DESIGN.md).

- ``compass``: the map's frame is aligned with the compass (x east, y north); two compass
  maps differ by a translation and a small rotation error.
- ``odometry``: the frame is the robot's start pose; the rotation to any other map is unknown.
"""
HEADING_REFERENCES: tuple[HeadingReference, ...] = ("compass", "odometry")

AttributeValue = str | int | float | bool

CovarianceEntry = Annotated[
    float, Field(allow_inf_nan=False, ge=-MAX_COVARIANCE, le=MAX_COVARIANCE)
]
"""One entry of a position covariance, square metres, |value| <= MAX_COVARIANCE (1e10)."""

LinkLength = Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=MAX_LENGTH)]
"""A distance along a link, metres, 0..MAX_LENGTH (1e6)."""


class Node(WireModel):
    """A landmark in one robot's map, in that robot's frame."""

    id: Identifier = Field(description="Unique within the map.")
    kind: NodeKind = Field(description="Landmark kind.")
    x: Coordinate = Field(description="Position along the map frame's x axis, metres, |x| <= 1e5.")
    y: Coordinate = Field(description="Position along the map frame's y axis, metres, |y| <= 1e5.")
    position_covariance: tuple[CovarianceEntry, CovarianceEntry, CovarianceEntry] | None = Field(
        default=None,
        description="Position covariance (xx, xy, yy), square metres; positive semi-definite, "
        "each entry |value| <= 1e10.",
    )
    exits: list[Angle] = Field(
        default_factory=list,
        max_length=MAX_EXITS,
        description="Headings of the corridors or openings that leave the node, radians in the "
        "map frame, (-pi, pi] (|value| <= 1e4 accepted and wrapped).",
    )
    detections: int = Field(
        default=1,
        ge=1,
        le=MAX_COUNT,
        description="How many times the landmark was detected (Dedeoglu et al. 1999), 1..1e9.",
    )
    visits: int = Field(
        default=0,
        ge=0,
        le=MAX_COUNT,
        description="How many times the robot actually visited it (Dedeoglu et al. 1999), 0..1e9.",
    )
    attributes: dict[str, AttributeValue] = Field(
        default_factory=dict,
        max_length=MAX_ATTRIBUTES,
        description="Free-form attributes, e.g. {'state': 'closed'} for a door: names up to "
        "64 characters, strings up to 256, numbers |value| <= 1e15.",
    )

    @field_validator("position_covariance")
    @classmethod
    def _covariance_psd(
        cls, value: tuple[float, float, float] | None
    ) -> tuple[float, float, float] | None:
        if value is None:
            return value
        xx, xy, yy = value
        if xx < 0 or yy < 0 or xx * yy - xy * xy < -1e-12:
            raise ValueError(
                f"position_covariance (xx={xx}, xy={xy}, yy={yy}) is not positive semi-definite"
            )
        return value

    @field_validator("attributes")
    @classmethod
    def _finite_attributes(cls, value: dict[str, AttributeValue]) -> dict[str, AttributeValue]:
        for key, item in value.items():
            if len(key) > 64:
                raise ValueError(f"attribute name {key[:16]!r}... is longer than 64 characters")
            if isinstance(item, float) and not math.isfinite(item):
                raise ValueError(f"attribute {key!r} is not a finite number")
            if (
                isinstance(item, int | float)
                and not isinstance(item, bool)
                and abs(item) > MAX_ATTRIBUTE_NUMBER
            ):
                raise ValueError(
                    f"attribute {key!r} is larger than {MAX_ATTRIBUTE_NUMBER:g} in magnitude"
                )
            if isinstance(item, str) and len(item) > 256:
                raise ValueError(f"attribute {key!r} is longer than 256 characters")
        return value


class Link(WireModel):
    """A traversable connection between two landmarks of one map."""

    source: Identifier = Field(description="Id of the node the link starts at.")
    target: Identifier = Field(description="Id of the node the link ends at.")
    length: LinkLength = Field(description="Distance travelled along the link, metres, 0..1e6.")
    bearing: Angle = Field(
        description="Direction from source to target in the map frame, radians, (-pi, pi]."
    )
    kind: LinkKind = Field(default="corridor", description="What the link passes through.")
    compass: Angle | None = Field(
        default=None, description="Raw compass heading while traversing, radians, if measured."
    )
    traversals: int = Field(
        default=1, ge=0, le=MAX_COUNT, description="How many times it was traversed, 0..1e9."
    )


class TrajectoryPose(WireModel):
    """One pose of the robot's own estimated path, in its map frame."""

    t: Seconds = Field(description="Time, seconds (the map's clock), 0..1e10.")
    x: Coordinate = Field(description="Metres, |x| <= 1e5.")
    y: Coordinate = Field(description="Metres, |y| <= 1e5.")
    theta: Angle = Field(description="Yaw, radians, (-pi, pi].")


class RobotMap(WireModel):
    """A full snapshot of one robot's map, as posted to the service.

    Everything is in the robot's own frame ``frame_id``; its start pose is the origin
    unless the trajectory says otherwise. Every post replaces the previous snapshot.
    """

    robot_id: Slug = Field(description="The robot's id, unique in its space.")
    seq: int = Field(ge=0, le=2**62, description="Snapshot number; increases with every post.")
    stamp: Seconds = Field(
        default=0.0,
        description="When the snapshot was made, seconds (the robot's clock), 0..1e10.",
    )
    frame_id: Identifier = Field(default="odom", description="Name of the robot's map frame.")
    heading_reference: HeadingReference = Field(
        description="'compass' if the frame is aligned with the compass, else 'odometry'."
    )
    nodes: list[Node] = Field(default_factory=list, max_length=MAX_NODES)
    links: list[Link] = Field(default_factory=list, max_length=MAX_LINKS)
    grid: OccupancyGrid | None = Field(
        default=None, description="The robot's local occupancy grid, in frame_id."
    )
    topology_source: TopologySource = Field(
        default="auto",
        description="'robot': nodes/links are the robot's own graph, even if empty; "
        "'grid': derive the graph from the grid; 'auto': derive only when there are no nodes.",
    )
    trajectory: list[TrajectoryPose] | None = Field(
        default=None,
        max_length=MAX_TRAJECTORY_POSES,
        description="The robot's estimated path, oldest first, in frame_id.",
    )

    @model_validator(mode="after")
    def _check_graph(self) -> Self:
        ids: set[str] = set()
        for index, node in enumerate(self.nodes):
            if node.id in ids:
                raise ValueError(f"nodes[{index}].id {node.id!r} is used by an earlier node")
            ids.add(node.id)
        for index, link in enumerate(self.links):
            if link.source not in ids:
                raise ValueError(f"links[{index}].source {link.source!r} names no node")
            if link.target not in ids:
                raise ValueError(f"links[{index}].target {link.target!r} names no node")
            if link.source == link.target:
                raise ValueError(f"links[{index}] links node {link.source!r} to itself")
        if self.topology_source == "grid":
            if self.grid is None:
                raise ValueError("topology_source 'grid' needs a grid")
            if self.nodes or self.links:
                raise ValueError("topology_source 'grid' derives the graph: send no nodes or links")
        if self.trajectory:
            times = [pose.t for pose in self.trajectory]
            if any(b < a for a, b in itertools.pairwise(times)):
                raise ValueError("trajectory times must not decrease")
        return self

    def node_index(self) -> dict[str, int]:
        """Map each node id to its position in ``nodes``."""
        return {node.id: index for index, node in enumerate(self.nodes)}
