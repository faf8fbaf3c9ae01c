"""Merge worker processes with a time and memory budget, in two lanes (light and heavy)."""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import multiprocessing
import os
import queue
import resource
import threading
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from service import merge_job
from service.merge_job import MergeJob, MergeOutput

__all__ = [
    "LaneBusyError",
    "MergeBudgetError",
    "MergeFailedError",
    "MergePool",
    "WorkerBudget",
]

_log = logging.getLogger("service.merge")

_MiB = 1024 * 1024
_TICKET_S = 5.0
"""A space waiting for the heavy lane keeps its place while it asks at least this often."""


_SOFT_STOP = 0.6
"""Share of the heavy lane's budget after which a merge starts no new pair search
(``MergeJob.stop_after_s``); the rest is left for the search under way, anchoring and
fusion, so that the process is not killed with the pairs it matched."""


class MergeBudgetError(Exception):
    """A merge ran out of its time or memory budget; its worker process was stopped."""

    def __init__(self, message: str, *, kind: str) -> None:
        super().__init__(message)
        self.kind = kind
        """'timeout', 'memory', 'died', or 'slice' (a light-lane merge took longer than
        the light lane allows: run it again on the heavy lane)."""


class LaneBusyError(Exception):
    """The heavy lane is merging another space (or one that waits longer): try later."""


class MergeFailedError(Exception):
    """The merge raised in the worker process (the message names the exception)."""


@dataclass(frozen=True)
class WorkerBudget:
    """What one merge may use, and the caches of a worker process.

    Attributes
    ----------
    timeout_s : float
        Wall time of one merge, s; the worker is killed beyond it.
    memory_bytes : int
        The ceiling of a worker process's address space, bytes: its hard ``RLIMIT_AS``;
        each merge gets a soft limit within it (:func:`_merge_limit`). 0 for none.
    niceness : int
        How much lower the workers' CPU priority is.
    parsed_cache_bytes, derived_cache_bytes, match_cache_bytes : int
        Byte bounds of a worker's caches (service.merge_job).
    """

    timeout_s: float = 60.0
    memory_bytes: int = 1792 * _MiB
    niceness: int = 10
    parsed_cache_bytes: int = 128 * _MiB
    derived_cache_bytes: int = 32 * _MiB
    match_cache_bytes: int = 32 * _MiB


def _address_space() -> int | None:
    """This process's address space now (``VmSize``), bytes; None where unknown."""
    try:
        with Path("/proc/self/status").open(encoding="ascii") as status:
            for line in status:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _merge_limit(ceiling: int, held: int | None, need: int) -> int:
    """The soft ``RLIMIT_AS`` of one merge: what the process holds plus the merge's need,
    at most the ceiling (the ceiling when the need or the holding is unknown), bytes."""
    if need <= 0 or held is None:
        return ceiling
    return min(ceiling, held + need)


def _set_soft_limit(soft: int, ceiling: int) -> None:
    with contextlib.suppress(ValueError, OSError):
        resource.setrlimit(resource.RLIMIT_AS, (soft, ceiling))


def _worker_main(conn: Connection, budget: WorkerBudget) -> None:
    """The loop of a worker process: receive a job, answer ('ok', output) or an error.

    With a ceiling (``budget.memory_bytes``) the hard ``RLIMIT_AS`` is the ceiling; each
    job runs under a soft limit of :func:`_merge_limit` (what the process holds plus
    ``job.memory_need``), set back to the ceiling between jobs so that the next job is
    received whatever its size.
    """
    # Merges are background work: under CPU contention the request-serving process
    # should win, so that posts and reads stay fast while a long merge runs.
    if budget.niceness > 0 and hasattr(os, "nice"):
        os.nice(budget.niceness)
    ceiling = budget.memory_bytes
    if ceiling > 0:
        _set_soft_limit(ceiling, ceiling)
    merge_job.configure_caches(
        budget.parsed_cache_bytes, budget.derived_cache_bytes, budget.match_cache_bytes
    )
    conn.send(("ready", None))
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        soft = ceiling
        if ceiling > 0:
            soft = _merge_limit(ceiling, _address_space(), job.memory_need)
            _set_soft_limit(soft, ceiling)
        try:
            answer: tuple[str, Any] = ("ok", merge_job.run_merge(job))
        except MemoryError:
            answer = ("memory", f"the merge needed more than its budget of {soft // _MiB} MiB")
        except Exception as exc:
            answer = ("error", f"{type(exc).__name__}: {exc}"[:500])
        finally:
            if ceiling > 0:
                _set_soft_limit(ceiling, ceiling)
        try:
            conn.send(answer)
        except MemoryError:
            conn.send(("memory", "the merge result did not fit the memory budget"))


