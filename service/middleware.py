"""ASGI middleware: request id, access log, latency metric, body limit, last-resort 500,
and the loopback guard of an open API."""

from __future__ import annotations

import json
import logging
import re
import time
import uuid
from typing import TYPE_CHECKING, Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.logs import request_id_var
from service.settings import is_loopback

if TYPE_CHECKING:
    from service.runtime import Runtime

__all__ = ["LoopbackGuardMiddleware", "RequestContextMiddleware", "error_body", "loopback_host"]

_log = logging.getLogger("service.access")
_errors = logging.getLogger("service.errors")
_VALID_REQUEST_ID = re.compile(r"^[A-Za-z0-9._:-]{1,64}$")


def error_body(code: str, message: str, request_id: str | None, **extra: Any) -> bytes:
    """The JSON of an :class:`schemas.api.ErrorResponse`."""
    body: dict[str, Any] = {
        "error": code,
        "message": message,
        "fields": [],
        "request_id": request_id,
    }
    body.update(extra)
    return json.dumps(body).encode("utf-8")


class RequestContextMiddleware:
    """Gives every HTTP request an id, logs and measures it, and guards its edges.

    - ``X-Request-ID``: taken from the request when it is a short token, else a new
      UUID; returned on the response and attached to every log line of the request.
    - ``Content-Length`` above ``max_body_bytes`` is refused with 413 before the body
      is read (the routes also count the bytes of bodies without a length).
    - An exception no handler caught becomes a JSON 500 without a stack trace; the
      trace goes to the log.
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        runtime: Runtime | None = getattr(scope["app"].state, "runtime", None)
        headers = dict(scope.get("headers") or [])
        given = headers.get(b"x-request-id", b"").decode("latin-1")
        request_id = given if _VALID_REQUEST_ID.match(given) else uuid.uuid4().hex
        token = request_id_var.set(request_id)
        started = time.perf_counter()
        status = 500
        response_started = False

        async def send_with_id(message: Message) -> None:
            nonlocal status, response_started
            if message["type"] == "http.response.start":
                status = message["status"]
                response_started = True
                message["headers"] = [
                    *message.get("headers", []),
                    (b"x-request-id", request_id.encode("latin-1")),
                ]
            await send(message)

        try:
            limit = runtime.settings.max_body_bytes if runtime is not None else None
            length = headers.get(b"content-length")
            if (
                limit is not None
                and length is not None
                and length.isdigit()
                and int(length) > limit
            ):
                status = 413
                await self._reply(
                    send_with_id,
                    413,
                    error_body(
                        "payload_too_large",
                        f"the request body has {int(length)} bytes; the limit is {limit} "
                        "(TOPOMERGE_MAX_BODY_BYTES)",
                        request_id,
                    ),
                )
                return
            await self.app(scope, receive, send_with_id)
        except Exception:
            _errors.exception("unhandled error in %s %s", scope["method"], scope["path"])
            if not response_started:
                await self._reply(
                    send_with_id,
                    500,
                    error_body(
                        "internal_error",
                        "the service failed to answer; the error is logged under this request id",
                        request_id,
                    ),
                )
            status = 500
        finally:
            elapsed = time.perf_counter() - started
            route = scope.get("route")
            template = getattr(route, "path", None) or "unmatched"
            if runtime is not None:
                runtime.metrics.requests.labels(scope["method"], template, str(status)).observe(
                    elapsed
                )
            _log.info(
                "%s %s %d %.1f ms",
                scope["method"],
                scope["path"],
                status,
                elapsed * 1000.0,
                extra={
                    "method": scope["method"],
                    "path": scope["path"],
                    "route": template,
                    "status": status,
                    "duration_ms": round(elapsed * 1000.0, 2),
                },
            )
            request_id_var.reset(token)

    @staticmethod
    async def _reply(send: Send, status: int, body: bytes) -> None:
        await send(
            {
                "type": "http.response.start",
                "status": status,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})


def loopback_host(host: str) -> bool:
    """True when a ``Host`` header value names the local machine: ``localhost``, an
    address in 127.0.0.0/8 or ``[::1]``, with or without a port."""
    value = host.strip().lower()
    if value.startswith("["):  # [::1]:8000
        end = value.find("]")
        return end > 0 and is_loopback(value[1:end])
    name = value.rsplit(":", 1)[0] if value.count(":") == 1 else value
    return is_loopback(name.rstrip("."))


class LoopbackGuardMiddleware:
    """While no token is configured (an open API), serve only loopback clients whose
    ``Host`` header names the local machine; 403 otherwise.

    The client check keeps an open API off the network however the app is started (the
    CLI refuses to bind elsewhere, ``uvicorn --factory`` does not); the Host check stops
    DNS rebinding, where a web page the user visits points its own host name at
    127.0.0.1 and then reads and deletes through the user's browser.
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        runtime: Runtime | None = getattr(scope["app"].state, "runtime", None)
        if runtime is None or runtime.tokens.enabled:
            await self.app(scope, receive, send)
            return
        problem = self._problem(scope)
        if problem is None:
            await self.app(scope, receive, send)
            return
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008})
            return
        body = error_body("forbidden", problem, request_id_var.get())
        await send(
            {
                "type": "http.response.start",
                "status": 403,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})

    @staticmethod
    def _problem(scope: Scope) -> str | None:
        client = scope.get("client")
        if client and not is_loopback(str(client[0])):
            return (
                "this service has no tokens configured, so it serves only this machine "
                f"(loopback); {client[0]} is not. Set TOPOMERGE_ADMIN_TOKENS to serve others"
            )
        for name, value in scope.get("headers") or []:
            if name == b"host":
                host = value.decode("latin-1")
                if not loopback_host(host):
                    return (
                        f"Host {host[:100]!r} is not this machine: an open API (no tokens) "
                        "answers only to localhost, 127.0.0.1 or [::1]"
                    )
        return None
