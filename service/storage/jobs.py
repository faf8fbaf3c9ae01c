"""Merge jobs in the database: one row per space, claimed by a worker under a lease."""

from __future__ import annotations

import time
from dataclasses import dataclass

from sqlalchemy import ColumnElement, and_, case, or_, select, update

from service.storage.store import Store
from service.storage.tables import merge_jobs, spaces

__all__ = ["Claim", "JobQueue", "JobRow"]


@dataclass(frozen=True)
class Claim:
    """A space whose merge this worker holds until ``lease_until`` (unix time, s)."""

    space: str
    worker: str
    revision: int
    lease_until: float


@dataclass(frozen=True)
class JobRow:
    """One space's job as stored."""

    space: str
    worker: str | None
    lease_until: float | None
    claimed_revision: int | None
    attempts: int
    last_error: str | None


def _dirty() -> ColumnElement[bool]:
    return or_(spaces.c.merged_version.is_(None), spaces.c.merged_version < spaces.c.revision)


class JobQueue:
    """Claim, renew and release the merge of a space; safe from many processes.

    A space needs a merge while its merged version is behind its revision (``spaces``);
    the job row only says who merges it and until when. On PostgreSQL a claim picks the
    row with ``SELECT ... FOR UPDATE SKIP LOCKED`` (two workers never wait on each other's
    rows), then sets the lease; on SQLite the transaction holds the database's writer
    lock (``BEGIN IMMEDIATE``) and the ``UPDATE ... WHERE`` guard on the lease does the
    rest. A worker that dies stops renewing: its lease runs out and another worker claims
    the space again. The lease is wall-clock time of the database's clients, so their
    clocks must agree to well within a lease.

    Parameters
    ----------
    store : Store
    """

    def __init__(self, store: Store) -> None:
        self.store = store

    def enqueue_dirty(self, now: float | None = None) -> int:
        """Give every space behind its revision a job row (free); returns rows added."""
        stamp = time.time() if now is None else now
        with self.store.write_transaction() as conn:
            missing = select(spaces.c.name).where(
                _dirty()
                & ~select(merge_jobs.c.space).where(merge_jobs.c.space == spaces.c.name).exists()
            )
            names = [r[0] for r in conn.execute(missing)]
            for name in names:
                conn.execute(
                    self.store.insert_ignore(merge_jobs).values(
                        space=name, worker=None, lease_until=None, attempts=0, updated_at=stamp
                    )
                )
        return len(names)

    def claim(
        self,
        worker: str,
        lease_s: float,
        now: float | None = None,
        *,
        affinity_s: float = 0.0,
    ) -> Claim | None:
        """Take the merge of one space that needs it and is free (or whose lease ran
        out): one this worker merged last first, then the oldest-touched; None when
        there is none.

        Parameters
        ----------
        worker : str
            This worker's id (unique per process).
        lease_s : float
            How long the claim lasts without :meth:`renew`, s.
        now : float, optional
            Unix time, s (tests).
        affinity_s : float, optional
            A space another worker merged last is left to that worker for this long
            after its last post, s: that worker holds the space's merge state and
            results in memory, so its merge is incremental where another process's would
            start cold (a busy or dead last worker delays the merge by at most this).
            0 (the default): any free worker takes any space.
        """
        stamp = time.time() if now is None else now
        free = or_(merge_jobs.c.lease_until.is_(None), merge_jobs.c.lease_until < stamp)
        mine = free
        if affinity_s > 0.0:
            mine = free & or_(
                merge_jobs.c.last_worker.is_(None),
                merge_jobs.c.last_worker == worker,
                spaces.c.updated_at < stamp - affinity_s,
            )
        query = (
            select(merge_jobs.c.space, spaces.c.revision)
            .select_from(merge_jobs.join(spaces, spaces.c.name == merge_jobs.c.space))
            .where(_dirty() & mine)
            # the space this worker merged last first (its parsed maps and pair results
            # are in this process's caches), then the longest-waiting
            .order_by(
                case((merge_jobs.c.last_worker == worker, 0), else_=1),
                merge_jobs.c.updated_at,
                merge_jobs.c.space,
            )
            .limit(1)
        )
        if self.store.dialect == "postgresql":
            query = query.with_for_update(skip_locked=True, of=merge_jobs)
        with self.store.write_transaction() as conn:
            row = conn.execute(query).first()
            if row is None:
                return None
            space, revision = row[0], int(row[1])
            until = stamp + lease_s
            taken = conn.execute(
                update(merge_jobs)
                .where(and_(merge_jobs.c.space == space, free))
                .values(
                    worker=worker, lease_until=until, claimed_revision=revision, updated_at=stamp
                )
            ).rowcount
        return Claim(space, worker, revision, until) if taken == 1 else None

    def renew(self, claim: Claim, lease_s: float, now: float | None = None) -> Claim | None:
        """Extend a held lease; None when this worker no longer holds it."""
        stamp = time.time() if now is None else now
        until = stamp + lease_s
        with self.store.write_transaction() as conn:
            held = conn.execute(
                update(merge_jobs)
                .where((merge_jobs.c.space == claim.space) & (merge_jobs.c.worker == claim.worker))
                .values(lease_until=until)
            ).rowcount
        return Claim(claim.space, claim.worker, claim.revision, until) if held == 1 else None

    def release(
        self,
        claim: Claim,
        *,
        error: str | None = None,
        retry_after_s: float = 0.0,
        now: float | None = None,
    ) -> bool:
        """Give a claim back: free at once after a merge, or not before ``retry_after_s``
        after a failure (``error``, counted in ``attempts``). False when the lease was
        no longer this worker's."""
        stamp = time.time() if now is None else now
        values: dict[str, object] = {
            "worker": None,
            "last_worker": claim.worker,
            "lease_until": stamp + retry_after_s if retry_after_s > 0 else None,
            "updated_at": stamp,
        }
        if error is None:
            values.update(attempts=0, last_error=None)
        else:
            values.update(attempts=merge_jobs.c.attempts + 1, last_error=error[:300])
        with self.store.write_transaction() as conn:
            done = conn.execute(
                update(merge_jobs)
                .where((merge_jobs.c.space == claim.space) & (merge_jobs.c.worker == claim.worker))
                .values(**values)
            ).rowcount
        return done == 1

    def job(self, space: str) -> JobRow | None:
        """A space's job row, or None."""
        query = select(
            merge_jobs.c.space,
            merge_jobs.c.worker,
            merge_jobs.c.lease_until,
            merge_jobs.c.claimed_revision,
            merge_jobs.c.attempts,
            merge_jobs.c.last_error,
        ).where(merge_jobs.c.space == space)
        with self.store.read_transaction() as conn:
            row = conn.execute(query).first()
        if row is None:
            return None
        return JobRow(
            row[0],
            row[1],
            None if row[2] is None else float(row[2]),
            None if row[3] is None else int(row[3]),
            int(row[4]),
            row[5],
        )
