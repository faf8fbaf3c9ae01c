"""The merged map of a space and its other forms: grid, pictures, ROS files, graph."""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable
from typing import Any

from fastapi import APIRouter, Response

from schemas import MergedMap, RobotMap
from schemas.api import NavOccupancyGrid
from service.api import API_PREFIX
from service.api.conditional import etag_matches, not_modified, variant_etag
from service.api.deps import CacheDep, IfNoneMatch, ReaderDep, SpaceName, StoreDep
from service.api.error_handlers import ERROR_RESPONSES
from service.errors import NotFoundError
from service.exports import (
    generate_graphml,
    generate_nav_grid,
    generate_node_link,
    generate_ros_zip,
)
from service.merge_job import decompress
from service.render import png_bytes, render_grid, render_overlay
from service.snapshots import MergedSnapshot, SnapshotCache

__all__ = ["router"]

router = APIRouter(prefix=f"{API_PREFIX}/spaces/{{space}}/map", tags=["merged map"])

_NOT_MODIFIED: dict[int | str, dict[str, Any]] = {
    304: {"description": "Not modified (If-None-Match holds the current ETag)."}
}
_ERRORS = ERROR_RESPONSES(401, 403, 404, 422, 503)


def _binary(media_type: str, description: str) -> dict[int | str, dict[str, Any]]:
    return {
        200: {
            "description": description,
            "content": {media_type: {"schema": {"type": "string", "format": "binary"}}},
        },
        **_NOT_MODIFIED,
        **_ERRORS,
    }


async def _serve(
    cache: SnapshotCache,
    space: str,
    if_none_match: str | None,
    variant: str,
    media_type: str,
    make: Callable[[MergedSnapshot], bytes],
    *,
    filename: str | None = None,
) -> Response:
    """Answer with one representation of the head version, computed once per version on
    the snapshot cache's bounded executor (concurrent first requests share it; no request
    thread is held while it runs)."""
    head = await asyncio.to_thread(cache.head, space)
    assert head.merged_etag is not None
    etag = variant_etag(head.merged_etag, variant)
    if etag_matches(if_none_match, etag):
        return not_modified(etag)
    snapshot = await asyncio.to_thread(cache.get, space, head)
    content = await asyncio.wrap_future(cache.derive(snapshot, variant, lambda: make(snapshot)))
    headers = {
        "ETag": variant_etag(snapshot.etag, variant),
        "X-Merged-Version": str(snapshot.version),
        "Cache-Control": "no-cache",
    }
    if filename:
        headers["Content-Disposition"] = (
            f'attachment; filename="{space}-v{snapshot.version}-{filename}"'
        )
    return Response(content, media_type=media_type, headers=headers)


def _grid_of(snapshot: MergedSnapshot) -> Any:
    grid = snapshot.grid()
    if grid is None:
        raise NotFoundError(
            f"the merged map of space {snapshot.space!r} (version {snapshot.version}) has no "
            "grid: no robot of component 0 sent one"
        )
    return grid


@router.get(
    "",
    operation_id="get_merged_map",
    summary="The merged map",
    response_model=MergedMap,
    responses={**_NOT_MODIFIED, **_ERRORS},
)
def get_merged_map(
    space: SpaceName, _auth: ReaderDep, cache: CacheDep, if_none_match: IfNoneMatch = None
) -> Response:
    """The latest completed merged map: robots, components, fused nodes and links.

    Every service process sharing the database serves the same bytes for a version.
    The ETag changes with the version; `If-None-Match` with it gives 304. The version is
    also in the `X-Merged-Version` header.
    """
    head = cache.head(space)
    assert head.merged_etag is not None
    if etag_matches(if_none_match, head.merged_etag):
        return not_modified(head.merged_etag)
    snapshot = cache.get(space, head)
    return Response(
        snapshot.merged_json,
        media_type="application/json",
        headers={
            "ETag": snapshot.etag,
            "X-Merged-Version": str(snapshot.version),
            "Cache-Control": "no-cache",
        },
    )


@router.get(
    "/grid",
    operation_id="get_merged_grid",
    summary="The merged occupancy grid (nav_msgs/OccupancyGrid JSON)",
    response_model=NavOccupancyGrid,
    responses={**_NOT_MODIFIED, **_ERRORS},
)
async def get_merged_grid(
    space: SpaceName, _auth: ReaderDep, cache: CacheDep, if_none_match: IfNoneMatch = None
) -> Response:
    """Component 0's grids overlaid in frame 'merged', as nav_msgs/OccupancyGrid (ROS 2
    field names; `data` row-major from cell (0, 0), -1 unknown, 0..100). 404 without grid."""
    return await _serve(
        cache,
        space,
        if_none_match,
        "grid",
        "application/json",
        lambda s: generate_nav_grid(_grid_of(s), stamp=s.stamp),
    )


