"""The merged map the service serves: robots anchored in frame ``merged``, fused graph."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from schemas.common import (
    Angle,
    FiniteFloat,
    Identifier,
    MergedIdentifier,
    NonNegativeFloat,
    Pose2D,
    Slug,
    WireModel,
)
from schemas.reasons import REFUSAL_CODES, ReasonCode
from schemas.robot_map import LinkKind, NodeKind

__all__ = [
    "MERGED_FRAME",
    "Component",
    "Correspondence",
    "MergedLink",
    "MergedMap",
    "MergedNode",
    "NodeRef",
    "RobotStatus",
]

MERGED_FRAME: Literal["merged"] = "merged"
"""Frame id of the main component's common frame."""


class NodeRef(WireModel):
    """Names one node of one robot's map."""

    robot_id: Slug
    node_id: Identifier


class Correspondence(WireModel):
    """An anchoring landmark: a node of this robot matched to a node of another robot."""

    node_id: Identifier = Field(description="The node in this robot's map.")
    other_robot_id: Slug = Field(description="The robot it was matched against.")
    other_node_id: Identifier = Field(description="The node in the other robot's map.")
    residual_m: NonNegativeFloat = Field(
        description="Distance between the two after alignment, metres."
    )


class RobotStatus(WireModel):
    """How one robot's map sits in the merge."""

    robot_id: Slug
    seq: int = Field(ge=0, description="The seq of the snapshot that was merged.")
    component: int = Field(ge=0, description="Index into MergedMap.components.")
    anchored: bool = Field(
        description="True when the robot's frame is placed in frame 'merged' (component 0)."
    )
    pose: Pose2D | None = Field(
        default=None,
        description="Pose of the robot's frame in its component's frame (metres, radians); "
        "in 'merged' when anchored.",
    )
    confidence: float = Field(
        ge=0.0, le=1.0, allow_inf_nan=False, description="0..1; 1 for a component's root robot."
    )
    anchored_to: Slug | None = Field(
        default=None, description="The robot it was joined through; None for a root."
    )
    anchors: list[Correspondence] = Field(
        default_factory=list, description="The landmark correspondences that place it."
    )
    reason: str = Field(
        default="", description="Why it is, or is not yet, merged, in words for people."
    )
    reason_code: ReasonCode | None = Field(
        default=None,
        description="The same as a code for programs: 'anchored', 'root', 'alone', "
        "'left_out', or the refusal code of the robot's best match (RefusalCode: "
        + ", ".join(f"'{c}'" for c in REFUSAL_CODES)
        + "). None only in versions merged before codes existed.",
    )


class MergedNode(WireModel):
    """A landmark of the merged map; one or more robots' nodes fused."""

    id: MergedIdentifier
    component: int = Field(ge=0, description="Index into MergedMap.components.")
    kind: NodeKind
    x: FiniteFloat = Field(description="Metres, in the component's frame.")
    y: FiniteFloat = Field(description="Metres, in the component's frame.")
    exits: list[Angle] = Field(default_factory=list, description="Radians, component frame.")
    detections: int = Field(ge=1)
    visits: int = Field(ge=0)
    anchor: bool = Field(default=False, description="True when it anchors two robots' maps.")
    provenance: list[NodeRef] = Field(description="The robots' nodes fused into this one.")


class MergedLink(WireModel):
    """A link of the merged map, between two merged nodes."""

    source: MergedIdentifier
    target: MergedIdentifier
    component: int = Field(ge=0)
    length: NonNegativeFloat = Field(description="Metres.")
    bearing: Angle = Field(description="Radians, source to target, component frame.")
    kind: LinkKind
    traversals: int = Field(ge=0)
    robots: list[Slug] = Field(description="Robots whose maps contain this link.")


class Component(WireModel):
    """Robots whose maps are merged with each other."""

    index: int = Field(ge=0)
    frame_id: Identifier = Field(description="'merged' for component 0, else 'merged/<index>'.")
    root_robot_id: Slug = Field(description="The robot whose frame is this component's frame.")
    robot_ids: list[Slug]


class MergedMap(WireModel):
    """The result of merging every robot's latest map in one space.

    Component 0 is the main one and its frame is ``merged``; when not every robot could be
    anchored, the others form further components, each in its own frame.
    """

    version: int = Field(ge=0, description="Increases whenever the merged map changes.")
    frame_id: Literal["merged"] = MERGED_FRAME
    stamp: NonNegativeFloat = Field(default=0.0, description="When it was computed, Unix s.")
    robots: list[RobotStatus] = Field(default_factory=list)
    components: list[Component] = Field(default_factory=list)
    nodes: list[MergedNode] = Field(default_factory=list)
    links: list[MergedLink] = Field(default_factory=list)

    def robot(self, robot_id: str) -> RobotStatus | None:
        """The status of one robot, or None when it is not in this merge."""
        for status in self.robots:
            if status.robot_id == robot_id:
                return status
        return None
