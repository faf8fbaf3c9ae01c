"""Grid topology of the merged map: its regions as a picture, and paths planned on them."""

from __future__ import annotations

import asyncio
import math
import re
import threading
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, Query, Response
from PIL import Image

from merging.topology import (
    NoPathError,
    PathPlanner,
    RegionSegmentation,
    TopologyError,
    regions_overlay,
    segment_regions,
)
from schemas import OccupancyGrid
from schemas.api import ErrorResponse, PlannedPathPublic
from service.api import API_PREFIX
from service.api.conditional import etag_matches, not_modified, variant_etag
from service.api.deps import CacheDep, IfNoneMatch, ReaderDep, SpaceName
from service.api.error_handlers import ERROR_RESPONSES
from service.errors import FieldProblem, InvalidInputError, NotFoundError
from service.render import png_bytes, render_grid
from service.snapshots import MergedSnapshot

__all__ = ["router"]

router = APIRouter(prefix=f"{API_PREFIX}/spaces/{{space}}/map", tags=["grid topology"])

SegmentationMethod = Literal["thrun", "bahrman"]

_NUMBER = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d{1,2})?"
# At most 100 characters and a two-digit exponent: every match is a finite float.
_POINT_PATTERN = rf"^{_NUMBER},{_NUMBER}$"
_POINT = re.compile(_POINT_PATTERN)
_POINT_MAX_LENGTH = 100

_NOT_FOUND = {
    "model": ErrorResponse,
    "description": "Unknown space, no merged map yet (error 'merge_pending'), or the merged "
    "map has no grid (or no free space to cut into regions).",
}
_ERRORS: dict[int | str, dict[str, Any]] = {**ERROR_RESPONSES(401, 403, 422, 503), 404: _NOT_FOUND}

Method = Annotated[
    SegmentationMethod,
    Query(
        description="How the grid is cut into regions: 'thrun', Thrun's critical lines "
        "(Thrun and Bücken 1996), or 'bahrman', Bahrman et al.'s door hypotheses on the skeleton "
        "(Bahrman et al.).",
    ),
]


def _point_query(alias: str, what: str, example: str) -> Any:
    return Query(
        alias=alias,
        max_length=_POINT_MAX_LENGTH,
        description=f"The {what}: 'x,y' in frame 'merged', metres (two finite decimal "
        "numbers, no spaces).",
        examples=[example],
        json_schema_extra={"pattern": _POINT_PATTERN},
    )


@dataclass(frozen=True)
class _Segmented:
    """The segmentation of one version's grid, or why there is none (kept either way)."""

    segmentation: RegionSegmentation | None
    problem: str = ""


@dataclass
class _GuardedPlanner:
    """A PathPlanner and the lock its caches need (they are not thread-safe)."""

    planner: PathPlanner
    lock: threading.Lock = field(default_factory=threading.Lock)


def _merged_grid(snapshot: MergedSnapshot) -> OccupancyGrid:
    grid = snapshot.grid()
    if grid is None:
        raise NotFoundError(
            f"the merged map of space {snapshot.space!r} (version {snapshot.version}) has no "
            "grid: no robot of component 0 sent one"
        )
    return grid


def _segment(grid: OccupancyGrid, method: SegmentationMethod) -> _Segmented:
    try:
        return _Segmented(segment_regions(grid, method=method))
    except TopologyError as exc:
        return _Segmented(None, str(exc))


def _segmentation(snapshot: MergedSnapshot, method: SegmentationMethod) -> RegionSegmentation:
    """The version's grid cut into regions, computed once per version and method."""
    grid = _merged_grid(snapshot)
    made = snapshot.memo(f"regions-{method}", lambda: _segment(grid, method))
    if made.segmentation is None:
        raise NotFoundError(
            f"the merged grid of space {snapshot.space!r} (version {snapshot.version}) "
            f"cannot be cut into regions: {made.problem}"
        )
    return made.segmentation


def _planner(snapshot: MergedSnapshot, method: SegmentationMethod) -> _GuardedPlanner:
    segmentation = _segmentation(snapshot, method)
    return snapshot.memo(f"planner-{method}", lambda: _GuardedPlanner(PathPlanner(segmentation)))


def _regions_png(snapshot: MergedSnapshot, method: SegmentationMethod) -> bytes:
    segmentation = _segmentation(snapshot, method)
    picture = render_grid(_merged_grid(snapshot)).convert("RGBA")
    regions = Image.fromarray(regions_overlay(segmentation), "RGBA")
    return png_bytes(Image.alpha_composite(picture, regions).convert("RGB"))


def _bad_point(name: str, message: str, kind: str) -> InvalidInputError:
    return InvalidInputError(
        f"query.{name}: {message}", fields=(FieldProblem(f"query.{name}", message, kind),)
    )


def _parse_point(text: str, name: str) -> tuple[float, float]:
    """'x,y' as two finite floats; 422 naming the query parameter otherwise."""
    if _POINT.fullmatch(text):
        x, y = (float(v) for v in text.split(","))
        if math.isfinite(x) and math.isfinite(y):
            return x, y
    raise _bad_point(
        name,
        f"expected 'x,y', two finite decimal numbers in metres (frame 'merged'), got {text!r}",
        "point",
    )


