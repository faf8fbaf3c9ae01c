"""Wakes server-sent-event streams when a space's merged version changes."""

from __future__ import annotations

import asyncio
import threading
from collections import Counter
from dataclasses import dataclass

__all__ = ["EventHub", "MergeNotice", "StreamCounter"]


@dataclass(frozen=True)
class MergeNotice:
    """A space's merged map reached a new version."""

    space: str
    version: int
    etag: str


class EventHub:
    """The latest notice per space, and an asyncio event that fires when it changes.

    Everything but :meth:`publish_threadsafe` runs on the event loop.
    """

    def __init__(self) -> None:
        self._loop: asyncio.AbstractEventLoop | None = None
        self._latest: dict[str, MergeNotice] = {}
        self._changed: dict[str, asyncio.Event] = {}
        self.closed = False

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        """Attach to the loop that serves the streams."""
        self._loop = loop

    def publish(self, notice: MergeNotice) -> None:
        """Record a notice if it is newer than the last one, and wake the space's streams."""
        current = self._latest.get(notice.space)
        if current is not None and current.version >= notice.version:
            return
        self._latest[notice.space] = notice
        event = self._changed.pop(notice.space, None)
        if event is not None:
            event.set()

    def publish_threadsafe(self, notice: MergeNotice) -> None:
        """:meth:`publish` from any thread."""
        if self._loop is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self.publish, notice)

    def latest(self, space: str) -> MergeNotice | None:
        """The newest notice of a space, if any."""
        return self._latest.get(space)

    async def wait(self, space: str, after: int, timeout: float) -> MergeNotice | None:
        """The first notice newer than ``after``, or None on timeout or close."""
        notice = self._latest.get(space)
        if notice is not None and notice.version > after:
            return notice
        if self.closed:
            return None
        event = self._changed.setdefault(space, asyncio.Event())
        try:
            await asyncio.wait_for(event.wait(), timeout)
        except TimeoutError:
            return None
        notice = self._latest.get(space)
        return notice if notice is not None and notice.version > after else None

    def close(self) -> None:
        """End every stream (service shutdown)."""
        self.closed = True
        for event in self._changed.values():
            event.set()
        self._changed.clear()


class StreamCounter:
    """Open event streams per client address, at most ``limit`` each."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self._open: Counter[str] = Counter()
        self._lock = threading.Lock()

    def acquire(self, client: str) -> bool:
        """Count one more stream of ``client``; False (and nothing counted) at the limit."""
        with self._lock:
            if self._open[client] >= self.limit:
                return False
            self._open[client] += 1
            return True

    def release(self, client: str) -> None:
        """One stream of ``client`` ended."""
        with self._lock:
            self._open[client] -= 1
            if self._open[client] <= 0:
                del self._open[client]

    def open(self, client: str) -> int:
        """Streams ``client`` holds open."""
        with self._lock:
            return self._open[client]
