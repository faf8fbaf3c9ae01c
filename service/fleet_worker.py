"""A merge worker apart from the API: claims spaces' merges from the database's jobs."""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
import uuid
from dataclasses import dataclass

from sqlalchemy import text

from service.events import EventHub
from service.listener import NOTIFY_CHANNEL
from service.merge_worker import MergePool, WorkerBudget
from service.metrics import ServiceMetrics
from service.scheduler import MergeOutcome, MergeScheduler
from service.settings import Settings
from service.storage.jobs import Claim, JobQueue
from service.storage.open import open_store
from service.storage.pairs import PairStore

__all__ = ["NOTIFY_CHANNEL", "FleetWorker", "WorkerStats", "worker_id"]

_log = logging.getLogger("service.worker")
_MiB = 1024 * 1024

_MAX_TRIES = 20
"""Attempts within one claim for outcomes that ask to try again (lanes, left-out robots)."""
_RETRY_S = 0.25
_MAX_BACKOFF_S = 30.0
_PRUNE_EVERY_S = 60.0


def worker_id() -> str:
    """A worker id unique to this process: host, pid and a random suffix."""
    return f"{socket.gethostname()[:60]}:{os.getpid()}:{uuid.uuid4().hex[:8]}"


@dataclass
class WorkerStats:
    """What one worker did since it started."""

    claims: int = 0
    merged: int = 0
    unchanged: int = 0
    failed: int = 0
    lost_leases: int = 0


class FleetWorker:
    """Claim a space, merge it, store the merged version, release; repeat.

    The merge itself is :meth:`MergeScheduler.merge_once` (the API's built-in worker
    runs the same code): it takes the space's merge lock (a PostgreSQL advisory lock),
    reads the revision and maps, runs the merge in the budgeted pool, stores the merged
    version and the new pair results. The job's lease says which worker should merge a
    space; a thread renews it every third of ``lease_s`` while the merge runs.

    Parameters
    ----------
    settings : Settings
        Database, merge budget and cache settings (``worker_lease_s``, ``poll_interval_s``).
    name : str, optional
        This worker's id (default :func:`worker_id`).
    """

    def __init__(self, settings: Settings, name: str | None = None) -> None:
        self.settings = settings
        self.name = name or worker_id()
        self.lease_s = settings.worker_lease_s
        self.store = open_store(settings, pool_size=4)
        self.jobs = JobQueue(self.store)
        self.pairs = PairStore(self.store)
        cache_bytes = settings.merge_cache_mb * _MiB
        self.pool = MergePool(
            settings.merge_processes,
            budget=WorkerBudget(
                timeout_s=settings.merge_timeout_s,
                memory_bytes=settings.merge_memory_mb * _MiB,
                niceness=settings.merge_niceness,
                parsed_cache_bytes=cache_bytes,
                derived_cache_bytes=cache_bytes // 4,
                match_cache_bytes=cache_bytes // 4,
            ),
            heavy_cells=settings.merge_heavy_cells,
            light_slice_s=settings.merge_light_slice_s,
        )
        self.metrics = ServiceMetrics()
        share = settings.share_pair_results is not False
        self.scheduler = MergeScheduler(
            self.store, self.pool, EventHub(), self.metrics, debounce=0.0, share_pairs=share
        )
        self.stats = WorkerStats()
        self._backoff: dict[str, float] = {}
        self._pruned = 0.0

    def start(self) -> None:
        """Migrate the database and start the merge processes."""
        self.store.migrate()
        self.pool.start()
        _log.info("worker %s ready (%s)", self.name, self.store.dialect)

    def close(self) -> None:
        """Stop the merge processes and close the database."""
        self.pool.close()
        self.store.dispose()

    def run(self, stop: threading.Event) -> None:
        """Work until ``stop`` is set (between merges)."""
        while not stop.is_set():
            try:
                worked = self.step()
            except Exception:
                _log.exception("worker step failed; trying again")
                worked = False
            if not worked:
                stop.wait(self.settings.poll_interval_s)

    def step(self) -> bool:
        """Claim and merge one space; False when none needed a merge."""
        now = time.time()
        if now - self._pruned > _PRUNE_EVERY_S:
            self._pruned = now
            self.pairs.prune()
        self.jobs.enqueue_dirty()
        claim = self.jobs.claim(self.name, self.lease_s, affinity_s=self.settings.worker_affinity_s)
        if claim is None:
            return False
        self.stats.claims += 1
        _log.info(
            "worker %s claimed space %r at revision %d",
            self.name,
            claim.space,
            claim.revision,
            extra={"space": claim.space},
        )
        self._merge_claimed(claim)
        return True

    def _merge_claimed(self, claim: Claim) -> None:
        held = threading.Event()
        held.set()
        done = threading.Event()
        renewer = threading.Thread(
            target=self._renew, args=(claim, held, done), name="lease", daemon=True
        )
        renewer.start()
        try:
            outcome = self._merge(claim.space)
        except Exception as exc:
            self.stats.failed += 1
            delay = min(max(2.0 * self._backoff.get(claim.space, 0.0), 0.5), _MAX_BACKOFF_S)
            self._backoff[claim.space] = delay
            _log.exception("merge of space %r failed; retrying in %.1f s", claim.space, delay)
            done.set()
            renewer.join()
            self.jobs.release(claim, error=f"{type(exc).__name__}: {exc}", retry_after_s=delay)
            return
        done.set()
        renewer.join()
        self._backoff.pop(claim.space, None)
        if outcome is MergeOutcome.MERGED:
            self.stats.merged += 1
            self._notify(claim.space)
        elif outcome is MergeOutcome.UNCHANGED:
            self.stats.unchanged += 1
        # BUSY: another process (an API's built-in worker) merges it; retry shortly
        retry = _RETRY_S if outcome in (MergeOutcome.BUSY, MergeOutcome.QUEUED) else 0.0
        if not held.is_set() or not self.jobs.release(claim, retry_after_s=retry):
            self.stats.lost_leases += 1
            _log.warning("worker %s lost the lease of space %r", self.name, claim.space)

    def _merge(self, space: str) -> MergeOutcome:
        outcome = MergeOutcome.RETRY
        for _ in range(_MAX_TRIES):
            outcome = self.scheduler.merge_once(space)
            if outcome is MergeOutcome.RETRY:
                continue
            if outcome is MergeOutcome.QUEUED:
                time.sleep(_RETRY_S)
                continue
            return outcome
        return outcome

    def _renew(self, claim: Claim, held: threading.Event, done: threading.Event) -> None:
        current: Claim | None = claim
        while not done.wait(self.lease_s / 3.0):
            try:
                current = self.jobs.renew(claim, self.lease_s)
            except Exception:
                _log.warning("could not renew the lease of space %r", claim.space, exc_info=True)
                continue
            if current is None:
                held.clear()
                return

    def _notify(self, space: str) -> None:
        """Tell API processes on PostgreSQL that a merged version landed (they poll too)."""
        if self.store.dialect != "postgresql":
            return
        row = self.store.space(space)
        if row is None or row.merged_version is None:
            return
        try:
            with self.store.write_transaction() as conn:
                conn.execute(
                    text("SELECT pg_notify(:channel, :payload)"),
                    {"channel": NOTIFY_CHANNEL, "payload": f"{space}:{row.merged_version}"},
                )
        except Exception:
            _log.warning("NOTIFY failed (API processes still poll)", exc_info=True)
