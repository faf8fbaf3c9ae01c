"""Data access: every query the service runs, on SQLite or PostgreSQL, in one class."""

from __future__ import annotations

import collections
import contextlib
import threading
import time
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Connection, Engine, delete, func, insert, select, text, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.exc import OperationalError
from sqlalchemy.exc import TimeoutError as SQLAlchemyTimeoutError

from schemas import MAX_ROBOTS_PER_SPACE
from service.errors import (
    ConflictError,
    NotFoundError,
    StorageBusyError,
    StorageUnavailableError,
)
from service.storage.migrations import applied_version, migrate
from service.storage.tables import merged_maps, robot_maps, spaces

__all__ = [
    "MergeInputs",
    "MergedRow",
    "PutResult",
    "RobotRow",
    "SpaceRow",
    "Store",
    "StoredMap",
]

# First half of the PostgreSQL advisory lock key of a space's merge (pg_try_advisory_lock
# takes two int4 keys); the second half is a CRC of schema and space.
_MERGE_LOCK_CLASS = zlib.crc32(b"topomerge/merge") - 2**31


@dataclass(frozen=True)
class SpaceRow:
    """A space and where its merge stands."""

    name: str
    revision: int
    merged_version: int | None
    merged_etag: str | None
    robots: int = 0


@dataclass(frozen=True)
class StoredMap:
    """A robot map as it is stored: canonical JSON, compressed."""

    robot_id: str
    seq: int
    sha256: str
    body: bytes
    """zlib-compressed canonical JSON of the RobotMap."""


@dataclass(frozen=True)
class RobotRow:
    """A robot's stored snapshot, without its body."""

    robot_id: str
    seq: int
    revision: int
    sha256: str
    stamp: float
    received_at: float
    node_count: int
    link_count: int
    has_grid: bool


@dataclass(frozen=True)
class PutResult:
    """What :meth:`Store.put_robot_map` did."""

    seq: int
    revision: int
    """The space revision at which this snapshot was stored."""
    sha256: str
    duplicate: bool


@dataclass(frozen=True)
class MergeInputs:
    """Everything one merge needs, read in one transaction."""

    space: str
    revision: int
    merged_version: int | None
    maps: tuple[StoredMap, ...]
    previous: bytes | None
    """zlib of the latest merged map's JSON, for the engine's warm start."""


@dataclass(frozen=True)
class MergedRow:
    """One stored merged version (blobs zlib-compressed JSON)."""

    space: str
    version: int
    etag: str
    stamp: float
    merge_seconds: float
    merged: bytes
    grid: bytes | None
    poses: bytes


