"""Every error becomes an :class:`schemas.api.ErrorResponse` JSON body, never a trace."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from schemas.api import ErrorField, ErrorResponse
from service.errors import FieldProblem, ServiceError
from service.logs import request_id_var

__all__ = ["ERROR_RESPONSES", "field_problems", "install_error_handlers"]

_HTTP_CODES = {
    400: "bad_request",
    401: "unauthorized",
    403: "forbidden",
    404: "not_found",
    405: "method_not_allowed",
    406: "not_acceptable",
    409: "conflict",
    413: "payload_too_large",
    415: "unsupported_media_type",
    422: "validation_error",
    429: "too_many_requests",
}


def _error(status: int, code: str, message: str, fields: Sequence[FieldProblem] = ()) -> Any:
    body = ErrorResponse(
        error=code,
        message=message,
        fields=[ErrorField(field=f.field, message=f.message, type=f.type) for f in fields],
        request_id=request_id_var.get(),
    )
    headers = {"WWW-Authenticate": "Bearer"} if status == 401 else None
    return JSONResponse(body.model_dump(), status_code=status, headers=headers)


def _location(loc: Sequence[int | str], prefix: str | None = None) -> str:
    parts: list[str] = [prefix] if prefix else []
    text = ""
    for item in [*parts, *loc]:
        if isinstance(item, int):
            text += f"[{item}]"
        else:
            text += f".{item}" if text else str(item)
    return text or (prefix or "body")


def field_problems(
    errors: Sequence[Any], prefix: str | None = None, limit: int = 20
) -> tuple[FieldProblem, ...]:
    """Turn pydantic error dicts into field problems ('body.nodes[3].x: ...').

    Parameters
    ----------
    errors : sequence of dict
        ``ValidationError.errors()`` or ``RequestValidationError.errors()``.
    prefix : str, optional
        Put in front of each location (e.g. 'body').
    limit : int
        At most this many problems (a broken map can have thousands).
    """
    problems: dict[FieldProblem, None] = {}  # ordered, without repeats (a path parameter
    for err in errors:  # checked by a dependency and by the route is reported once)
        loc = tuple(err.get("loc", ()))
        message = str(err.get("msg", "invalid"))
        problems[FieldProblem(_location(loc, prefix), message, str(err.get("type", "")))] = None
        if len(problems) >= limit:
            break
    return tuple(problems)


def _summary(problems: Sequence[FieldProblem], total: int) -> str:
    first = problems[0]
    more = f" (and {total - 1} more)" if total > 1 else ""
    return f"{first.field}: {first.message}{more}"


async def _service_error(_request: Request, exc: Exception) -> Any:
    assert isinstance(exc, ServiceError)
    response = _error(exc.status_code, exc.code, exc.message, exc.fields)
    if exc.retry_after is not None:
        response.headers["Retry-After"] = str(exc.retry_after)
    return response


async def _request_validation_error(_request: Request, exc: Exception) -> Any:
    assert isinstance(exc, RequestValidationError)
    problems = field_problems(exc.errors())
    if not problems:
        return _error(422, "validation_error", "the request is invalid")
    return _error(422, "validation_error", _summary(problems, len(problems)), problems)


async def _pydantic_error(_request: Request, exc: Exception) -> Any:
    assert isinstance(exc, ValidationError)
    errors = exc.errors(include_url=False)
    problems = field_problems(errors, prefix="body")
    return _error(422, "validation_error", _summary(problems, len(errors)), problems)


async def _http_error(_request: Request, exc: Exception) -> Any:
    assert isinstance(exc, StarletteHTTPException)
    code = _HTTP_CODES.get(exc.status_code, "error")
    message = exc.detail if isinstance(exc.detail, str) else "request refused"
    if exc.status_code == 404 and message == "Not Found":
        message = "no such path; the API is under /v1 (see /docs)"
    response = _error(exc.status_code, code, message)
    if exc.headers:
        response.headers.update(exc.headers)
    return response


def install_error_handlers(app: FastAPI) -> None:
    """Register the handlers on an app."""
    app.add_exception_handler(ServiceError, _service_error)
    app.add_exception_handler(RequestValidationError, _request_validation_error)
    app.add_exception_handler(ValidationError, _pydantic_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)


def _responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    descriptions = {
        401: "No bearer token, or an unknown one (when tokens are configured).",
        403: "The token may not do this.",
        404: "Unknown space or robot, or no merged map yet (error 'merge_pending').",
        409: "Conflicts with what is stored.",
        413: "The body is larger than TOPOMERGE_MAX_BODY_BYTES.",
        415: "The body is not JSON.",
        422: "Invalid input; 'fields' names each field and its problem.",
        429: "Too many event streams from this client (TOPOMERGE_MAX_STREAMS_PER_CLIENT).",
        503: "The database is unavailable, or its writer lock stayed busy (error 'busy', "
        "with Retry-After).",
    }
    return {s: {"model": ErrorResponse, "description": descriptions[s]} for s in statuses}


ERROR_RESPONSES = _responses
"""``ERROR_RESPONSES(401, 404, ...)``: the OpenAPI ``responses`` entries of those errors."""
