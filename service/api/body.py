"""Reading a JSON request body within the size limit (gzip allowed) and validating it."""

from __future__ import annotations

import json
import zlib
from typing import Annotated, Any

from fastapi import Depends, Request
from pydantic import ValidationError

from schemas import RobotMap
from service.api.deps import SettingsDep
from service.api.error_handlers import field_problems
from service.errors import (
    FieldProblem,
    InvalidInputError,
    PayloadTooLargeError,
    UnsupportedMediaTypeError,
)

__all__ = ["RawJsonBody", "parse_robot_map", "read_json_body"]


def _too_large(limit: int) -> PayloadTooLargeError:
    return PayloadTooLargeError(
        f"the request body is larger than {limit} bytes (TOPOMERGE_MAX_BODY_BYTES)"
    )


async def read_json_body(request: Request, settings: SettingsDep) -> bytes:
    """The request body, at most ``max_body_bytes`` as sent and after gunzipping.

    A gzip body must be exactly one gzip member: anything after the end of its stream (a
    second member, trailing bytes) is refused as soon as it arrives, not dropped.

    Raises
    ------
    UnsupportedMediaTypeError
        When Content-Type is not JSON (also when it is missing: a cross-site form or
        ``fetch`` without it is a "simple" request that browsers send without asking),
        or the encoding is not gzip/identity.
    PayloadTooLargeError
        When the body, or its decompressed form, is over the limit.
    InvalidInputError
        When the gzip stream is malformed, truncated, or followed by more bytes.
    """
    given = request.headers.get("content-type")
    media = (given or "").split(";")[0].strip().lower()
    if media != "application/json" and not media.endswith("+json"):
        what = f"not {given.split(';')[0].strip()!r}" if given else "and none was given"
        raise UnsupportedMediaTypeError(
            f"the body must be JSON (Content-Type: application/json), {what}"
        )
    encoding = request.headers.get("content-encoding", "identity").strip().lower()
    if encoding not in ("identity", "gzip"):
        raise UnsupportedMediaTypeError(
            f"Content-Encoding {encoding!r} is not supported; send gzip or nothing"
        )
    limit = settings.max_body_bytes
    chunks: list[bytes] = []
    size = 0
    received_bytes = 0
    inflater = zlib.decompressobj(wbits=31) if encoding == "gzip" else None
    async for received in request.stream():
        received_bytes += len(received)
        if received_bytes > limit:
            raise _too_large(limit)
        chunk = received
        if inflater is not None:
            if inflater.eof:
                if received:
                    raise _gzip_problem("there are bytes after the end of the gzip stream")
                continue
            try:
                chunk = inflater.decompress(received, limit + 1 - size)
            except zlib.error as exc:
                raise _gzip_problem(f"the gzip body is malformed ({exc})") from None
            if inflater.unconsumed_tail:
                raise _too_large(limit)
            if inflater.eof and inflater.unused_data:
                raise _gzip_problem(
                    "there are bytes after the end of the gzip stream (a second member or "
                    "trailing data); send one gzip member"
                )
        size += len(chunk)
        if size > limit:
            raise _too_large(limit)
        chunks.append(chunk)
    if inflater is not None and not inflater.eof:
        raise _gzip_problem("the gzip body is truncated")
    return b"".join(chunks)


def _gzip_problem(message: str) -> InvalidInputError:
    return InvalidInputError(message, fields=(FieldProblem("body", message, "gzip"),))


RawJsonBody = Annotated[bytes, Depends(read_json_body)]
"""The raw JSON body of a request."""


def parse_robot_map(body: bytes) -> RobotMap:
    """Validate a posted map.

    Raises
    ------
    InvalidInputError
        Naming each bad field as ``body.<path>`` (``body`` for JSON syntax errors and for
        whole-map rules, whose message names the field).
    """
    if not body.strip():
        raise InvalidInputError(
            "the body is empty; post a RobotMap as JSON",
        )
    try:
        robot_map = RobotMap.model_validate_json(body)
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        problems = field_problems(errors, prefix="body")
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise InvalidInputError(
            f"{problems[0].field}: {problems[0].message}{more}", fields=problems
        ) from None
    # A valid map is shallow, so parsing it again is safe; a repeated key would
    # otherwise be dropped silently (the last one wins).
    where = _repeated_key(body)
    if where is not None:
        message = f"{where}: the key appears more than once in its JSON object"
        raise InvalidInputError(message, fields=(FieldProblem(where, message, "duplicate_key"),))
    return robot_map


class _Pairs(list[tuple[str, Any]]):
    """A JSON object as its key-value pairs, in order (repeats kept)."""


def _repeated_key(body: bytes) -> str | None:
    """'body.<path>' of the first key repeated within one JSON object, or None."""
    tree = json.loads(body, object_pairs_hook=_Pairs)
    stack: list[tuple[str, Any]] = [("body", tree)]
    while stack:
        path, value = stack.pop()
        if isinstance(value, _Pairs):
            seen: set[str] = set()
            for key, item in value:
                if key in seen:
                    return f"{path}.{key}"
                seen.add(key)
                stack.append((f"{path}.{key}", item))
        elif isinstance(value, list):
            stack.extend((f"{path}[{i}]", item) for i, item in enumerate(value))
    return None
