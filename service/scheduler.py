"""Background merging: one debounced worker per space, merges in worker processes."""

from __future__ import annotations

import asyncio
import enum
import logging
import math
import threading
import time
from concurrent.futures import Executor, ThreadPoolExecutor
from dataclasses import dataclass, field

from cachetools import LRUCache

from schemas import MergedMap, ReasonCode
from service.errors import StorageBusyError
from service.events import EventHub, MergeNotice
from service.merge_budget import GridSize, grid_size, plan_budget
from service.merge_job import (
    LEFT_OUT_PREFIX,
    JobMap,
    LeftOut,
    MergeJob,
    MergeOutput,
    compress,
    decompress,
    etag_for,
    suspects,
)
from service.merge_worker import LaneBusyError, MergeBudgetError, MergePool
from service.metrics import ServiceMetrics
from service.pair_cache import engine_fingerprint
from service.storage import MergedRow, Store
from service.storage.pairs import PairStore

__all__ = ["MergeOutcome", "MergePool", "MergeScheduler"]

_log = logging.getLogger("service.merge")

_MAX_BACKOFF_S = 30.0
_BUSY_BACKOFF_S = 1.0
"""Longest wait between merge attempts while the database's writer lock is busy, s."""
_LANE_RETRY_S = 0.25
"""How often a space waiting for the heavy lane asks again, s."""


class MergeOutcome(enum.Enum):
    """What one merge attempt did."""

    MERGED = "merged"
    UNCHANGED = "unchanged"
    """Nothing new since the last merged version (another process may have merged it)."""
    BUSY = "busy"
    """Another process holds the space's merge lock."""
    GONE = "gone"
    RETRY = "retry"
    """Try again at once: a robot was left out, or the merge moves to the heavy lane."""
    QUEUED = "queued"
    """The heavy lane is busy: try again shortly."""


@dataclass
class _SpaceWorker:
    wanted: asyncio.Event = field(default_factory=asyncio.Event)
    task: asyncio.Task[None] | None = None
    backoff: float = 0.0
    last_error: str | None = None
    robot_last: dict[str, float] = field(default_factory=dict)
    """Loop time of the last post of each robot that triggered a merge."""
    robot_pending: set[str] = field(default_factory=set)
    """Robots whose post waits for their minimum interval to pass."""
    wait: float = 0.0
    """Extra wait before the next attempt, s (the heavy lane was busy)."""


@dataclass
class _SpaceState:
    """What merges of one space learnt (touched from merge threads, under a lock)."""

    left_out: dict[str, LeftOut] = field(default_factory=dict)
    """Robot id to the map (by SHA-256) that made merges fail or overrun, and why."""
    heavy: bool = False
    """A light-lane merge of this space overran the light lane's time."""
    stays_heavy: bool = False
    """... because the light lane's slice stopped it: its merges stay on the heavy lane.
    They are fast there because that process keeps the space's incremental state
    (merging.MergeState); sent back to a light-lane process without it, the next merge
    was cold and overran the slice again (bench fleet, 100 robots: 12 of 20 merges lost
    5 s that way)."""
    last_seconds: float = 0.0