class _Worker:
    """One worker process and the pipe to it."""

    def __init__(self, budget: WorkerBudget, name: str) -> None:
        context = multiprocessing.get_context("spawn")  # the service has threads
        self._conn, child = context.Pipe()
        self.process = context.Process(
            target=_worker_main, args=(child, budget), name=name, daemon=True
        )
        self.process.start()
        child.close()
        self.budget = budget
        self.started = False

    def wait_started(self, timeout: float = 120.0) -> None:
        """Wait until the process imported the engine."""
        if self.started:
            return
        if not self._conn.poll(timeout):
            self.kill()
            raise MergeBudgetError("a merge worker did not start", kind="died")
        try:
            self._conn.recv()
        except (EOFError, OSError) as exc:
            raise MergeBudgetError("a merge worker died while starting", kind="died") from exc
        self.started = True

    def run(self, job: MergeJob, timeout: float) -> MergeOutput:
        """Run one job within the budget; the process is killed when it overruns."""
        self.wait_started()
        try:
            self._conn.send(job)
            ready = self._conn.poll(timeout)
            if not ready:
                self.kill()
                if timeout < self.budget.timeout_s:
                    raise MergeBudgetError(
                        f"the merge took longer than the light lane's {timeout:g} s",
                        kind="slice",
                    )
                raise MergeBudgetError(
                    f"the merge took longer than its budget of {timeout:g} s "
                    "(TOPOMERGE_MERGE_TIMEOUT_S)",
                    kind="timeout",
                )
            kind, value = self._conn.recv()
        except (EOFError, OSError, BrokenPipeError) as exc:
            self.kill()
            raise MergeBudgetError(
                "the merge worker process died (out of memory?)", kind="died"
            ) from exc
        if kind == "ok":
            output: MergeOutput = value
            return output
        if kind == "memory":
            mib = self.budget.memory_bytes // _MiB
            raise MergeBudgetError(
                f"{value} of address space (the ceiling is {mib} MiB, TOPOMERGE_MERGE_MEMORY_MB)",
                kind="memory",
            )
        raise MergeFailedError(value)

    @property
    def alive(self) -> bool:
        """Whether the process still runs."""
        return self.process.is_alive()

    def kill(self) -> None:
        """Stop the process at once."""
        with contextlib.suppress(Exception):
            self.process.kill()
            self.process.join(5.0)
        with contextlib.suppress(Exception):
            self._conn.close()

    def close(self) -> None:
        """Ask the process to exit; kill it if it does not."""
        with contextlib.suppress(Exception):
            self._conn.send(None)
        self.process.join(1.0)
        if self.process.is_alive():
            self.kill()


class _Lane:
    """Worker processes of one lane, handed out one job at a time, FIFO."""

    def __init__(self, name: str, size: int, budget: WorkerBudget, timeout: float) -> None:
        self.name = name
        self.size = size
        self.budget = budget
        self.timeout = timeout
        self._idle: queue.Queue[_Worker] = queue.Queue()
        self._count = 0
        self._lock = threading.Lock()
        self._waiting: dict[str, float] = {}  # space -> last asked (monotonic), in order
        self.busy_since: dict[int, tuple[str, float]] = {}

    def start(self) -> None:
        """Start the lane's processes and wait until they imported the engine."""
        workers = [self._spawn() for _ in range(self.size)]
        for worker in workers:
            worker.wait_started()
            self._idle.put(worker)

    def _spawn(self) -> _Worker:
        with self._lock:
            self._count += 1
            number = self._count
        return _Worker(self.budget, f"topomerge-merge-{self.name}-{number}")

    def _take(self, space: str, wait: bool) -> _Worker:
        if wait:
            return self._idle.get()
        with self._lock:
            now = time.monotonic()
            for gone in [s for s, at in self._waiting.items() if now - at > _TICKET_S]:
                del self._waiting[gone]  # a space that stopped asking loses its place
            self._waiting[space] = now  # a new space queues last; a known one keeps its place
            if next(iter(self._waiting)) != space:
                raise LaneBusyError(f"the {self.name} lane serves another space first")
            try:
                worker = self._idle.get_nowait()
            except queue.Empty:
                raise LaneBusyError(f"the {self.name} lane is busy") from None
            del self._waiting[space]
            return worker

    def run(self, space: str, job: MergeJob, *, wait: bool = True) -> MergeOutput:
        """Run a job on the next idle worker of this lane.

        With ``wait`` False, :class:`LaneBusyError` when no worker is idle or another
        space asked first (first come, first served among the spaces that keep asking).
        """
        worker = self._take(space, wait)
        key = id(worker)
        self.busy_since[key] = (space, time.monotonic())
        healthy = True
        try:
            return worker.run(job, self.timeout)
        except MergeBudgetError:
            healthy = False
            raise
        finally:
            self.busy_since.pop(key, None)
            if healthy and worker.alive:
                self._idle.put(worker)
            else:
                worker.kill()
                self._idle.put(self._spawn())  # started lazily, by its first job

    def stuck(self, after_s: float) -> list[tuple[str, float]]:
        """(space, seconds) of the merges running for longer than ``after_s``."""
        now = time.monotonic()
        return [
            (space, now - since)
            for space, since in list(self.busy_since.values())
            if now - since > after_s
        ]

    def close(self) -> None:
        """Stop every idle process (a running one ends with its job's pipe)."""
        while True:
            try:
                worker = self._idle.get_nowait()
            except queue.Empty:
                return
            worker.close()


