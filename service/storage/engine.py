"""SQLAlchemy engines for SQLite (WAL, one writer at a time) and PostgreSQL."""

from __future__ import annotations

import re
from typing import Any, Literal

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url

__all__ = ["create_storage_engine"]

_PG_SCHEMA = re.compile(r"^[a-z_][a-z0-9_]{0,62}$")


def create_storage_engine(
    url: str,
    *,
    schema: str | None = None,
    sqlite_synchronous: Literal["FULL", "NORMAL"] = "FULL",
    pool_size: int = 10,
    lock_timeout: float = 30.0,
) -> Engine:
    """Open an engine on SQLite or PostgreSQL, set up for the service.

    SQLite gets WAL mode (readers never block the writer), ``synchronous`` as given, a
    busy timeout of ``lock_timeout`` and foreign keys; transactions begin ``DEFERRED`` for reads and
    ``IMMEDIATE`` for connections with the ``topomerge_write`` execution option, so two
    writers queue instead of failing with "database is locked" on lock upgrade.

    PostgreSQL connections get ``search_path`` set to ``schema`` when one is given.

    Parameters
    ----------
    url : str
        SQLAlchemy URL (``sqlite:///path`` or ``postgresql+psycopg://...``).
    schema : str, optional
        PostgreSQL schema for the tables.
    sqlite_synchronous : {"FULL", "NORMAL"}
        FULL fsyncs every commit (survives power loss); both survive ``kill -9``.
    pool_size : int
        Connections kept open.
    lock_timeout : float
        Longest wait for SQLite's writer lock, and for a free pooled connection, s.

    Returns
    -------
    Engine
    """
    parsed = make_url(url)
    backend = parsed.get_backend_name()
    if backend == "sqlite":
        if parsed.database in (None, "", ":memory:"):
            raise ValueError("SQLite storage needs a file path (an in-memory database is lost)")
        engine = create_engine(
            parsed,
            connect_args={"timeout": lock_timeout, "check_same_thread": False},
            pool_size=pool_size,
            max_overflow=2 * pool_size,
            pool_timeout=lock_timeout,
        )
        _configure_sqlite(engine, sqlite_synchronous, lock_timeout)
        return engine
    if backend == "postgresql":
        connect_args: dict[str, Any] = {}
        if schema is not None:
            if not _PG_SCHEMA.match(schema):
                raise ValueError(f"invalid PostgreSQL schema name {schema!r}")
            connect_args["options"] = f"-csearch_path={schema}"
        return create_engine(
            parsed,
            connect_args=connect_args,
            pool_size=pool_size,
            max_overflow=2 * pool_size,
            pool_timeout=lock_timeout,
            pool_pre_ping=True,
        )
    raise ValueError(f"unsupported database {backend!r}: use sqlite or postgresql")


def _configure_sqlite(engine: Engine, synchronous: str, lock_timeout: float) -> None:
    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, _record: Any) -> None:
        # pysqlite's own transaction handling is switched off; the "begin" hook below
        # emits BEGIN itself (SQLAlchemy's documented recipe for SQLite locking).
        dbapi_conn.isolation_level = None
        cursor = dbapi_conn.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute(f"PRAGMA synchronous={synchronous}")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute(f"PRAGMA busy_timeout={round(lock_timeout * 1000)}")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Any) -> None:
        immediate = conn.get_execution_options().get("topomerge_write", False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")
