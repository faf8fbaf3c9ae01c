"""Dependencies of the routes, as ``Annotated`` aliases.

They are ``async def`` because they do no I/O: FastAPI runs a plain ``def`` dependency in
the thread pool, a thread hop per dependency per request.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Header, Path, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from schemas.common import SLUG_PATTERN
from service.runtime import Runtime
from service.security import Principal
from service.settings import Settings
from service.snapshots import SnapshotCache
from service.storage import Store

__all__ = [
    "AdminDep",
    "CacheDep",
    "IfNoneMatch",
    "PrincipalDep",
    "ReaderDep",
    "RobotId",
    "RuntimeDep",
    "ServiceReaderDep",
    "SettingsDep",
    "SpaceName",
    "StoreDep",
    "WriterDep",
    "get_app_settings",
    "get_runtime",
]

_SLUG = SLUG_PATTERN

SpaceName = Annotated[
    str,
    Path(
        min_length=1,
        max_length=64,
        pattern=_SLUG,
        description="The space (building): lower-case letters, digits, '-' and '_'.",
        examples=["lab"],
    ),
]
RobotId = Annotated[
    str,
    Path(
        min_length=1,
        max_length=64,
        pattern=_SLUG,
        description="The robot's id in its space.",
        examples=["r1"],
    ),
]
IfNoneMatch = Annotated[
    str | None,
    Header(
        alias="If-None-Match",
        description="ETag(s) the client holds; 304 when the current one is among them.",
    ),
]


async def get_runtime(request: Request) -> Runtime:
    """The running service's state (built by the app's lifespan)."""
    runtime: Runtime = request.app.state.runtime
    return runtime


RuntimeDep = Annotated[Runtime, Depends(get_runtime)]


async def get_app_settings(runtime: RuntimeDep) -> Settings:
    """The settings the app started with: :func:`service.settings.get_settings` (or a
    test's override of it, or those given to ``create_app``), resolved at start-up."""
    return runtime.settings


SettingsDep = Annotated[Settings, Depends(get_app_settings)]


async def _store(runtime: RuntimeDep) -> Store:
    return runtime.store


async def _cache(runtime: RuntimeDep) -> SnapshotCache:
    return runtime.cache


StoreDep = Annotated[Store, Depends(_store)]
CacheDep = Annotated[SnapshotCache, Depends(_cache)]

_bearer = HTTPBearer(
    auto_error=False,
    description="A robot, reader or admin token from the service's settings.",
)


async def get_principal(
    runtime: RuntimeDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> Principal | None:
    """Who the bearer token belongs to (None without a token); 401 for an unknown one."""
    return runtime.tokens.identify(credentials.credentials if credentials else None)


PrincipalDep = Annotated[Principal | None, Depends(get_principal)]


async def _require_writer(
    space: SpaceName, robot_id: RobotId, runtime: RuntimeDep, principal: PrincipalDep
) -> None:
    runtime.tokens.authorize_write(principal, space, robot_id)


async def _require_reader(space: SpaceName, runtime: RuntimeDep, principal: PrincipalDep) -> None:
    runtime.tokens.authorize_read(principal, space)


async def _require_service_reader(runtime: RuntimeDep, principal: PrincipalDep) -> None:
    runtime.tokens.authorize_read(principal, None)


async def _require_admin(runtime: RuntimeDep, principal: PrincipalDep) -> None:
    runtime.tokens.authorize_admin(principal)


WriterDep = Annotated[None, Depends(_require_writer)]
"""May the caller write this robot's map (its own robot token, or an admin)?"""
ReaderDep = Annotated[None, Depends(_require_reader)]
"""May the caller read this space (always, unless TOPOMERGE_REQUIRE_READ_TOKEN)?"""
ServiceReaderDep = Annotated[None, Depends(_require_service_reader)]
"""May the caller read service-wide data (the list of spaces, metrics)?"""
AdminDep = Annotated[None, Depends(_require_admin)]
"""Is the caller an admin?"""