class MergePool:
    """Where merges run: worker processes in two lanes, or the calling thread.

    Light merges run on ``processes`` workers; a merge whose largest grid has more than
    ``heavy_cells`` cells (or whose space's last merge took longer than
    ``heavy_seconds``) runs on one worker of its own, first come first served among the
    spaces waiting for it, so a long merge in one space never waits in front of another
    space's short one. A light merge that runs longer than ``light_slice_s`` is stopped
    and is to be run again on the heavy lane. Every merge has the time and memory budget
    of ``budget``; a worker that overruns is killed, and a fresh one replaces it.
    With ``processes`` 0 merges run in the calling thread, without budget.
    """

    def __init__(
        self,
        processes: int,
        *,
        niceness: int = 10,
        budget: WorkerBudget | None = None,
        heavy_cells: int = 1_000_000,
        heavy_seconds: float = 2.0,
        light_slice_s: float = 10.0,
    ) -> None:
        self.processes = processes
        self.budget = budget or WorkerBudget(niceness=niceness)
        self.heavy_cells = heavy_cells
        self.heavy_seconds = heavy_seconds
        self.ready = processes == 0
        self.problem: str | None = None
        slice_s = min(light_slice_s, self.budget.timeout_s)
        self._light = _Lane("light", processes, self.budget, slice_s) if processes else None
        self._heavy = _Lane("heavy", 1, self.budget, self.budget.timeout_s) if processes else None

    @property
    def memory_ceiling(self) -> int:
        """The most a merge may take (the workers' hard ``RLIMIT_AS``), bytes; 0 when
        merges run without a memory limit (no ceiling, or in the calling thread)."""
        return self.budget.memory_bytes if self.processes > 0 else 0

    def start(self) -> None:
        """Start the workers and wait until they imported the engine (blocking)."""
        if self._light is None or self._heavy is None:
            return
        self._light.start()
        self._heavy.start()
        self.ready = True

    def run(self, job: MergeJob, *, heavy: bool = False) -> MergeOutput:
        """Run one merge and wait for it (call from a worker thread, not the event loop).

        Raises
        ------
        LaneBusyError
            ``heavy`` and the heavy lane is busy or serves another space first.
        MergeBudgetError
            The merge overran its budget (or its worker died); the worker was replaced.
        MergeFailedError
            The merge raised in the worker.
        """
        if self._light is None or self._heavy is None:
            return merge_job.run_merge(job)
        lane = self._heavy if heavy else self._light
        if heavy and job.stop_after_s is None:
            # stop starting pair searches well before the kill, so that a long first
            # merge keeps what it matched and goes on at the next attempt
            job = dataclasses.replace(job, stop_after_s=_SOFT_STOP * self.budget.timeout_s)
        try:
            output = lane.run(job.space, job, wait=not heavy)
        except MergeBudgetError as exc:
            if exc.kind != "slice":
                self.problem = f"last merge of space {job.space!r} stopped: {exc}"
            raise
        self.problem = None
        return output

    def stuck(self) -> list[tuple[str, float]]:
        """Merges running for longer than 1.5 times their budget plus 1 s: (space, s)."""
        lanes = [lane for lane in (self._light, self._heavy) if lane is not None]
        limit = 1.5 * self.budget.timeout_s + 1.0
        return [item for lane in lanes for item in lane.stuck(limit)]

    def close(self) -> None:
        """Stop the workers without waiting for a running merge."""
        for lane in (self._light, self._heavy):
            if lane is not None:
                lane.close()
