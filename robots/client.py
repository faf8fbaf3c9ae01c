"""Posts a robot's map snapshots to the service; the only module of robots that talks HTTP."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import httpx

from robots.errors import RobotsError
from schemas import RobotMap

__all__ = [
    "ClientError",
    "MapClient",
    "PostResult",
    "ServiceRefusedError",
    "ServiceUnavailableError",
    "SnapshotPoster",
]


class ClientError(RobotsError):
    """Base of the client's errors."""


class ServiceRefusedError(ClientError):
    """The service answered 4xx: the request is wrong and retrying will not help.

    Attributes
    ----------
    status_code : int
    body : dict
        The decoded error body (``error``, ``message``, ``fields``) when it was JSON.
    """

    def __init__(self, message: str, status_code: int, body: dict[str, Any]) -> None:
        super().__init__(message)
        self.status_code = status_code
        self.body = body


class ServiceUnavailableError(ClientError):
    """The service could not be reached, or answered 5xx, on every attempt."""


@dataclass(frozen=True)
class PostResult:
    """What the service said to one posted snapshot.

    Attributes
    ----------
    status_code : int
    body : dict
        The decoded JSON answer (``MapAccepted``: space, robot_id, seq, merged_version, ...).
    attempts : int
        How many requests it took (1 = no retry).
    """

    status_code: int
    body: dict[str, Any]
    attempts: int


def _describe_error(response: httpx.Response) -> tuple[str, dict[str, Any]]:
    """``"<status> <code>: <message> (<field>: <problem>; ...)"`` from an error answer."""
    try:
        body = response.json()
    except ValueError:
        body = {}
    if not isinstance(body, dict):
        body = {"detail": body}
    message = str(body.get("message") or body.get("detail") or response.text[:300] or "")
    fields = body.get("fields") or []
    if isinstance(fields, list) and fields:
        parts = [f"{f.get('field')}: {f.get('message')}" for f in fields[:5] if isinstance(f, dict)]
        message = f"{message} ({'; '.join(parts)})" if parts else message
    code = body.get("error")
    prefix = f"{response.status_code} {code}" if code else f"{response.status_code}"
    return f"{prefix}: {message}".rstrip(": "), body


