"""Versioned storage schema: an explicit, ordered list of migrations and the table that
records which ones ran.

Why not alembic: the schema is seven small tables; every service process runs the
migrations at start-up, possibly several at once against one PostgreSQL, so they must run
under a lock inside one transaction, and tests place the tables in a throw-away PostgreSQL schema. A
short ordered list of functions, each applied in the same transaction that records it,
does all of that in one page, with no ini file or env.py to keep in step.

Rule: a migration, once released, never changes. A change to ``tables.py`` comes with a
new migration; tests/service/test_storage.py checks that the migrated database matches
``tables.py``.
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass

from sqlalchemy import (
    BigInteger,
    Boolean,
    Column,
    Connection,
    Double,
    Engine,
    ForeignKey,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Table,
    select,
    text,
)

from service.storage.tables import schema_migrations

__all__ = ["MIGRATIONS", "Migration", "applied_version", "migrate"]


@dataclass(frozen=True)
class Migration:
    """One step of the schema: ``apply`` runs inside the migration transaction."""

    version: int
    description: str
    apply: Callable[[Connection], None]


def _create_v1(conn: Connection) -> None:
    # Frozen copy of the version-1 tables (do not edit: add a migration instead).
    meta = MetaData()
    Table(
        "topomerge_spaces",
        meta,
        Column("name", String(64), primary_key=True),
        Column("revision", BigInteger, nullable=False),
        Column("merged_version", BigInteger, nullable=True),
        Column("merged_etag", String(80), nullable=True),
        Column("created_at", Double, nullable=False),
        Column("updated_at", Double, nullable=False),
    )
    Table(
        "topomerge_robot_maps",
        meta,
        Column(
            "space",
            String(64),
            ForeignKey("topomerge_spaces.name", ondelete="CASCADE"),
            primary_key=True,
        ),
        Column("robot_id", String(64), primary_key=True),
        Column("seq", BigInteger, nullable=False),
        Column("revision", BigInteger, nullable=False),
        Column("sha256", String(64), nullable=False),
        Column("body", LargeBinary, nullable=False),
        Column("stamp", Double, nullable=False),
        Column("received_at", Double, nullable=False),
        Column("node_count", Integer, nullable=False),
        Column("link_count", Integer, nullable=False),
        Column("has_grid", Boolean, nullable=False),
    )
    Table(
        "topomerge_merged_maps",
        meta,
        Column(
            "space",
            String(64),
            ForeignKey("topomerge_spaces.name", ondelete="CASCADE"),
            primary_key=True,
        ),
        Column("version", BigInteger, primary_key=True, autoincrement=False),
        Column("etag", String(80), nullable=False),
        Column("stamp", Double, nullable=False),
        Column("merge_seconds", Double, nullable=False),
        Column("merged", LargeBinary, nullable=False),
        Column("grid", LargeBinary, nullable=True),
        Column("poses", LargeBinary, nullable=False),
    )
    meta.create_all(conn)


def _create_v2(conn: Connection) -> None:
    # Frozen copy of the version-2 tables (do not edit: add a migration instead).
    meta = MetaData()
    Table("topomerge_spaces", meta, Column("name", String(64), primary_key=True))
    Table(
        "topomerge_merge_jobs",
        meta,
        Column(
            "space",
            String(64),
            ForeignKey("topomerge_spaces.name", ondelete="CASCADE"),
            primary_key=True,
        ),
        Column("worker", String(120), nullable=True),
        Column("last_worker", String(120), nullable=True),
        Column("lease_until", Double, nullable=True),
        Column("claimed_revision", BigInteger, nullable=True),
        Column("attempts", Integer, nullable=False),
        Column("last_error", String(300), nullable=True),
        Column("updated_at", Double, nullable=False),
    )
    Table(
        "topomerge_pair_matches",
        meta,
        Column("digest_a", String(64), primary_key=True),
        Column("digest_b", String(64), primary_key=True),
        Column("fingerprint", String(64), primary_key=True),
        Column("value", LargeBinary, nullable=False),
        Column("created_at", Double, nullable=False),
    )
    meta.tables["topomerge_merge_jobs"].create(conn)
    meta.tables["topomerge_pair_matches"].create(conn)


def _create_v3(conn: Connection) -> None:
    # Frozen copy of the version-3 table (do not edit: add a migration instead).
    meta = MetaData()
    Table("topomerge_spaces", meta, Column("name", String(64), primary_key=True))
    Table(
        "topomerge_pair_latest",
        meta,
        Column(
            "space",
            String(64),
            ForeignKey("topomerge_spaces.name", ondelete="CASCADE"),
            primary_key=True,
        ),
        Column("robot_a", String(64), primary_key=True),
        Column("robot_b", String(64), primary_key=True),
        Column("fingerprint", String(64), primary_key=True),
        Column("digest_a", String(64), nullable=False),
        Column("digest_b", String(64), nullable=False),
        Column("updated_at", Double, nullable=False),
    )
    meta.tables["topomerge_pair_latest"].create(conn)


MIGRATIONS: tuple[Migration, ...] = (
    Migration(1, "spaces, robot maps and merged versions", _create_v1),
    Migration(2, "merge jobs (leases of merge workers) and shared pairwise results", _create_v2),
    Migration(3, "each pair of robots' latest shared result in a space", _create_v3),
)
"""Every migration, oldest first; versions are 1, 2, 3, ... without gaps."""

# Key of the PostgreSQL advisory lock that serialises migrations (any fixed 64-bit number).
_MIGRATION_LOCK_KEY = zlib.crc32(b"topomerge/migrations")


def applied_version(conn: Connection) -> int | None:
    """The highest applied migration, or None when the schema table does not exist."""
    if not conn.dialect.has_table(conn, schema_migrations.name):
        return None
    version = conn.execute(
        select(schema_migrations.c.version).order_by(schema_migrations.c.version.desc()).limit(1)
    ).scalar()
    return int(version) if version is not None else 0


def migrate(engine: Engine, *, schema: str | None = None) -> int:
    """Bring the database up to the newest migration; safe to run from many processes.

    Parameters
    ----------
    engine : Engine
        SQLite or PostgreSQL. On SQLite the transaction starts with ``BEGIN IMMEDIATE``
        (the engine's ``begin`` hook, see engine.py); on PostgreSQL it takes an advisory
        transaction lock first.
    schema : str, optional
        PostgreSQL schema to create when missing (the engine's search_path names it).

    Returns
    -------
    int
        The schema version after migrating.

    Raises
    ------
    RuntimeError
        When the database holds a newer schema than this code knows.
    """
    with engine.execution_options(topomerge_write=True).begin() as conn:
        if conn.dialect.name == "postgresql":
            conn.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": _MIGRATION_LOCK_KEY})
            if schema is not None:
                conn.execute(text(f'CREATE SCHEMA IF NOT EXISTS "{schema}"'))
        current = applied_version(conn)
        if current is None:
            schema_migrations.create(conn)
            current = 0
        newest = MIGRATIONS[-1].version
        if current > newest:
            raise RuntimeError(
                f"the database schema is at version {current}, newer than this service "
                f"knows ({newest}); upgrade topomerge"
            )
        for migration in MIGRATIONS:
            if migration.version <= current:
                continue
            migration.apply(conn)
            conn.execute(
                schema_migrations.insert().values(
                    version=migration.version,
                    description=migration.description,
                    applied_at=time.time(),
                )
            )
            current = migration.version
        return current
