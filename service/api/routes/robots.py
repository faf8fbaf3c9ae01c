"""Robots of a space: post a map, list the robots, read one robot's map, delete a robot."""

from __future__ import annotations

import hashlib
import logging

from fastapi import APIRouter, Response, status

from schemas import RobotMap
from schemas.api import MapAccepted, RobotsPublic, RobotSummary
from service.api import API_PREFIX
from service.api.body import RawJsonBody, parse_robot_map
from service.api.conditional import etag_matches, not_modified
from service.api.deps import (
    AdminDep,
    CacheDep,
    IfNoneMatch,
    ReaderDep,
    RobotId,
    RuntimeDep,
    SpaceName,
    StoreDep,
    WriterDep,
)
from service.api.error_handlers import ERROR_RESPONSES
from service.errors import FieldProblem, InvalidInputError, MergePendingError, NotFoundError
from service.merge_job import compress, decompress

__all__ = ["router"]

_log = logging.getLogger("service.robots")

router = APIRouter(prefix=f"{API_PREFIX}/spaces/{{space}}/robots", tags=["robots"])

_POST_DOC = """Store a full snapshot of one robot's map (its own frame) as that robot's latest.

The answer comes before the merge: `merged_version` says which merged map will include
it (the first whose `version` is >= that number; watch `/events` or poll `/map`).

- 202: stored. 200: this exact seq and body were already stored (an idempotent repost).
- 409: `seq` is older than the stored one, or equal with a different body.
- 422: invalid map (each field named), or the body's `robot_id` is not the path's.
"""


@router.post(
    "/{robot_id}/maps",
    operation_id="post_robot_map",
    summary="Post a robot's map snapshot",
    description=_POST_DOC,
    status_code=status.HTTP_202_ACCEPTED,
    response_model=MapAccepted,
    responses={
        200: {"model": MapAccepted, "description": "Already stored (idempotent repost)."},
        **ERROR_RESPONSES(401, 403, 409, 413, 415, 422, 503),
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {"application/json": {"schema": {"$ref": "#/components/schemas/RobotMap"}}},
        }
    },
)
def post_robot_map(
    space: SpaceName,
    robot_id: RobotId,
    _auth: WriterDep,
    body: RawJsonBody,
    runtime: RuntimeDep,
    response: Response,
) -> MapAccepted:
    """See ``_POST_DOC``; runs in the thread pool (validation and the commit block)."""
    try:
        robot_map = parse_robot_map(body)
    except InvalidInputError:
        runtime.metrics.posts.labels("rejected").inc()
        raise
    if robot_map.robot_id != robot_id:
        runtime.metrics.posts.labels("rejected").inc()
        message = (
            f"the body's robot_id {robot_map.robot_id!r} is not the path's robot_id {robot_id!r}"
        )
        raise InvalidInputError(
            message, fields=(FieldProblem("body.robot_id", message, "robot_id_mismatch"),)
        )
    canonical = robot_map.model_dump_json().encode("utf-8")
    sha256 = hashlib.sha256(canonical).hexdigest()
    result = runtime.store.put_robot_map(
        space,
        robot_id,
        seq=robot_map.seq,
        sha256=sha256,
        body=compress(canonical),
        stamp=robot_map.stamp,
        node_count=len(robot_map.nodes),
        link_count=len(robot_map.links),
        has_grid=robot_map.grid is not None,
    )
    if result.duplicate:
        runtime.metrics.posts.labels("duplicate").inc()
        response.status_code = status.HTTP_200_OK
    else:
        runtime.metrics.posts.labels("stored").inc()
        runtime.scheduler.poke(space, robot_id)
    return MapAccepted(
        space=space,
        robot_id=robot_id,
        seq=result.seq,
        merged_version=result.revision,
        duplicate=result.duplicate,
        sha256=result.sha256,
    )


@router.get(
    "",
    operation_id="list_robots",
    summary="List a space's robots with their status",
    response_model=RobotsPublic,
    responses=ERROR_RESPONSES(401, 403, 404, 422, 503),
)
def list_robots(
    space: SpaceName, _auth: ReaderDep, store: StoreDep, cache: CacheDep
) -> RobotsPublic:
    """Each robot's last stored seq, and how the latest merged map placed it.

    `pose` is the pose of the robot's frame in frame 'merged' and is set only when the
    robot is anchored (component 0); `merged_seq` is the seq that merge used.
    """
    rows = store.robots(space)
    if rows is None:
        raise NotFoundError(f"space {space!r} does not exist")
    try:
        snapshot = cache.get(space)
    except MergePendingError:
        snapshot = None
    merged = snapshot.merged() if snapshot is not None else None
    statuses = {s.robot_id: s for s in merged.robots} if merged is not None else {}
    data = []
    for row in rows:
        robot_status = statuses.get(row.robot_id)
        anchored = robot_status is not None and robot_status.anchored
        data.append(
            RobotSummary(
                robot_id=row.robot_id,
                seq=row.seq,
                stamp=row.stamp,
                received_at=row.received_at,
                nodes=row.node_count,
                links=row.link_count,
                has_grid=row.has_grid,
                merged_seq=robot_status.seq if robot_status else None,
                anchored=anchored,
                component=robot_status.component if robot_status else None,
                pose=robot_status.pose if robot_status and anchored else None,
                confidence=robot_status.confidence if robot_status else None,
                anchored_to=robot_status.anchored_to if robot_status else None,
                reason=robot_status.reason if robot_status else "not merged yet",
                reason_code=robot_status.reason_code if robot_status else None,
            )
        )
    return RobotsPublic(
        space=space,
        merged_version=snapshot.version if snapshot is not None else None,
        data=data,
        count=len(data),
    )


@router.get(
    "/{robot_id}/map",
    operation_id="get_robot_map",
    summary="A robot's latest map",
    response_model=RobotMap,
    responses={
        304: {"description": "Not modified (If-None-Match holds the current ETag)."},
        **ERROR_RESPONSES(401, 403, 404, 422, 503),
    },
)
def get_robot_map(
    space: SpaceName,
    robot_id: RobotId,
    _auth: ReaderDep,
    store: StoreDep,
    if_none_match: IfNoneMatch = None,
) -> Response:
    """The robot's latest stored snapshot, as stored (canonical JSON); ETag is its SHA-256."""
    stored = store.robot_map(space, robot_id)
    if stored is None:
        if store.space(space) is None:
            raise NotFoundError(f"space {space!r} does not exist")
        raise NotFoundError(f"robot {robot_id!r} has no map in space {space!r}")
    etag = f'"{stored.sha256}"'
    if etag_matches(if_none_match, etag):
        return not_modified(etag)
    return Response(
        decompress(stored.body),
        media_type="application/json",
        headers={"ETag": etag, "Cache-Control": "no-cache"},
    )


@router.delete(
    "/{robot_id}",
    operation_id="delete_robot",
    summary="Delete a robot and its map (admin)",
    status_code=status.HTTP_204_NO_CONTENT,
    response_class=Response,
    responses=ERROR_RESPONSES(401, 403, 404, 422, 503),
)
def delete_robot(
    space: SpaceName, robot_id: RobotId, _auth: AdminDep, runtime: RuntimeDep
) -> Response:
    """Remove the robot's map; the space is merged again without it. Needs an admin token."""
    revision = runtime.store.delete_robot(space, robot_id)
    runtime.scheduler.poke(space)
    _log.info(
        "deleted robot %r of space %r (revision %d)",
        robot_id,
        space,
        revision,
        extra={"space": space, "robot_id": robot_id},
    )
    return Response(status_code=status.HTTP_204_NO_CONTENT)
