"""The application factory: ``create_app()`` builds the FastAPI app; nothing at import."""

from __future__ import annotations

import importlib.metadata
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from schemas.api import MergedMapChanged
from service.api.error_handlers import install_error_handlers
from service.api.router import include_resource_routers
from service.api.routes import ops, viewer
from service.logs import configure_logging
from service.middleware import LoopbackGuardMiddleware, RequestContextMiddleware
from service.runtime import Runtime
from service.settings import Settings, get_settings

__all__ = ["create_app", "resolve_settings", "serve_app"]

_DESCRIPTION = """Robots post their maps; the service anchors them in one frame, fuses the
graphs, overlays the grids and serves the merged map.

Errors are JSON (`ErrorResponse`): `error` code, `message`, and for invalid input each
field with its problem. Size limits are those of the wire types (schemas/common.py):
5,000 nodes, 20,000 links, 8 exits per node, grids up to 8,192 cells a side and
16,777,216 cells, 100,000 trajectory poses, 128 robots per space; bodies up to
TOPOMERGE_MAX_BODY_BYTES (64 MiB by default, as sent and after gunzipping; one gzip member,
nothing after it; a repeated JSON key is refused). Every number is bounded too (field
descriptions): coordinates and frame offsets |v| <= 1e5 m, counts <= 1e9, covariance
entries <= 1e10 m^2, link lengths <= 1e6 m, angles |a| <= 1e4 rad before wrapping, times
<= 1e10 s, grid resolution 0.001..10 m. Without tokens the API answers only loopback
clients with a loopback Host header.
"""


def _version() -> str:
    try:
        return importlib.metadata.version("topomerge")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - source tree only
        return "0+unknown"


def resolve_settings(app: FastAPI) -> Settings:
    """The settings the app starts with: those given to :func:`create_app`, else
    ``get_settings`` (or a test's override of it), read once at start-up."""
    explicit: Settings | None = getattr(app.state, "explicit_settings", None)
    if explicit is not None:
        return explicit
    provider: Any = app.dependency_overrides.get(get_settings, get_settings)
    settings: Settings = provider()
    return settings


@asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    runtime = Runtime(resolve_settings(app))
    await runtime.start()
    app.state.runtime = runtime
    try:
        yield
    finally:
        await runtime.stop()
        del app.state.runtime


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the service.

    Parameters
    ----------
    settings : Settings, optional
        Used instead of :func:`service.settings.get_settings` (the environment). Tests
        may instead override ``get_settings`` on the built app; either way the settings
        are resolved once when the app starts, and the routes see those (through
        ``service.api.deps.SettingsDep``). No dependency override is installed here:
        FastAPI re-analyses every dependency on every request while any override is set.

    Returns
    -------
    FastAPI
        Storage, merge workers and the watcher start with the app's lifespan.
    """
    app = FastAPI(
        title="topomerge",
        version=_version(),
        description=_DESCRIPTION,
        lifespan=_lifespan,
        docs_url="/docs",
        redoc_url=None,
        openapi_url="/openapi.json",
    )
    app.state.explicit_settings = settings
    install_error_handlers(app)
    app.add_middleware(LoopbackGuardMiddleware)  # inside: its 403s get a request id and a log line
    app.add_middleware(RequestContextMiddleware)
    include_resource_routers(app)
    app.include_router(ops.router)
    app.include_router(viewer.router)
    app.mount("/static", StaticFiles(directory=viewer.STATIC_DIR), name="static")
    _describe_event_payloads(app)
    return app


def _describe_event_payloads(app: FastAPI) -> None:
    """Add MergeNotice, the data of each server-sent event, to the OpenAPI components (no
    route returns it as JSON, so FastAPI would leave it out)."""
    build = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        schema = build()
        notice = MergedMapChanged.model_json_schema(ref_template="#/components/schemas/{model}")
        notice["title"] = "MergeNotice"
        notice["description"] = "The data of a `merged` server-sent event."
        schema.setdefault("components", {}).setdefault("schemas", {})["MergeNotice"] = notice
        return schema

    app.openapi = openapi  # type: ignore[method-assign]


def serve_app() -> FastAPI:
    """Factory for ``uvicorn --factory service.main:serve_app``: settings from the
    environment, and logging set up from them."""
    settings = get_settings()
    configure_logging(settings.log_format, settings.log_level)
    return create_app(settings)