class MapClient:
    """Posts full :class:`schemas.RobotMap` snapshots to one space of a topomerge service.

    ``POST {server}/v1/spaces/{space}/robots/{robot_id}/maps`` with the map as the JSON
    body and, if a token is given, ``Authorization: Bearer <token>``. Connection errors,
    timeouts and 5xx answers are retried with exponential back-off (``backoff`` seconds,
    doubling, at most ``max_backoff``) up to ``retries`` more times; 4xx answers raise
    :class:`ServiceRefusedError` at once with the service's message. Because every post is a
    full snapshot, a snapshot that finally fails loses nothing: the next one carries it all.

    Parameters
    ----------
    server : str
        Base URL, e.g. ``http://localhost:8000``.
    space : str
        Space name.
    token : str, optional
        Bearer token.
    timeout : float
        Seconds per request.
    retries : int
        Extra attempts after the first.
    backoff, max_backoff : float
        First and largest wait between attempts, seconds.
    transport : httpx.BaseTransport, optional
        For tests (``httpx.MockTransport``).
    sleep : callable, optional
        Waits between attempts (``time.sleep``; tests pass a recorder).
    """

    def __init__(
        self,
        server: str,
        space: str = "default",
        *,
        token: str | None = None,
        timeout: float = 10.0,
        retries: int = 5,
        backoff: float = 0.5,
        max_backoff: float = 8.0,
        transport: httpx.BaseTransport | None = None,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not server.startswith(("http://", "https://")):
            raise ClientError(f"server must be an http:// or https:// URL, got {server!r}")
        if retries < 0 or backoff < 0 or max_backoff < 0:
            raise ClientError("retries, backoff and max_backoff must not be negative")
        headers = {"Accept": "application/json"}
        if token:
            headers["Authorization"] = f"Bearer {token}"
        self.space = space
        self.retries = retries
        self.backoff = backoff
        self.max_backoff = max_backoff
        self._sleep = sleep
        self._http = httpx.Client(
            base_url=server.rstrip("/"), headers=headers, timeout=timeout, transport=transport
        )

    def close(self) -> None:
        """Close the connection pool."""
        self._http.close()

    def __enter__(self) -> MapClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def url_for(self, robot_id: str) -> str:
        """Path the maps of ``robot_id`` are posted to."""
        return f"/v1/spaces/{self.space}/robots/{robot_id}/maps"

    def _send(
        self, method: str, url: str, what: str, content: bytes | None = None
    ) -> tuple[httpx.Response, int]:
        """One request with retries on transport errors and 5xx; 4xx raises at once."""
        headers = {"Content-Type": "application/json"} if content is not None else None
        delay = self.backoff
        last = ""
        for attempt in range(1, self.retries + 2):
            try:
                response = self._http.request(method, url, content=content, headers=headers)
            except httpx.TransportError as exc:
                last = f"{type(exc).__name__}: {exc}"
            else:
                if response.status_code < 400:
                    return response, attempt
                if response.status_code < 500:
                    message, err = _describe_error(response)
                    raise ServiceRefusedError(
                        f"the service refused {what}: {message}", response.status_code, err
                    )
                last = _describe_error(response)[0]
            if attempt <= self.retries:
                self._sleep(min(delay, self.max_backoff))
                delay *= 2.0
        raise ServiceUnavailableError(
            f"could not {method.lower()} {what} at {self._http.base_url}{url} after "
            f"{self.retries + 1} attempts: {last}"
        )

    def post_map(self, robot_map: RobotMap) -> PostResult:
        """Post one snapshot, retrying transient failures.

        Returns
        -------
        PostResult

        Raises
        ------
        ServiceRefusedError
            On a 4xx answer (no retry).
        ServiceUnavailableError
            When every attempt failed to connect, timed out or got a 5xx answer.
        """
        body = robot_map.model_dump_json().encode("utf-8")
        response, attempts = self._send(
            "POST",
            self.url_for(robot_map.robot_id),
            f"map seq {robot_map.seq} of {robot_map.robot_id!r}",
            content=body,
        )
        try:
            decoded = response.json()
        except ValueError:
            decoded = {}
        return PostResult(
            response.status_code,
            decoded if isinstance(decoded, dict) else {"body": decoded},
            attempts,
        )

    def stored_seqs(self) -> dict[str, int]:
        """The last stored seq of each robot of the space (empty if the space is new).

        ``GET {server}/v1/spaces/{space}/robots``, with the same retries as a post.

        Returns
        -------
        dict of str to int
            Robot id to its stored seq.

        Raises
        ------
        ServiceRefusedError
            On a 4xx answer other than 404 (e.g. a token that may not read).
        ServiceUnavailableError
            When every attempt failed.
        """
        try:
            response, _ = self._send(
                "GET", f"/v1/spaces/{self.space}/robots", f"the robots of space {self.space!r}"
            )
        except ServiceRefusedError as exc:
            if exc.status_code == 404:  # the space does not exist yet: no robot has a seq
                return {}
            raise
        try:
            rows = response.json().get("data", [])
            return {str(row["robot_id"]): int(row["seq"]) for row in rows}
        except (ValueError, AttributeError, KeyError, TypeError) as exc:
            raise ClientError(
                f"the service's robot list of space {self.space!r} is malformed: {exc}"
            ) from exc

    def stored_seq(self, robot_id: str) -> int | None:
        """The last seq the service stored for ``robot_id``; None if it has none."""
        return self.stored_seqs().get(robot_id)


class SnapshotPoster:
    """Posts a snapshot every ``period`` simulated seconds, with increasing ``seq``.

    Parameters
    ----------
    client : MapClient
    make_snapshot : callable
        ``make_snapshot(seq, stamp) -> RobotMap``, e.g. ``RobotMapper.snapshot``.
    period : float
        Simulated seconds between posts.
    on_error : callable, optional
        Called with the :class:`ServiceUnavailableError` of a snapshot that could not be
        posted; the poster goes on (the next snapshot carries everything). When omitted
        the error propagates.
    """

    def __init__(
        self,
        client: MapClient,
        make_snapshot: Callable[[int, float], RobotMap],
        period: float = 5.0,
        *,
        on_error: Callable[[ServiceUnavailableError], None] | None = None,
    ) -> None:
        if period <= 0:
            raise ClientError(f"period must be positive, got {period}")
        self.client = client
        self.make_snapshot = make_snapshot
        self.period = period
        self.on_error = on_error
        self.seq = 0
        self.posted = 0
        self.failed = 0
        self.last_result: PostResult | None = None
        self._next_t: float | None = None

    def maybe_post(self, t: float) -> PostResult | None:
        """Post if ``period`` has passed since the last post (or this is the first call)."""
        if self._next_t is not None and t < self._next_t:
            return None
        self._next_t = t + self.period
        return self.post_now(t)

    def post_now(self, t: float) -> PostResult | None:
        """Post a snapshot stamped ``t`` now; None if it failed and ``on_error`` took it."""
        snapshot = self.make_snapshot(self.seq, t)
        self.seq += 1
        try:
            result = self.client.post_map(snapshot)
        except ServiceUnavailableError as exc:
            self.failed += 1
            if self.on_error is None:
                raise
            self.on_error(exc)
            return None
        self.posted += 1
        self.last_result = result
        return result