def _check_point(
    guarded: _GuardedPlanner, xy: tuple[float, float], name: str, version: int
) -> None:
    """Refuse a point off the grid, in a cell the merged grid does not mark free, or where
    no region the robot can reach is near."""
    planner = guarded.planner
    segmentation = planner.segmentation
    where = f"({xy[0]:.2f}, {xy[1]:.2f}) m"
    row, col = (round(float(v)) for v in segmentation.frame.xy_to_cells(np.array([xy]))[0])
    height, width = segmentation.labels.shape
    if not (0 <= row < height and 0 <= col < width):
        raise _bad_point(
            name, f"{where} lies outside the merged grid (version {version})", "outside_grid"
        )
    if not segmentation.maps.thresholded[row, col]:
        raise _bad_point(
            name,
            f"{where} is not in free space: the merged grid (version {version}) marks that "
            "cell occupied or unknown",
            "not_free",
        )
    try:
        flat = planner.cell_of(xy, name)
    except TopologyError as exc:
        raise _bad_point(name, str(exc), "not_free") from exc
    if segmentation.labels.flat[flat] == 0:
        raise _bad_point(
            name,
            f"{where} lies in a free pocket too small to be a region (version {version})",
            "no_region",
        )


@router.get(
    "/regions.png",
    operation_id="get_merged_regions_png",
    summary="The merged grid cut into regions (a PNG)",
    response_class=Response,
    responses={
        200: {
            "description": "One pixel per cell, top row = largest y: each region in its own "
            "colour over the grid's grey levels, critical lines dark.",
            "content": {"image/png": {"schema": {"type": "string", "format": "binary"}}},
        },
        304: {"description": "Not modified (If-None-Match holds the current ETag)."},
        **_ERRORS,
    },
)
async def get_merged_regions_png(
    space: SpaceName,
    _auth: ReaderDep,
    cache: CacheDep,
    method: Method = "thrun",
    if_none_match: IfNoneMatch = None,
) -> Response:
    """The merged grid segmented into regions, the way paths are planned on it: the
    configuration space is cut along critical lines (the narrowest passages, such as
    doors: Thrun and Bücken 1996) or along Bahrman et al.'s door hypotheses, and flood-filled.
    Regions are
    coloured over map_saver's grey levels (free 254, occupied 0, unknown 205); cells of
    no region keep their grey. Computed once per merged version; ETag and 304 as /grid.png.
    404 when the merged map has no grid."""
    head = await asyncio.to_thread(cache.head, space)
    assert head.merged_etag is not None
    variant = f"regions-{method}-png"
    etag = variant_etag(head.merged_etag, variant)
    if etag_matches(if_none_match, etag):
        return not_modified(etag)
    snapshot = await asyncio.to_thread(cache.get, space, head)
    future = cache.derive(snapshot, variant, lambda: _regions_png(snapshot, method))
    content = await asyncio.wrap_future(future)
    return Response(
        content,
        media_type="image/png",
        headers={
            "ETag": variant_etag(snapshot.etag, variant),
            "X-Merged-Version": str(snapshot.version),
            "Cache-Control": "no-cache",
        },
    )


@router.get(
    "/path",
    operation_id="get_merged_path",
    summary="A path between two points of the merged map",
    response_model=PlannedPathPublic,
    responses={
        **_ERRORS,
        404: {
            "model": ErrorResponse,
            "description": f"{_NOT_FOUND['description']} Also when no path joins the two "
            "points (message 'no path: ...').",
        },
        422: {
            "model": ErrorResponse,
            "description": "'from' or 'to' is not 'x,y', lies outside the merged grid, is not "
            "in free space, or lies in no region; 'fields' names the parameter.",
        },
    },
)
def get_merged_path(
    space: SpaceName,
    _auth: ReaderDep,
    cache: CacheDep,
    response: Response,
    start: Annotated[str, _point_query("from", "start", "0.5,0")],
    goal: Annotated[str, _point_query("to", "goal", "3.5,0")],
    method: Method = "thrun",
) -> PlannedPathPublic:
    """The shortest path from `from` to `to` that follows the best plan on the region graph
    (Dijkstra over the critical lines), found on the merged grid's configuration space
    (free cells farther than the robot radius, 0.2 m, from any obstacle; Thrun and Bücken 1996
    reports
    1.82 % longer paths than grid-only planning for far fewer expansions).

    Both points must lie in free cells of the merged grid; a point closer to a wall than
    the robot radius starts from the nearest cell the robot can occupy. The first query on
    a merged version builds the planner (measured through the service: 0.06-0.19 s on
    400 x 400 cell crops of real floor plans, 1.7 s on a 1194 x 685 one); later queries
    reuse it (about 10 ms) until the version changes.
    422 for a bad point (naming it), 404 without a grid or when no path joins them.
    """
    start_xy = _parse_point(start, "from")
    goal_xy = _parse_point(goal, "to")
    snapshot = cache.get(space)
    guarded = _planner(snapshot, method)
    _check_point(guarded, start_xy, "from", snapshot.version)
    _check_point(guarded, goal_xy, "to", snapshot.version)
    try:
        with guarded.lock:
            path = guarded.planner.topological_path(start_xy, goal_xy)
    except NoPathError as exc:
        raise NotFoundError(f"{exc} (space {space!r}, merged version {snapshot.version})") from exc
    except TopologyError as exc:
        raise InvalidInputError(str(exc)) from exc
    response.headers["X-Merged-Version"] = str(snapshot.version)
    response.headers["Cache-Control"] = "no-cache"
    return PlannedPathPublic(
        space=space,
        version=snapshot.version,
        method=method,
        points=[(float(x), float(y)) for x, y in path.points],
        length_m=float(path.length),
        regions=[int(r) for r in path.regions],
        expansions=int(path.expansions),
        refinement_expansions=int(path.refinement_expansions),
    )