class Store:
    """The service's database, behind plain methods; thread-safe.

    Parameters
    ----------
    engine : Engine
        From :func:`service.storage.create_storage_engine`.
    schema : str, optional
        The PostgreSQL schema the engine's search_path names (part of the lock keys).
    keep_versions : int
        Merged versions kept per space; older ones are deleted when a new one is saved.
    lock_timeout : float
        Longest a write waits for this process's writer queue (SQLite), s; then
        :class:`StorageBusyError` (503 with Retry-After).
    """

    def __init__(
        self,
        engine: Engine,
        *,
        schema: str | None = None,
        keep_versions: int = 10,
        lock_timeout: float = 30.0,
    ):
        self.engine = engine
        self.lock_timeout = lock_timeout
        self._failures: collections.deque[tuple[float, str]] = collections.deque(maxlen=64)
        self._writer = engine.execution_options(topomerge_write=True)
        self.schema = schema
        self.keep_versions = keep_versions
        self.dialect = engine.dialect.name
        self._local_locks: dict[str, threading.Lock] = {}
        self._local_locks_guard = threading.Lock()
        # SQLite has one writer at a time, and a writer that finds the database locked
        # polls with growing sleeps (up to 100 ms each), so queued writers wait far
        # longer than the lock is held. Queue this process's writers on a Python lock
        # instead: each BEGIN IMMEDIATE then finds the database free (only writers of
        # other processes can still make it wait).
        self._sqlite_writer = threading.Lock() if self.dialect == "sqlite" else None

    # -- schema and health ------------------------------------------------------------

    def migrate(self) -> int:
        """Apply pending migrations; returns the schema version."""
        return migrate(self.engine, schema=self.schema)

    def schema_version(self) -> int | None:
        """The applied schema version (raises StorageUnavailableError when unreachable)."""
        with self._read() as conn:
            return applied_version(conn)

    def recent_write_failures(self, within: float = 60.0) -> list[str]:
        """What went wrong with the writes that failed in the last ``within`` seconds."""
        now = time.monotonic()
        return [what for at, what in list(self._failures) if now - at <= within]

    def dispose(self) -> None:
        """Close every pooled connection."""
        self.engine.dispose()

    # -- spaces -----------------------------------------------------------------------

    def list_spaces(self) -> list[SpaceRow]:
        """Every space with its robot count, by name."""
        counts = (
            select(robot_maps.c.space, func.count().label("robots"))
            .group_by(robot_maps.c.space)
            .subquery()
        )
        query = (
            select(
                spaces.c.name,
                spaces.c.revision,
                spaces.c.merged_version,
                spaces.c.merged_etag,
                func.coalesce(counts.c.robots, 0),
            )
            .select_from(spaces.outerjoin(counts, counts.c.space == spaces.c.name))
            .order_by(spaces.c.name)
        )
        with self._read() as conn:
            return [
                SpaceRow(r[0], int(r[1]), _opt_int(r[2]), r[3], int(r[4]))
                for r in conn.execute(query)
            ]

    def space(self, space: str) -> SpaceRow | None:
        """One space's revision and merged head, or None when it does not exist."""
        query = select(
            spaces.c.name, spaces.c.revision, spaces.c.merged_version, spaces.c.merged_etag
        ).where(spaces.c.name == space)
        with self._read() as conn:
            row = conn.execute(query).first()
        if row is None:
            return None
        return SpaceRow(row[0], int(row[1]), _opt_int(row[2]), row[3])

    def dirty_spaces(self) -> list[str]:
        """Spaces whose latest revision has not been merged yet."""
        query = select(spaces.c.name).where(
            (spaces.c.merged_version.is_(None)) | (spaces.c.merged_version < spaces.c.revision)
        )
        with self._read() as conn:
            return [r[0] for r in conn.execute(query)]

    # -- robot maps -------------------------------------------------------------------

    def put_robot_map(
        self,
        space: str,
        robot_id: str,
        *,
        seq: int,
        sha256: str,
        body: bytes,
        stamp: float,
        node_count: int,
        link_count: int,
        has_grid: bool,
    ) -> PutResult:
        """Store a snapshot as the robot's latest, unless it is older or conflicting.

        The space row is locked for the transaction (``FOR UPDATE`` on PostgreSQL, the
        database write lock on SQLite), so the revision it bumps orders every change.

        Raises
        ------
        ConflictError
            When ``seq`` is older than the stored one, when it equals it with a different
            body, or when the space already holds ``MAX_ROBOTS_PER_SPACE`` robots.
        """
        now = time.time()
        with self._write() as conn:
            self._ensure_space(conn, space, now)
            revision = int(
                conn.execute(
                    select(spaces.c.revision).where(spaces.c.name == space).with_for_update()
                ).scalar_one()
            )
            current = conn.execute(
                select(robot_maps.c.seq, robot_maps.c.sha256, robot_maps.c.revision).where(
                    (robot_maps.c.space == space) & (robot_maps.c.robot_id == robot_id)
                )
            ).first()
            if current is not None:
                stored_seq, stored_sha, stored_revision = int(current[0]), current[1], current[2]
                if seq < stored_seq:
                    raise ConflictError(
                        f"seq {seq} is older than the stored seq {stored_seq} of robot "
                        f"{robot_id!r}; post a snapshot with seq > {stored_seq}"
                    )
                if seq == stored_seq:
                    if sha256 == stored_sha:
                        return PutResult(seq, int(stored_revision), sha256, duplicate=True)
                    raise ConflictError(
                        f"seq {seq} of robot {robot_id!r} is already stored with a different "
                        f"body; a changed map needs seq > {stored_seq}"
                    )
            else:
                count = conn.execute(
                    select(func.count()).where(robot_maps.c.space == space)
                ).scalar_one()
                if count >= MAX_ROBOTS_PER_SPACE:
                    raise ConflictError(
                        f"space {space!r} already holds {count} robots, the limit "
                        f"(MAX_ROBOTS_PER_SPACE = {MAX_ROBOTS_PER_SPACE})"
                    )
            revision += 1
            values: dict[str, Any] = {
                "seq": seq,
                "revision": revision,
                "sha256": sha256,
                "body": body,
                "stamp": stamp,
                "received_at": now,
                "node_count": node_count,
                "link_count": link_count,
                "has_grid": has_grid,
            }
            if current is None:
                conn.execute(insert(robot_maps).values(space=space, robot_id=robot_id, **values))
            else:
                conn.execute(
                    update(robot_maps)
                    .where((robot_maps.c.space == space) & (robot_maps.c.robot_id == robot_id))
                    .values(**values)
                )
            conn.execute(
                update(spaces)
                .where(spaces.c.name == space)
                .values(revision=revision, updated_at=now)
            )
        return PutResult(seq, revision, sha256, duplicate=False)

    def robots(self, space: str) -> list[RobotRow] | None:
        """Every robot of a space (no bodies), by id; None when the space does not exist."""
        query = (
            select(
                robot_maps.c.robot_id,
                robot_maps.c.seq,
                robot_maps.c.revision,
                robot_maps.c.sha256,
                robot_maps.c.stamp,
                robot_maps.c.received_at,
                robot_maps.c.node_count,
                robot_maps.c.link_count,
                robot_maps.c.has_grid,
            )
            .where(robot_maps.c.space == space)
            .order_by(robot_maps.c.robot_id)
        )
        with self._read() as conn:
            exists = conn.execute(select(spaces.c.name).where(spaces.c.name == space)).first()
            if exists is None:
                return None
            return [
                RobotRow(
                    r[0],
                    int(r[1]),
                    int(r[2]),
                    r[3],
                    float(r[4]),
                    float(r[5]),
                    int(r[6]),
                    int(r[7]),
                    bool(r[8]),
                )
                for r in conn.execute(query)
            ]

    def robot_map(self, space: str, robot_id: str) -> StoredMap | None:
        """A robot's latest stored snapshot, or None."""
        query = select(robot_maps.c.seq, robot_maps.c.sha256, robot_maps.c.body).where(
            (robot_maps.c.space == space) & (robot_maps.c.robot_id == robot_id)
        )
        with self._read() as conn:
            row = conn.execute(query).first()
        if row is None:
            return None
        return StoredMap(robot_id, int(row[0]), row[1], bytes(row[2]))

    def robot_maps(self, space: str) -> list[StoredMap]:
        """Every robot's latest snapshot in a space, by robot id."""
        with self._read() as conn:
            return self._maps(conn, space)

    def delete_robot(self, space: str, robot_id: str) -> int:
        """Delete a robot's map; returns the new space revision.

        Raises
        ------
        NotFoundError
            When the space or the robot does not exist.
        """
        now = time.time()
        with self._write() as conn:
            revision = conn.execute(
                select(spaces.c.revision).where(spaces.c.name == space).with_for_update()
            ).scalar()
            if revision is None:
                raise NotFoundError(f"space {space!r} does not exist")
            deleted = conn.execute(
                delete(robot_maps).where(
                    (robot_maps.c.space == space) & (robot_maps.c.robot_id == robot_id)
                )
            ).rowcount
            if not deleted:
                raise NotFoundError(f"robot {robot_id!r} has no map in space {space!r}")
            new_revision = int(revision) + 1
            conn.execute(
                update(spaces)
                .where(spaces.c.name == space)
                .values(revision=new_revision, updated_at=now)
            )
        return new_revision

    # -- merging ----------------------------------------------------------------------

    @contextlib.contextmanager
    def merge_lock(self, space: str) -> Iterator[bool]:
        """Try to become the one merger of a space; yields whether it succeeded.

        PostgreSQL: a session advisory lock (``pg_try_advisory_lock``) on a connection held
        for the block, so every process sharing the database merges a space one at a time,
        and a crashed holder's lock goes with its connection. SQLite: a lock inside this
        process only (several processes on one SQLite file may both merge a revision;
        :meth:`save_merged` keeps the first result).
        """
        if self.dialect != "postgresql":
            with self._local_locks_guard:
                lock = self._local_locks.setdefault(space, threading.Lock())
            acquired = lock.acquire(blocking=False)
            try:
                yield acquired
            finally:
                if acquired:
                    lock.release()
            return
        key = zlib.crc32(f"{self.schema or ''}/{space}".encode()) - 2**31
        with self._connect() as conn:
            got = bool(
                conn.execute(
                    text("SELECT pg_try_advisory_lock(:a, :b)"),
                    {"a": _MERGE_LOCK_CLASS, "b": key},
                ).scalar()
            )
            conn.commit()
            try:
                yield got
            finally:
                if got:
                    conn.execute(
                        text("SELECT pg_advisory_unlock(:a, :b)"),
                        {"a": _MERGE_LOCK_CLASS, "b": key},
                    )
                    conn.commit()

    def merge_inputs(self, space: str) -> MergeInputs | None:
        """The space's revision, its maps and the latest merged map; None if no space.

        The revision is read before the maps, so the maps include at least every change
        up to that revision (each change commits before the next revision is handed out).
        """
        with self._read() as conn:
            row = conn.execute(
                select(spaces.c.revision, spaces.c.merged_version).where(spaces.c.name == space)
            ).first()
            if row is None:
                return None
            revision, merged_version = int(row[0]), _opt_int(row[1])
            maps = self._maps(conn, space)
            previous = None
            if merged_version is not None:
                previous = conn.execute(
                    select(merged_maps.c.merged).where(
                        (merged_maps.c.space == space) & (merged_maps.c.version == merged_version)
                    )
                ).scalar()
        return MergeInputs(
            space,
            revision,
            merged_version,
            tuple(maps),
            bytes(previous) if previous is not None else None,
        )

    def save_merged(self, row: MergedRow) -> bool:
        """Store a merged version and make it the space's head if it is newer.

        Returns False (and changes nothing) when that version is already stored or a
        newer one is the head; older versions beyond ``keep_versions`` are deleted.
        """
        with self._write() as conn:
            head = conn.execute(
                select(spaces.c.merged_version).where(spaces.c.name == row.space).with_for_update()
            ).first()
            if head is None:
                return False
            if head[0] is not None and int(head[0]) >= row.version:
                return False
            conn.execute(
                self._insert_ignore(merged_maps).values(
                    space=row.space,
                    version=row.version,
                    etag=row.etag,
                    stamp=row.stamp,
                    merge_seconds=row.merge_seconds,
                    merged=row.merged,
                    grid=row.grid,
                    poses=row.poses,
                )
            )
            conn.execute(
                update(spaces)
                .where(spaces.c.name == row.space)
                .values(merged_version=row.version, merged_etag=row.etag)
            )
            keep = (
                select(merged_maps.c.version)
                .where(merged_maps.c.space == row.space)
                .order_by(merged_maps.c.version.desc())
                .limit(self.keep_versions)
                .subquery()
            )
            conn.execute(
                delete(merged_maps).where(
                    (merged_maps.c.space == row.space)
                    & merged_maps.c.version.not_in(select(keep.c.version))
                )
            )
        return True

    def merged(self, space: str, version: int) -> MergedRow | None:
        """One stored merged version, or None."""
        query = select(
            merged_maps.c.etag,
            merged_maps.c.stamp,
            merged_maps.c.merge_seconds,
            merged_maps.c.merged,
            merged_maps.c.grid,
            merged_maps.c.poses,
        ).where((merged_maps.c.space == space) & (merged_maps.c.version == version))
        with self._read() as conn:
            row = conn.execute(query).first()
        if row is None:
            return None
        return MergedRow(
            space,
            version,
            row[0],
            float(row[1]),
            float(row[2]),
            bytes(row[3]),
            bytes(row[4]) if row[4] is not None else None,
            bytes(row[5]),
        )

    def merged_versions(self, space: str) -> list[int]:
        """The stored merged versions of a space, oldest first."""
        query = (
            select(merged_maps.c.version)
            .where(merged_maps.c.space == space)
            .order_by(merged_maps.c.version)
        )
        with self._read() as conn:
            return [int(r[0]) for r in conn.execute(query)]

    # -- for the other data-access modules (jobs.py, pairs.py) --------------------------

    @contextlib.contextmanager
    def write_transaction(self) -> Iterator[Connection]:
        """One write transaction (this process's writer queue on SQLite, storage errors
        as :class:`StorageBusyError` / :class:`StorageUnavailableError`)."""
        with self._write() as conn:
            yield conn

    @contextlib.contextmanager
    def read_transaction(self) -> Iterator[Connection]:
        """One read-only transaction, rolled back at the end."""
        with self._read() as conn:
            yield conn

    def insert_ignore(self, table: Any) -> Any:
        """``INSERT ... ON CONFLICT DO NOTHING`` for this dialect."""
        return self._insert_ignore(table)

    def upsert(self, table: Any, keys: Sequence[str], columns: Sequence[str]) -> Any:
        """``INSERT ... ON CONFLICT (keys) DO UPDATE SET columns = excluded.columns`` for
        this dialect (for ``execute(statement, rows)``)."""
        statement: Any = (
            postgresql.insert(table) if self.dialect == "postgresql" else sqlite.insert(table)
        )
        return statement.on_conflict_do_update(
            index_elements=list(keys), set_={c: statement.excluded[c] for c in columns}
        )

    # -- helpers ----------------------------------------------------------------------

    def _maps(self, conn: Connection, space: str) -> list[StoredMap]:
        query = (
            select(robot_maps.c.robot_id, robot_maps.c.seq, robot_maps.c.sha256, robot_maps.c.body)
            .where(robot_maps.c.space == space)
            .order_by(robot_maps.c.robot_id)
        )
        return [StoredMap(r[0], int(r[1]), r[2], bytes(r[3])) for r in conn.execute(query)]

    def _ensure_space(self, conn: Connection, space: str, now: float) -> None:
        conn.execute(
            self._insert_ignore(spaces).values(
                name=space, revision=0, merged_version=None, created_at=now, updated_at=now
            )
        )

    def _insert_ignore(self, table: Any) -> Any:
        if self.dialect == "postgresql":
            return postgresql.insert(table).on_conflict_do_nothing()
        return sqlite.insert(table).on_conflict_do_nothing()

    @contextlib.contextmanager
    def _read(self) -> Iterator[Connection]:
        with self._unavailable_as_error(), self.engine.connect() as conn:
            yield conn
            conn.rollback()

    @contextlib.contextmanager
    def _write(self) -> Iterator[Connection]:
        queue = self._sqlite_writer
        if queue is not None and not queue.acquire(timeout=self.lock_timeout):
            self._failures.append((time.monotonic(), "the writer queue stayed busy"))
            raise StorageBusyError(
                f"the database's writer queue stayed busy for {self.lock_timeout:g} s "
                "(half of TOPOMERGE_DATABASE_LOCK_TIMEOUT_S); retry shortly"
            )
        try:
            with self._unavailable_as_error(write=True), self._writer.begin() as conn:
                yield conn
        finally:
            if queue is not None:
                queue.release()

    @contextlib.contextmanager
    def _connect(self) -> Iterator[Connection]:
        with self._unavailable_as_error(), self.engine.connect() as conn:
            yield conn

    @contextlib.contextmanager
    def _unavailable_as_error(self, *, write: bool = False) -> Iterator[None]:
        try:
            yield
        except (OperationalError, SQLAlchemyTimeoutError) as exc:
            text = str(getattr(exc, "orig", None) or exc)
            if write:
                self._failures.append((time.monotonic(), text[:200]))
            if isinstance(exc, SQLAlchemyTimeoutError) or "locked" in text or "busy" in text:
                raise StorageBusyError(
                    f"the database stayed busy for {self.lock_timeout:g} s; retry shortly"
                ) from exc
            # connection refused, server gone, disk I/O: the client may retry later
            raise StorageUnavailableError(
                f"the database is unavailable ({type(getattr(exc, 'orig', exc)).__name__})"
            ) from exc


def _opt_int(value: Any) -> int | None:
    return None if value is None else int(value)
