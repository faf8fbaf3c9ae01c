"""Everything one service process holds while it runs: storage, caches, merge workers."""

from __future__ import annotations

import asyncio
import contextlib
import logging

from service.events import EventHub, MergeNotice, StreamCounter
from service.listener import NOTIFY_CHANNEL, MergeListener
from service.merge_worker import MergePool, WorkerBudget
from service.metrics import ServiceMetrics
from service.scheduler import MergeScheduler
from service.security import TokenRegistry
from service.settings import Settings
from service.snapshots import SnapshotCache
from service.storage.open import open_store

__all__ = ["Runtime", "share_pairs"]

_log = logging.getLogger("service")
_MiB = 1024 * 1024


def share_pairs(settings: Settings, dialect: str) -> bool:
    """Whether merges store pair results in the database (setting, else PostgreSQL)."""
    if settings.share_pair_results is not None:
        return settings.share_pair_results
    return dialect == "postgresql"


class Runtime:
    """The state of one running service process (built in the app's lifespan).

    Parameters
    ----------
    settings : Settings

    Attributes
    ----------
    store : Store
    cache : SnapshotCache
        The merged versions this process serves.
    hub : EventHub
        Wakes the event streams.
    scheduler : MergeScheduler
    metrics : ServiceMetrics
    tokens : TokenRegistry
    """

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.store = open_store(settings)
        self.cache = SnapshotCache(
            self.store,
            max_bytes=settings.snapshot_cache_mb * _MiB,
            concurrency=settings.heavy_read_concurrency,
        )
        self.hub = EventHub()
        self.streams = StreamCounter(settings.max_streams_per_client)
        self.metrics = ServiceMetrics()
        self.tokens = TokenRegistry(settings)
        cache_bytes = settings.merge_cache_mb * _MiB
        budget = WorkerBudget(
            timeout_s=settings.merge_timeout_s,
            memory_bytes=settings.merge_memory_mb * _MiB,
            niceness=settings.merge_niceness,
            parsed_cache_bytes=cache_bytes,
            derived_cache_bytes=cache_bytes // 4,
            match_cache_bytes=cache_bytes // 4,
        )
        self.pool = MergePool(
            settings.merge_processes,
            budget=budget,
            heavy_cells=settings.merge_heavy_cells,
            light_slice_s=settings.merge_light_slice_s,
        )
        self.scheduler = MergeScheduler(
            self.store,
            self.pool,
            self.hub,
            self.metrics,
            debounce=settings.merge_debounce_s,
            robot_interval=settings.merge_robot_interval_s,
            share_pairs=share_pairs(settings, self.store.dialect),
        )
        self.schema_version: int | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._wake: asyncio.Event | None = None
        self.listener: MergeListener | None = None
        """On PostgreSQL: wakes the watcher when a `topomerge worker` stored a merge."""

    async def start(self) -> None:
        """Migrate the database, start the merge workers and the watcher."""
        if not self.settings.database_url:
            self.settings.db_path.expanduser().resolve().parent.mkdir(parents=True, exist_ok=True)
        self.schema_version = await asyncio.to_thread(self.store.migrate)
        loop = asyncio.get_running_loop()
        self.hub.bind(loop)
        if self.settings.merge_in_api:
            self.scheduler.bind(loop)  # unbound, its poke() does nothing: workers merge
            self._tasks.append(loop.create_task(self._start_pool(), name="merge-pool"))
        self._wake = asyncio.Event()
        if self.store.dialect == "postgresql":
            wake = self._wake

            def _notified(_payload: str) -> None:
                loop.call_soon_threadsafe(wake.set)

            self.listener = MergeListener(
                self.settings.resolved_database_url(), NOTIFY_CHANNEL, _notified
            )
            self.listener.start()
        self._tasks.append(loop.create_task(self._watch(), name="watcher"))
        _log.info(
            "storage ready: %s, schema version %d",
            self.store.dialect,
            self.schema_version,
            extra={"database": self.store.dialect},
        )
        if not self.tokens.enabled:
            _log.warning(
                "no tokens configured (TOPOMERGE_ADMIN_TOKENS, TOPOMERGE_ROBOT_TOKENS): "
                "anyone who reaches this service may write and delete maps"
            )

    async def _start_pool(self) -> None:
        try:
            await asyncio.to_thread(self.pool.start)
        except Exception as exc:  # the merges will retry and report through readyz
            self.pool.problem = f"merge workers failed to start: {exc}"
            _log.exception("merge workers failed to start")

    async def _watch(self) -> None:
        """Follow the database: merges made by other processes, and unmerged changes.

        On start this also finds every space whose stored maps are newer than its last
        merged version (say, after a crash) and merges it again.
        """
        known: dict[str, int] = {}
        while True:
            try:
                rows = await asyncio.to_thread(self.store.list_spaces)
            except Exception as exc:
                _log.warning("cannot read the spaces: %s", exc)
                rows = []
            for row in rows:
                self.metrics.robots.labels(row.name).set(row.robots)
                version, etag = row.merged_version, row.merged_etag
                if version is not None and etag is not None and known.get(row.name) != version:
                    known[row.name] = version
                    self.metrics.merged_version.labels(row.name).set(version)
                    self.hub.publish(MergeNotice(row.name, version, etag))
                if version is None or version < row.revision:
                    self.scheduler.poke_if_idle(row.name)
            await self._sleep(self.settings.poll_interval_s)

    async def _sleep(self, seconds: float) -> None:
        """Wait ``seconds``, or less when a worker's NOTIFY arrives."""
        wake = self._wake
        if wake is None:
            await asyncio.sleep(seconds)
            return
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(wake.wait(), seconds)
        wake.clear()

    async def stop(self) -> None:
        """Stop the watcher and the workers, end the streams, close the database."""
        self.hub.close()
        if self.listener is not None:
            await asyncio.to_thread(self.listener.stop)
        for task in self._tasks:
            task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await asyncio.gather(*self._tasks, return_exceptions=True)
        await self.scheduler.stop()
        self.pool.close()
        self.cache.close()
        self.store.dispose()