class MergeScheduler:
    """Merges each space after posts settle; at most one merge per space at a time.

    A post calls :meth:`poke`; the space's worker waits ``debounce`` seconds (so a burst of
    posts becomes one merge), then, in a thread, takes the space's merge lock, reads the
    space revision and its maps, runs the merge in the pool, and stores the result as
    merged version = that revision. Posts arriving meanwhile set the flag again, so the
    worker merges once more. A failed merge is retried with exponential backoff.
    """

    def __init__(
        self,
        store: Store,
        pool: MergePool,
        hub: EventHub,
        metrics: ServiceMetrics,
        *,
        debounce: float,
        robot_interval: float = 0.0,
        share_pairs: bool = False,
    ) -> None:
        self._store = store
        # pair results in the database, for every process that merges (None: off)
        self._pairs = PairStore(store) if share_pairs else None
        self._fingerprint = engine_fingerprint() if share_pairs else ""
        self._pool = pool
        self._hub = hub
        self._metrics = metrics
        self._debounce = debounce
        self._robot_interval = robot_interval
        self._loop: asyncio.AbstractEventLoop | None = None
        self._workers: dict[str, _SpaceWorker] = {}
        self._threads: Executor = ThreadPoolExecutor(
            max_workers=8, thread_name_prefix="topomerge-merge"
        )
        self._stopping = False
        self._states: dict[str, _SpaceState] = {}
        self._states_lock = threading.Lock()
        # the grid size of each stored map, by SHA-256 (the lane and the memory budget)
        self._grids: LRUCache[str, GridSize | None] = LRUCache(maxsize=65_536)
        self._running: dict[str, float] = {}  # space -> monotonic start of its merge
        self.pair_hits = 0
        """Pairs reused from the database by this process's merges."""
        self.pair_previous = 0
        """Pairs whose merge started from their previous stored result (a robot had posted
        since and this process held no later result)."""
        self.pair_new = 0
        """Pair results this process's merges stored."""

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        """Attach to the event loop the workers run on."""
        self._loop = loop

    def poke(self, space: str, robot_id: str | None = None) -> None:
        """Ask for a merge of ``space`` soon; callable from any thread.

        With ``robot_id`` (a post of that robot), merges triggered by one robot are at
        least ``robot_interval`` apart: a post within the interval merges when it ends.
        """
        loop = self._loop
        if loop is None or loop.is_closed() or self._stopping:
            return
        try:
            running = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        if running is loop:
            self._poke(space, robot_id)
        else:
            loop.call_soon_threadsafe(self._poke, space, robot_id)

    def poke_if_idle(self, space: str) -> None:
        """:meth:`poke`, unless a robot's post already waits for its interval (the
        watcher's poke for unmerged changes must not skip the robot's interval)."""
        worker = self._workers.get(space)
        if worker is not None and worker.robot_pending:
            return
        self.poke(space)

    def left_out(self, space: str) -> dict[str, str]:
        """Robots this process leaves out of the space's merges, and why."""
        with self._states_lock:
            state = self._states.get(space)
            return {r: left.reason for r, left in state.left_out.items()} if state else {}

    def last_error(self, space: str) -> str | None:
        """The last merge failure of a space in this process, if the last attempt failed."""
        worker = self._workers.get(space)
        return worker.last_error if worker is not None else None

    def _poke(self, space: str, robot_id: str | None = None) -> None:
        if self._stopping:
            return
        worker = self._workers.get(space)
        if worker is None:
            worker = self._workers[space] = _SpaceWorker()
        if robot_id is not None and self._robot_interval > 0:
            loop = asyncio.get_running_loop()
            now = loop.time()
            due = worker.robot_last.get(robot_id, -math.inf) + self._robot_interval
            if now < due:
                if robot_id not in worker.robot_pending:
                    worker.robot_pending.add(robot_id)
                    loop.call_at(due, self._poke_due, space, robot_id)
                return
            worker.robot_last[robot_id] = now
        worker.wanted.set()
        if worker.task is None or worker.task.done():
            worker.task = asyncio.get_running_loop().create_task(
                self._run(space, worker), name=f"merge:{space}"
            )

    def _poke_due(self, space: str, robot_id: str) -> None:
        worker = self._workers.get(space)
        if worker is not None:
            worker.robot_pending.discard(robot_id)
        self._poke(space, robot_id)

    async def _run(self, space: str, worker: _SpaceWorker) -> None:
        loop = asyncio.get_running_loop()
        while not self._stopping:
            await worker.wanted.wait()
            await asyncio.sleep(self._debounce + worker.backoff + worker.wait)
            worker.wait = 0.0
            worker.wanted.clear()
            try:
                outcome = await loop.run_in_executor(self._threads, self.merge_once, space)
            except Exception as exc:
                # a busy database frees up on its own: retry soon, not with a long backoff
                cap = _BUSY_BACKOFF_S if isinstance(exc, StorageBusyError) else _MAX_BACKOFF_S
                worker.backoff = min(max(2.0 * worker.backoff, 0.25), cap)
                worker.last_error = f"{type(exc).__name__}: {exc}"
                self._metrics.merges.labels("failed").inc()
                _log.exception(
                    "merge of space %r failed; retrying in %.1f s",
                    space,
                    worker.backoff,
                    extra={"space": space},
                )
                worker.wanted.set()
                continue
            worker.backoff = 0.0
            worker.last_error = None
            if outcome is MergeOutcome.BUSY or outcome is MergeOutcome.RETRY:
                worker.wanted.set()  # the other process may finish before our change lands
            elif outcome is MergeOutcome.QUEUED:
                worker.wait = _LANE_RETRY_S
                worker.wanted.set()
            elif outcome is MergeOutcome.GONE:
                self._workers.pop(space, None)
                return

    def stuck(self, after_s: float) -> list[tuple[str, float]]:
        """(space, seconds) of the merges of this process running longer than ``after_s``
        (only possible in-thread: worker processes are killed at their budget)."""
        now = time.monotonic()
        return [(s, now - t) for s, t in list(self._running.items()) if now - t > after_s]

    def merge_once(self, space: str) -> MergeOutcome:
        """One merge attempt of ``space`` (blocking; runs in a worker thread)."""
        self._running[space] = time.monotonic()
        try:
            return self._merge_once(space)
        finally:
            self._running.pop(space, None)

    def _merge_once(self, space: str) -> MergeOutcome:
        started = time.perf_counter()
        with self._store.merge_lock(space) as acquired:
            if not acquired:
                self._metrics.merges.labels("busy").inc()
                return MergeOutcome.BUSY
            inputs = self._store.merge_inputs(space)
            if inputs is None:
                return MergeOutcome.GONE
            if inputs.merged_version is not None and inputs.merged_version >= inputs.revision:
                self._metrics.merges.labels("unchanged").inc()
                return MergeOutcome.UNCHANGED
            maps = tuple(JobMap(m.robot_id, m.seq, m.sha256, m.body) for m in inputs.maps)
            previous_seqs, known = _previous_left_out(inputs.previous)
            state = self._state(space)
            with self._states_lock:
                current = {m.robot_id: m for m in maps}
                for robot_id, left in list(state.left_out.items()):
                    now = current.get(robot_id)
                    if now is None or now.sha256 != left.sha256:
                        del state.left_out[robot_id]  # it posted a new map: merge it again
                for robot_id, (seq, reason) in known.items():
                    now = current.get(robot_id)
                    if now is not None and now.seq == seq:  # a seq names one body
                        state.left_out.setdefault(robot_id, LeftOut(robot_id, now.sha256, reason))
                left_out = tuple(state.left_out.values())
                heavy = state.heavy or state.last_seconds > self._pool.heavy_seconds
            merged_maps = tuple(m for m in maps if m.sha256 not in {x.sha256 for x in left_out})
            merged_maps, left_out, need = self._within_budget(space, merged_maps, left_out)
            heavy = heavy or self._largest_grid(merged_maps) > self._pool.heavy_cells
            pairs = None
            previous_pairs: dict[tuple[str, str], bytes] = {}
            if self._pairs is not None:
                digests = {m.robot_id: m.sha256 for m in merged_maps}
                pairs = self._pairs.load(list(digests.values()), self._fingerprint)
                previous_pairs = self._pairs.load_previous(space, digests, self._fingerprint)
            job = MergeJob(
                space=space,
                version=inputs.revision,
                stamp=time.time(),
                maps=maps,
                previous=inputs.previous,
                left_out=left_out,
                pairs=pairs,
                previous_pairs=previous_pairs,
                memory_need=need,
            )
            try:
                output = self._pool.run(job, heavy=heavy)
            except LaneBusyError:
                return MergeOutcome.QUEUED
            except MergeBudgetError as exc:
                return self._overran(space, job, previous_seqs, exc)
            # the pair results, also of a merge stopped at its soft deadline (its progress)
            if self._pairs is not None:
                self._pairs.save(output.new_pairs, self._fingerprint)
                self._pairs.save_latest(space, output.latest_pairs, self._fingerprint)
            self._metrics_pairs(output)
            if output.pending is not None:
                # stopped at its soft deadline: go on with the pairs matched so far
                # (nothing is saved as a merged version; no robot is to blame)
                with self._states_lock:
                    state.heavy = state.stays_heavy = True
                self._metrics.merges.labels("continued").inc()
                _log.info(
                    "merge of space %r %s; continuing",
                    space,
                    output.pending,
                    extra={"space": space},
                )
                return MergeOutcome.RETRY
            with self._states_lock:
                for left in output.left_out:
                    state.left_out[left.robot_id] = left
                state.last_seconds = output.seconds
                fast = output.seconds < 0.5 * self._pool.heavy_seconds
                if heavy and fast and not state.stays_heavy:
                    state.heavy = False
            etag = etag_for(job.version, output.merged_json)
            saved = self._store.save_merged(
                MergedRow(
                    space=space,
                    version=job.version,
                    etag=etag,
                    stamp=job.stamp,
                    merge_seconds=output.seconds,
                    merged=compress(output.merged_json),
                    grid=compress(output.grid_json) if output.grid_json is not None else None,
                    poses=compress(output.poses_json),
                )
            )
        elapsed = time.perf_counter() - started
        self._metrics.merge_seconds.observe(output.seconds)
        self._metrics.merge_total_seconds.observe(elapsed)
        if not saved:
            self._metrics.merges.labels("unchanged").inc()
            return MergeOutcome.UNCHANGED
        self._metrics.merges.labels("merged").inc()
        self._metrics.merged_version.labels(space).set(job.version)
        self._hub.publish_threadsafe(MergeNotice(space, job.version, etag))
        _log.info(
            "merged space %r: version %d from %d maps in %.3f s (engine %.3f s)",
            space,
            job.version,
            len(job.maps),
            elapsed,
            output.seconds,
            extra={"space": space, "version": job.version, "robots": len(job.maps)},
        )
        return MergeOutcome.MERGED

    def _metrics_pairs(self, output: MergeOutput) -> None:
        """Count pair results reused from and added to the database."""
        self.pair_hits += output.pair_hits
        self.pair_previous += output.previous_hits
        self.pair_new += len(output.new_pairs)

    def _state(self, space: str) -> _SpaceState:
        with self._states_lock:
            state = self._states.get(space)
            if state is None:
                state = self._states[space] = _SpaceState()
            return state

    def _grid(self, job_map: JobMap) -> GridSize | None:
        """The size of a stored map's grid (read from the stored JSON, once per map)."""
        if job_map.sha256 in self._grids:
            return self._grids[job_map.sha256]
        size = grid_size(job_map.body)
        self._grids[job_map.sha256] = size
        return size

    def _largest_grid(self, maps: tuple[JobMap, ...]) -> int:
        """Cells of the largest grid among the maps."""
        sizes = [self._grid(m) for m in maps]
        return max((s.cells for s in sizes if s is not None), default=0)

    def _within_budget(
        self, space: str, maps: tuple[JobMap, ...], left_out: tuple[LeftOut, ...]
    ) -> tuple[tuple[JobMap, ...], tuple[LeftOut, ...], int]:
        """The maps to merge, the robots left out, and the merge's memory need, bytes.

        With a memory ceiling (worker processes and ``TOPOMERGE_MERGE_MEMORY_MB`` > 0),
        the robots whose grids would take the merge's estimate over it
        (:func:`service.merge_budget.plan_budget`) are left out before the merge starts,
        their reason naming the grid, its cells and the budget; 0 without a ceiling.
        """
        ceiling = self._pool.memory_ceiling
        if ceiling <= 0:
            return maps, left_out, 0
        plan = plan_budget({m.robot_id: self._grid(m) for m in maps}, ceiling)
        if not plan.refused:
            return maps, left_out, plan.need_bytes
        state = self._state(space)
        refused = []
        for job_map in maps:
            reason = plan.refused.get(job_map.robot_id)
            if reason is None:
                continue
            item = LeftOut(job_map.robot_id, job_map.sha256, f"{LEFT_OUT_PREFIX}: {reason}")
            refused.append(item)
            _log.warning(
                "space %r: leaving out robot %r before merging: %s",
                space,
                job_map.robot_id,
                reason,
                extra={"space": space, "robot_id": job_map.robot_id},
            )
        with self._states_lock:
            for item in refused:
                state.left_out[item.robot_id] = item
        self._metrics.merges.labels("refused").inc()
        kept = tuple(m for m in maps if m.robot_id not in plan.refused)
        return kept, (*left_out, *refused), plan.need_bytes

    def _overran(
        self,
        space: str,
        job: MergeJob,
        previous_seqs: dict[str, int],
        exc: MergeBudgetError,
    ) -> MergeOutcome:
        """A merge overran: move it to the heavy lane, or leave out the likeliest robot
        (new since the last merge, largest map first) and merge again."""
        state = self._state(space)
        if exc.kind == "slice":
            with self._states_lock:
                state.heavy = state.stays_heavy = True
            _log.info(
                "merge of space %r moves to the heavy lane: %s", space, exc, extra={"space": space}
            )
            return MergeOutcome.RETRY
        self._metrics.merges.labels("overran").inc()
        excluded = {left.sha256 for left in job.left_out}
        candidates = suspects([m for m in job.maps if m.sha256 not in excluded], previous_seqs)
        if not candidates:
            raise exc
        culprit = candidates[0]
        reason = f"{LEFT_OUT_PREFIX}: {exc}"
        with self._states_lock:
            state.left_out[culprit.robot_id] = LeftOut(culprit.robot_id, culprit.sha256, reason)
            state.heavy = True
        _log.warning(
            "merge of space %r stopped (%s); leaving out robot %r and merging again",
            space,
            exc,
            culprit.robot_id,
            extra={"space": space, "robot_id": culprit.robot_id},
        )
        return MergeOutcome.RETRY

    async def stop(self) -> None:
        """Cancel the workers; a merge already in a thread finishes on its own."""
        self._stopping = True
        tasks = [w.task for w in self._workers.values() if w.task is not None]
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        self._threads.shutdown(wait=False, cancel_futures=True)


def _previous_left_out(
    previous: bytes | None,
) -> tuple[dict[str, int], dict[str, tuple[int, str]]]:
    """The seq of each robot in the last merged map, and the robots it left out (so a
    restarted service does not run into the same overrun again)."""
    if previous is None:
        return {}, {}
    try:
        merged = MergedMap.model_validate_json(decompress(previous))
    except ValueError:
        return {}, {}
    seqs = {r.robot_id: r.seq for r in merged.robots if r.reason_code is not ReasonCode.LEFT_OUT}
    left = {r.robot_id: (r.seq, r.reason) for r in merged.robots if r.robot_id not in seqs}
    return seqs, left