@router.get(
    "/grid.png",
    operation_id="get_merged_grid_png",
    summary="The merged grid as a PNG",
    response_class=Response,
    responses=_binary("image/png", "One pixel per cell, top row = largest y."),
)
async def get_merged_grid_png(
    space: SpaceName, _auth: ReaderDep, cache: CacheDep, if_none_match: IfNoneMatch = None
) -> Response:
    """Grey levels as map_saver: free 254, occupied 0, unknown 205; 404 without grid."""
    return await _serve(
        cache,
        space,
        if_none_match,
        "grid-png",
        "image/png",
        lambda s: png_bytes(render_grid(_grid_of(s))),
    )


@router.get(
    "/overlay.png",
    operation_id="get_merged_overlay_png",
    summary="The merged map drawn over the merged grid",
    response_class=Response,
    responses=_binary("image/png", "The overlay picture."),
)
async def get_merged_overlay_png(
    space: SpaceName,
    _auth: ReaderDep,
    cache: CacheDep,
    store: StoreDep,
    if_none_match: IfNoneMatch = None,
) -> Response:
    """Merged grid, fused graph, anchoring landmarks circled, each robot's frame and path
    in its own colour (after Dedeoglu et al. 1999, Fig. 12). Trajectories come from the robots'
    latest
    stored maps."""

    def make(snapshot: MergedSnapshot) -> bytes:
        maps = [RobotMap.model_validate_json(decompress(m.body)) for m in store.robot_maps(space)]
        image = render_overlay(snapshot.merged(), snapshot.grid(), maps, poses=snapshot.poses())
        return png_bytes(image)

    return await _serve(cache, space, if_none_match, "overlay-png", "image/png", make)


@router.get(
    "/ros.zip",
    operation_id="get_merged_ros_map",
    summary="The merged grid as ROS map_server files (zip of map.yaml + map.pgm)",
    response_class=Response,
    responses=_binary("application/zip", "map.yaml and map.pgm, as map_saver writes them."),
)
async def get_merged_ros_map(
    space: SpaceName, _auth: ReaderDep, cache: CacheDep, if_none_match: IfNoneMatch = None
) -> Response:
    """`unzip` it and run `ros2 run nav2_map_server map_server --ros-args -p
    yaml_filename:=map.yaml` (or ROS 1 `rosrun map_server map_server map.yaml`)."""
    return await _serve(
        cache,
        space,
        if_none_match,
        "ros-zip",
        "application/zip",
        lambda s: generate_ros_zip(_grid_of(s)),
        filename="map.zip",
    )


@router.get(
    "/graph.graphml",
    operation_id="get_merged_graphml",
    summary="The fused landmark graph as GraphML",
    response_class=Response,
    responses=_binary("application/graphml+xml", "A directed multigraph."),
)
async def get_merged_graphml(
    space: SpaceName, _auth: ReaderDep, cache: CacheDep, if_none_match: IfNoneMatch = None
) -> Response:
    """Nodes carry kind, x, y, component, anchor, ...; edges kind, length, bearing, ..."""
    return await _serve(
        cache,
        space,
        if_none_match,
        "graphml",
        "application/graphml+xml",
        lambda s: generate_graphml(s.merged()),
    )


@router.get(
    "/graph.json",
    operation_id="get_merged_node_link",
    summary="The fused landmark graph as node-link JSON",
    response_class=Response,
    responses={
        200: {
            "description": "networkx node-link data: directed, multigraph, graph, nodes, links.",
            "content": {"application/json": {"schema": {"type": "object"}}},
        },
        **_NOT_MODIFIED,
        **_ERRORS,
    },
)
async def get_merged_node_link(
    space: SpaceName, _auth: ReaderDep, cache: CacheDep, if_none_match: IfNoneMatch = None
) -> Response:
    """The same graph as GraphML, for d3 or `networkx.node_link_graph(data, edges="links")`."""
    return await _serve(
        cache,
        space,
        if_none_match,
        "node-link",
        "application/json",
        lambda s: json.dumps(generate_node_link(s.merged())).encode("utf-8"),
    )
