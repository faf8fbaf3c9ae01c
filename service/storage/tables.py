"""The current shape of the tables, for queries (migrations.py creates and alters them)."""

from __future__ import annotations

from sqlalchemy import (
    BigInteger,
    Boolean,
    Column,
    Double,
    ForeignKey,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Table,
)

__all__ = [
    "merge_jobs",
    "merged_maps",
    "metadata",
    "pair_latest",
    "pair_matches",
    "robot_maps",
    "schema_migrations",
    "spaces",
]

metadata = MetaData()

schema_migrations = Table(
    "topomerge_schema_migrations",
    metadata,
    Column("version", Integer, primary_key=True, autoincrement=False),
    Column("description", String(200), nullable=False),
    Column("applied_at", Double, nullable=False),
)

spaces = Table(
    "topomerge_spaces",
    metadata,
    Column("name", String(64), primary_key=True),
    # bumped by every accepted map and every deletion; a merged version is the revision
    # whose inputs it merged, so version >= r means "includes every change up to r"
    Column("revision", BigInteger, nullable=False),
    Column("merged_version", BigInteger, nullable=True),
    Column("merged_etag", String(80), nullable=True),
    Column("created_at", Double, nullable=False),
    Column("updated_at", Double, nullable=False),
)

robot_maps = Table(
    "topomerge_robot_maps",
    metadata,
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
    Column("body", LargeBinary, nullable=False),  # zlib of the canonical JSON
    Column("stamp", Double, nullable=False),
    Column("received_at", Double, nullable=False),
    Column("node_count", Integer, nullable=False),
    Column("link_count", Integer, nullable=False),
    Column("has_grid", Boolean, nullable=False),
)

merged_maps = Table(
    "topomerge_merged_maps",
    metadata,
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
    Column("merged", LargeBinary, nullable=False),  # zlib of MergedMap JSON
    Column("grid", LargeBinary, nullable=True),  # zlib of OccupancyGrid JSON
    Column("poses", LargeBinary, nullable=False),  # zlib of {robot_id: Pose2D} JSON
)

merge_jobs = Table(
    "topomerge_merge_jobs",
    metadata,
    # one row per space: at most one worker holds a space's merge at a time
    Column(
        "space",
        String(64),
        ForeignKey("topomerge_spaces.name", ondelete="CASCADE"),
        primary_key=True,
    ),
    Column("worker", String(120), nullable=True),  # who holds the lease, None when free
    # who merged it last: that worker's caches are warm, so it is offered the space first
    Column("last_worker", String(120), nullable=True),
    # unix time the lease ends; when free, the earliest time to try again (backoff)
    Column("lease_until", Double, nullable=True),
    Column("claimed_revision", BigInteger, nullable=True),
    Column("attempts", Integer, nullable=False),  # failed attempts in a row
    Column("last_error", String(300), nullable=True),
    Column("updated_at", Double, nullable=False),
)

pair_matches = Table(
    "topomerge_pair_matches",
    metadata,
    # one pair's engine result (pickled merging.CachedMatch), keyed by the two maps'
    # SHA-256 in the engine's order and a fingerprint of the engine's configuration
    Column("digest_a", String(64), primary_key=True),
    Column("digest_b", String(64), primary_key=True),
    Column("fingerprint", String(64), primary_key=True),
    Column("value", LargeBinary, nullable=False),
    Column("created_at", Double, nullable=False),
)

pair_latest = Table(
    "topomerge_pair_latest",
    metadata,
    # which stored result is a pair of robots' latest in a space: a merge process that
    # has not merged the space lately starts from it (the engine re-uses it when the new
    # maps changed nothing its decision reads, or re-verifies it at its last pose) instead
    # of matching the posting robot against every other robot again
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
