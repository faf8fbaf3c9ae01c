"""Request and response models of the HTTP API that are not wire types of the maps."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from schemas.common import FiniteFloat, NonNegativeFloat, Pose2D, Slug, WireModel
from schemas.reasons import ReasonCode

__all__ = [
    "ErrorField",
    "ErrorResponse",
    "LiveStatus",
    "MapAccepted",
    "MapMetaData",
    "MergedMapChanged",
    "NavOccupancyGrid",
    "PlannedPathPublic",
    "ReadyStatus",
    "RobotSummary",
    "RobotsPublic",
    "RosHeader",
    "RosPoint",
    "RosPose",
    "RosQuaternion",
    "RosTime",
    "SpaceSummary",
    "SpacesPublic",
]


class ErrorField(WireModel):
    """One thing wrong with a request."""

    field: str = Field(
        description="Where: 'body.nodes[3].x', 'path.robot_id', 'header.if-none-match', ..."
    )
    message: str = Field(description="What is wrong, in words.")
    type: str = Field(description="A machine-readable kind, e.g. 'missing', 'string_pattern'.")


class ErrorResponse(WireModel):
    """The body of every 4xx and 5xx answer."""

    error: str = Field(
        description="A machine-readable code: validation_error, not_found, merge_pending, "
        "conflict, unauthorized, forbidden, payload_too_large, unsupported_media_type, "
        "method_not_allowed, too_many_requests, internal_error, unavailable, busy."
    )
    message: str = Field(description="What went wrong, in one sentence for people.")
    fields: list[ErrorField] = Field(
        default_factory=list, description="For validation errors: each field and its problem."
    )
    request_id: str | None = Field(
        default=None, description="The X-Request-ID of the request, to find it in the logs."
    )


class MapAccepted(WireModel):
    """The answer to a posted robot map."""

    space: Slug
    robot_id: Slug
    seq: int = Field(ge=0, description="The seq now stored for this robot.")
    merged_version: int = Field(
        ge=0,
        description="The first merged map whose version is >= this number includes the "
        "snapshot (versions may skip numbers: merges are debounced).",
    )
    duplicate: bool = Field(
        description="True when this exact snapshot was already stored (an idempotent repost)."
    )
    sha256: str = Field(description="SHA-256 of the stored snapshot's canonical JSON, hex.")


class RobotSummary(WireModel):
    """One robot of a space: what it last posted and where the merge put it."""

    robot_id: Slug
    seq: int = Field(ge=0, description="The last stored seq.")
    stamp: NonNegativeFloat = Field(description="The snapshot's own stamp (robot clock), s.")
    received_at: NonNegativeFloat = Field(description="When the service stored it, Unix s.")
    nodes: int = Field(ge=0, description="Nodes in the last snapshot.")
    links: int = Field(ge=0, description="Links in the last snapshot.")
    has_grid: bool = Field(description="True when the last snapshot carries a grid.")
    merged_seq: int | None = Field(
        default=None, description="The seq the current merged map used; None if not merged yet."
    )
    anchored: bool = Field(description="True when placed in frame 'merged' (component 0).")
    component: int | None = Field(default=None, ge=0, description="Its component, if merged.")
    pose: Pose2D | None = Field(
        default=None, description="Pose of its frame in frame 'merged'; None unless anchored."
    )
    confidence: float | None = Field(default=None, ge=0.0, le=1.0, allow_inf_nan=False)
    anchored_to: Slug | None = Field(default=None, description="The robot it was joined through.")
    reason: str = Field(default="", description="Why it is, or is not yet, anchored.")
    reason_code: ReasonCode | None = Field(
        default=None,
        description="The same as a code (RobotStatus.reason_code); None before its first merge.",
    )


class RobotsPublic(WireModel):
    """The robots of one space."""

    space: Slug
    merged_version: int | None = Field(
        description="Version of the merged map the anchoring fields come from."
    )
    data: list[RobotSummary]
    count: int = Field(ge=0)


class SpaceSummary(WireModel):
    """One space: a building that robots map together."""

    name: Slug
    robots: int = Field(ge=0, description="Robots with a stored map.")
    revision: int = Field(ge=0, description="Increases with every accepted map or deletion.")
    merged_version: int | None = Field(description="Latest merged version; None before any.")


class SpacesPublic(WireModel):
    """Every space the service knows."""

    data: list[SpaceSummary]
    count: int = Field(ge=0)


class MergedMapChanged(WireModel):
    """The data of a ``merged`` server-sent event."""

    space: Slug
    version: int = Field(ge=0)
    etag: str = Field(description="The ETag GET /map answers for this version.")


class PlannedPathPublic(WireModel):
    """A path between two points of the merged map, planned on its region graph and
    refined on its grid (Thrun and Bücken 1996: the shortest grid path that follows the region
    plan)."""

    space: Slug
    version: int = Field(ge=0, description="The merged version the path was planned on.")
    frame_id: Literal["merged"] = Field(
        default="merged", description="The frame of the points: component 0's frame."
    )
    method: Literal["thrun", "bahrman"] = Field(
        description="How the grid was cut into regions: critical lines (Thrun and Bücken "
        "1996) or door hypotheses (Bahrman et al.)."
    )
    points: list[tuple[FiniteFloat, FiniteFloat]] = Field(
        description="Waypoints (x, y), metres, from the start to the goal: centres of the "
        "grid cells where the path turns (a point within the robot radius of a wall starts "
        "from the nearest cell the robot can occupy)."
    )
    length_m: NonNegativeFloat = Field(description="Length along the waypoints, metres.")
    regions: list[int] = Field(description="Ids of the regions the path passes, in order.")
    expansions: int = Field(
        ge=0, description="Critical lines the search on the region graph settled."
    )
    refinement_expansions: int = Field(
        ge=0, description="Grid cells settled while following the region plan on the grid."
    )


class LiveStatus(WireModel):
    """The answer of /livez."""

    status: Literal["ok"] = "ok"


class ReadyStatus(WireModel):
    """The answer of /readyz."""

    status: Literal["ready", "unavailable"]
    database: str = Field(description="'ok', or what is wrong with the database.")
    schema_version: int | None = Field(description="Applied storage schema version.")
    merge_worker: str = Field(
        description="'ok', 'starting', or what is wrong with the merge worker (posts are "
        "still accepted and stored)."
    )


# nav_msgs/OccupancyGrid as JSON, field for field (ROS 2 message definitions, as rosbridge
# encodes them): builtin_interfaces/Time, std_msgs/Header, geometry_msgs/Pose.


class RosTime(WireModel):
    """builtin_interfaces/Time."""

    sec: int = Field(ge=0)
    nanosec: int = Field(ge=0, lt=1_000_000_000)


class RosHeader(WireModel):
    """std_msgs/Header."""

    stamp: RosTime
    frame_id: str


class RosPoint(WireModel):
    """geometry_msgs/Point, metres."""

    x: FiniteFloat
    y: FiniteFloat
    z: FiniteFloat


class RosQuaternion(WireModel):
    """geometry_msgs/Quaternion."""

    x: FiniteFloat
    y: FiniteFloat
    z: FiniteFloat
    w: FiniteFloat


class RosPose(WireModel):
    """geometry_msgs/Pose."""

    position: RosPoint
    orientation: RosQuaternion


class MapMetaData(WireModel):
    """nav_msgs/MapMetaData."""

    map_load_time: RosTime
    resolution: float = Field(gt=0.0, allow_inf_nan=False, description="Metres per cell.")
    width: int = Field(ge=1, description="Cells along x.")
    height: int = Field(ge=1, description="Cells along y.")
    origin: RosPose = Field(description="Pose of the corner of cell (0, 0).")


class NavOccupancyGrid(WireModel):
    """nav_msgs/OccupancyGrid: row-major int8 cells from (0, 0), -1 unknown, 0..100."""

    header: RosHeader
    info: MapMetaData
    data: list[int] = Field(description="width*height cells, row-major from cell (0, 0).")
