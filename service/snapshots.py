"""The merged versions this process serves: the latest per space, parsed and rendered once."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, TypeVar, cast

from cachetools import LRUCache

from schemas import MergedMap, OccupancyGrid, Pose2D
from service.errors import MergePendingError, NotFoundError
from service.merge_job import decompress
from service.storage import MergedRow, SpaceRow, Store

__all__ = ["MergedSnapshot", "SnapshotCache"]

_T = TypeVar("_T")

_READ_THREAD = "topomerge-read"
"""Name prefix of the threads that compute derived representations."""
_OBJECT_BYTES_PER_CELL = 48
"""Estimated bytes per grid cell of a memoised object (a segmentation, a planner)."""


@dataclass
class _Once:
    """One memoised object and the lock its first computation holds."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    done: bool = False
    value: Any = None


@dataclass
class MergedSnapshot:
    """One merged version, as loaded from the database; derived forms are memoised.

    Attributes
    ----------
    space, version, etag, stamp
        Which version it is (stamp: Unix s of the merge).
    merged_json : bytes
        The MergedMap JSON exactly as stored, so every process serves the same bytes.
    """

    space: str
    version: int
    etag: str
    stamp: float
    merged_json: bytes
    _grid_blob: bytes | None
    _poses_blob: bytes
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    _merged: MergedMap | None = field(default=None, repr=False)
    _grid: OccupancyGrid | None = field(default=None, repr=False)
    _derived: dict[str, bytes] = field(default_factory=dict, repr=False)
    _objects: dict[str, _Once] = field(default_factory=dict, repr=False)
    _futures: dict[str, Future[bytes]] = field(default_factory=dict, repr=False)

    def nbytes(self) -> int:
        """Estimated memory held, bytes: the stored blobs, the derived representations,
        the parsed grid and the memoised objects."""
        with self._lock:
            total = len(self.merged_json) + len(self._grid_blob or b"") + len(self._poses_blob)
            total += sum(len(v) for v in self._derived.values())
            total += 4 * len(self.merged_json) if self._merged is not None else 0
            cells = self._grid.width * self._grid.height if self._grid is not None else 0
            total += 3 * cells + _OBJECT_BYTES_PER_CELL * cells * len(self._objects)
            return total

    @classmethod
    def from_row(cls, row: MergedRow) -> MergedSnapshot:
        """Build from a stored row (decompresses the merged JSON only)."""
        return cls(
            row.space,
            row.version,
            row.etag,
            row.stamp,
            decompress(row.merged),
            row.grid,
            row.poses,
        )

    @property
    def has_grid(self) -> bool:
        """True when the merge produced a grid."""
        return self._grid_blob is not None

    def merged(self) -> MergedMap:
        """The merged map, parsed on first use."""
        with self._lock:
            if self._merged is None:
                self._merged = MergedMap.model_validate_json(self.merged_json)
            return self._merged

    def grid(self) -> OccupancyGrid | None:
        """The merged grid in frame 'merged', parsed on first use; None when absent."""
        if self._grid_blob is None:
            return None
        with self._lock:
            if self._grid is None:
                self._grid = OccupancyGrid.model_validate_json(decompress(self._grid_blob))
            return self._grid

    def poses(self) -> dict[str, Pose2D]:
        """Pose of each robot's frame in its component's frame."""
        raw = json.loads(decompress(self._poses_blob))
        return {robot_id: Pose2D.model_validate(pose) for robot_id, pose in raw.items()}

    def derived(self, key: str, make: Callable[[], bytes]) -> bytes:
        """A representation computed once per version (PNG, zip, GraphML, ...), in the
        calling thread; concurrent first calls wait for one computation."""
        with self._lock:
            cached = self._derived.get(key)
        if cached is not None:
            return cached
        made = self.memo(f"derived:{key}", make)
        with self._lock:
            kept = self._derived.setdefault(key, made)
            self._objects.pop(f"derived:{key}", None)  # counted once, in _derived
            return kept

    def derived_future(
        self, key: str, make: Callable[[], bytes], executor: ThreadPoolExecutor
    ) -> Future[bytes]:
        """A representation computed once per version on ``executor`` (not in the request
        thread); concurrent first callers get the same future. A computation that raised
        is tried again by the next call."""
        with self._lock:
            cached = self._derived.get(key)
            if cached is not None:
                done: Future[bytes] = Future()
                done.set_result(cached)
                return done
            running = self._futures.get(key)
            if running is not None and not (running.done() and running.exception()):
                return running

            def compute() -> bytes:
                made = make()
                with self._lock:
                    self._futures.pop(key, None)
                    return self._derived.setdefault(key, made)

            future = executor.submit(compute)
            self._futures[key] = future
            return future

    def memo(self, key: str, make: Callable[[], _T]) -> _T:
        """An object computed once per version and shared by every request (a region
        segmentation, a path planner); it lives as long as this snapshot, that is until
        the space's head moves on (or the snapshot cache drops it for its size).

        Unlike :meth:`derived`, concurrent first calls for one key wait for a single
        computation (for results that take a second to build). When ``make`` raises,
        nothing is kept and the next call tries again.
        """
        with self._lock:
            slot = self._objects.setdefault(key, _Once())
        with slot.lock:
            if not slot.done:
                slot.value = make()
                slot.done = True
            return cast(_T, slot.value)


