"""Server-sent events: one ``merged`` event whenever a space's merged map changes."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Header, Request
from fastapi.responses import StreamingResponse

from schemas.api import MergedMapChanged
from service.api import API_PREFIX
from service.api.deps import CacheDep, ReaderDep, RuntimeDep, SpaceName
from service.api.error_handlers import ERROR_RESPONSES
from service.errors import MergePendingError, TooManyStreamsError
from service.events import EventHub, MergeNotice, StreamCounter

__all__ = ["router"]

router = APIRouter(prefix=f"{API_PREFIX}/spaces/{{space}}", tags=["events"])

_RETRY_MS = 2000


def _event(notice: MergeNotice) -> bytes:
    data = MergedMapChanged(space=notice.space, version=notice.version, etag=notice.etag)
    return f"id: {notice.version}\nevent: merged\ndata: {data.model_dump_json()}\n\n".encode()


_EVENT_SCHEMA = {
    "type": "object",
    "description": "One server-sent event (each field as sent): `event: merged`, `id: "
    "<version>`, `data:` a MergeNotice JSON object.",
    "required": ["event", "data"],
    "properties": {
        "event": {"type": "string", "enum": ["merged"]},
        "id": {"type": "string", "pattern": "^[0-9]+$"},
        "retry": {"type": "integer", "minimum": 0},
        "data": {
            "type": "string",
            "contentMediaType": "application/json",
            "contentSchema": {"$ref": "#/components/schemas/MergeNotice"},
        },
    },
}
"""The OpenAPI description of each event (OpenAPI 3.1: a stream's ``schema`` describes
one event, as schemathesis reads it); MergeNotice is added to the components by
service.main."""


async def _stream(
    hub: EventHub, space: str, after: int, heartbeat: float, release: Any
) -> AsyncIterator[bytes]:
    try:
        yield f"retry: {_RETRY_MS}\n\n".encode()
        sent = after
        while not hub.closed:
            notice = await hub.wait(space, sent, heartbeat)
            if notice is None:
                if hub.closed:
                    return
                yield b": keep-alive\n\n"
                continue
            sent = notice.version
            yield _event(notice)
    finally:
        release()


@router.get(
    "/events",
    operation_id="stream_space_events",
    summary="Server-sent events when the merged map changes",
    response_class=StreamingResponse,
    responses={
        200: {
            "description": "text/event-stream: `event: merged`, `id: <version>`, `data:` a "
            "MergeNotice JSON object. The current version is sent first (also when "
            "Last-Event-ID names a version above the current one).",
            "content": {"text/event-stream": {"schema": _EVENT_SCHEMA}},
        },
        **ERROR_RESPONSES(401, 403, 404, 422, 429, 503),
    },
)
async def stream_space_events(
    request: Request,
    space: SpaceName,
    _auth: ReaderDep,
    runtime: RuntimeDep,
    cache: CacheDep,
    last_event_id: Annotated[
        str | None,
        Header(alias="Last-Event-ID", description="Resume: versions up to this one are skipped."),
    ] = None,
) -> StreamingResponse:
    """Stream `merged` events; a browser's `EventSource` reconnects by itself. At most
    TOPOMERGE_MAX_STREAMS_PER_CLIENT streams per client address (429 beyond)."""
    try:
        head = await asyncio.to_thread(cache.head, space)  # 404 for an unknown space
        if head.merged_version is not None and head.merged_etag is not None:
            runtime.hub.publish(MergeNotice(space, head.merged_version, head.merged_etag))
    except MergePendingError:
        pass  # the first event comes with the first merge
    after = -1
    if last_event_id is not None and last_event_id.strip().isdigit():
        after = int(last_event_id.strip()[:20])
    latest = runtime.hub.latest(space)
    if latest is not None and after > latest.version:
        after = -1  # an id from the future (another database, a reset): send the current
    client = request.client.host if request.client else ""
    counter: StreamCounter = runtime.streams
    if not counter.acquire(client):
        raise TooManyStreamsError(
            f"this client holds {counter.limit} event streams already "
            "(TOPOMERGE_MAX_STREAMS_PER_CLIENT); close one first"
        )
    return StreamingResponse(
        _stream(
            runtime.hub,
            space,
            after,
            runtime.settings.sse_heartbeat_s,
            lambda: counter.release(client),
        ),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )
