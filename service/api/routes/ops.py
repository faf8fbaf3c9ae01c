"""Operations: liveness, readiness and Prometheus metrics (outside /v1)."""

from __future__ import annotations

from fastapi import APIRouter, Response
from fastapi.responses import JSONResponse

from schemas.api import LiveStatus, ReadyStatus
from service.api.deps import RuntimeDep, ServiceReaderDep
from service.api.error_handlers import ERROR_RESPONSES
from service.metrics import CONTENT_TYPE_LATEST

__all__ = ["router"]

router = APIRouter(tags=["operations"])


@router.get("/livez", operation_id="livez", summary="Liveness", response_model=LiveStatus)
def livez() -> LiveStatus:
    """200 while the process serves requests."""
    return LiveStatus()


@router.get(
    "/readyz",
    operation_id="readyz",
    summary="Readiness",
    response_model=ReadyStatus,
    responses={503: {"model": ReadyStatus, "description": "Not ready; the fields say why."}},
)
def readyz(runtime: RuntimeDep) -> JSONResponse:
    """200 when the database answers with the expected schema (posts are durable and reads
    served) and no merge is stuck; ``merge_worker`` says whether merges run yet ('starting'
    while the worker process imports the engine: posts are accepted and merged once it is
    up). 503 too when writes failed in the last minute (the database names the problem) or
    a merge has run for longer than 1.5 times its budget plus 1 s ('stuck: ...')."""
    database, version = "ok", None
    try:
        version = runtime.store.schema_version()
        if version != runtime.schema_version:
            database = f"schema version {version}, expected {runtime.schema_version}"
    except Exception as exc:
        database = f"unreachable: {type(exc).__name__}"
    failures = runtime.store.recent_write_failures(60.0)
    if database == "ok" and failures:
        database = f"{len(failures)} writes failed in the last 60 s (last: {failures[-1]})"
    pool = runtime.pool
    worker = "ok" if pool.ready and pool.problem is None else (pool.problem or "starting")
    if not runtime.settings.merge_in_api:
        worker = "external (topomerge worker processes merge)"
    limit = 1.5 * runtime.settings.merge_timeout_s + 1.0
    stuck = pool.stuck() + runtime.scheduler.stuck(limit)
    if stuck:
        space, seconds = max(stuck, key=lambda item: item[1])
        worker = f"stuck: the merge of space {space!r} has run for {seconds:.0f} s"
    ready = database == "ok" and not stuck
    body = ReadyStatus(
        status="ready" if ready else "unavailable",
        database=database,
        schema_version=version,
        merge_worker=worker,
    )
    return JSONResponse(body.model_dump(), status_code=200 if ready else 503)


@router.get(
    "/metrics",
    operation_id="metrics",
    summary="Prometheus metrics",
    response_class=Response,
    responses={
        200: {
            "description": "Prometheus text format: request latency, posts, merges, merge "
            "time, robots per space, merged version per space.",
            "content": {CONTENT_TYPE_LATEST: {"schema": {"type": "string"}}},
        },
        **ERROR_RESPONSES(401, 403),
    },
)
def metrics(_auth: ServiceReaderDep, runtime: RuntimeDep) -> Response:
    """This process's metrics (each process of a deployment is its own target)."""
    return Response(runtime.metrics.render(), media_type=CONTENT_TYPE_LATEST)