class SnapshotCache:
    """Serves the latest completed merged version of each space.

    Every read asks the database for the space's head (one primary-key lookup), so a
    version merged by another process is served as soon as it is committed; the body is
    loaded only when the head moved.
    """

    def __init__(
        self, store: Store, *, max_bytes: int = 256 * 1024 * 1024, concurrency: int = 2
    ) -> None:
        self._store = store
        self._latest: LRUCache[str, MergedSnapshot] = LRUCache(
            maxsize=max_bytes, getsizeof=lambda snapshot: snapshot.nbytes()
        )
        self._lock = threading.Lock()
        self.executor = ThreadPoolExecutor(max_workers=concurrency, thread_name_prefix=_READ_THREAD)
        """Where derived representations are computed (``concurrency`` at once)."""

    def derive(
        self, snapshot: MergedSnapshot, key: str, make: Callable[[], bytes]
    ) -> Future[bytes]:
        """:meth:`MergedSnapshot.derived_future` on this cache's executor; the snapshot's
        size is counted again when it is done (the least recently used spaces are dropped
        beyond ``max_bytes``)."""
        future = snapshot.derived_future(key, make, self.executor)
        future.add_done_callback(lambda _f: self._recount(snapshot))
        return future

    def _recount(self, snapshot: MergedSnapshot) -> None:
        with self._lock:
            if self._latest.get(snapshot.space) is snapshot:
                self._keep(snapshot)

    def _keep(self, snapshot: MergedSnapshot) -> None:
        """Insert (or re-insert, to count its size again); a snapshot larger than the
        whole cache is served but not kept."""
        try:
            self._latest[snapshot.space] = snapshot
        except ValueError:  # too large for the cache
            self._latest.pop(snapshot.space, None)

    def close(self) -> None:
        """Stop the executor (running computations finish on their own)."""
        self.executor.shutdown(wait=False, cancel_futures=True)

    def head(self, space: str) -> SpaceRow:
        """The space's current head.

        Raises
        ------
        NotFoundError
            When the space does not exist.
        MergePendingError
            When it exists but its first merge has not completed.
        """
        row = self._store.space(space)
        if row is None:
            raise NotFoundError(f"space {space!r} does not exist")
        if row.merged_version is None or row.merged_etag is None:
            raise MergePendingError(
                f"space {space!r} has no merged map yet; the first merge is running, "
                "retry in a moment"
            )
        return row

    def get(self, space: str, head: SpaceRow | None = None) -> MergedSnapshot:
        """The snapshot of the head version (loads it when the head moved)."""
        for _ in range(3):
            row = head if head is not None else self.head(space)
            head = None
            with self._lock:
                cached = self._latest.get(space)
            if cached is not None and cached.version == row.merged_version:
                return cached
            assert row.merged_version is not None  # head() checked
            stored = self._store.merged(space, row.merged_version)
            if stored is None:
                continue  # pruned by a newer save in between: read the head again
            snapshot = MergedSnapshot.from_row(stored)
            with self._lock:
                current = self._latest.get(space)
                if current is not None and current.version == snapshot.version:
                    return current  # loaded by another request meanwhile: share its memos
                if current is None or current.version < snapshot.version:
                    self._keep(snapshot)
            return snapshot
        raise MergePendingError(f"space {space!r} is being merged quickly; retry in a moment")

    def peek(self, space: str) -> MergedSnapshot | None:
        """The newest snapshot this process holds, without asking the database."""
        with self._lock:
            return self._latest.get(space)

    def forget(self, space: str) -> None:
        """Drop a space's snapshot (tests, deletions)."""
        with self._lock:
            self._latest.pop(space, None)
