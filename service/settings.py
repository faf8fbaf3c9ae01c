"""Service settings from ``TOPOMERGE_*`` environment variables, and the cached accessor."""

from __future__ import annotations

import ipaddress
import json
import re
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any, Literal, Self

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from schemas.common import is_slug

__all__ = ["MIN_TOKEN_LENGTH", "Settings", "get_settings", "is_loopback"]

MIN_TOKEN_LENGTH = 16
"""Shorter bearer tokens are refused: they can be guessed."""

_PG_SCHEMA = re.compile(r"^[a-z_][a-z0-9_]{0,62}$")


def _split_list(value: Any) -> Any:
    """Accept a JSON list or a comma-separated string for list settings."""
    if isinstance(value, str):
        text = value.strip()
        if text.startswith("["):
            return json.loads(text)
        return [part.strip() for part in text.split(",") if part.strip()]
    return value


def _split_mapping(value: Any) -> Any:
    """Accept a JSON object or ``space/robot=token,...`` for the robot token setting."""
    if isinstance(value, str):
        text = value.strip()
        if text.startswith("{"):
            return json.loads(text)
        pairs: dict[str, str] = {}
        for part in filter(None, (p.strip() for p in text.split(","))):
            key, sep, token = part.partition("=")
            if not sep:
                raise ValueError(f"robot token entry {key!r} is not 'space/robot_id=token'")
            pairs[key.strip()] = token.strip()
        return pairs
    return value


def is_loopback(host: str) -> bool:
    """True when ``host`` names only the local machine (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class Settings(BaseSettings):
    """Everything the service can be told, each from ``TOPOMERGE_<NAME>``.

    List settings take JSON (``["a", "b"]``) or a comma-separated string; the robot tokens
    take JSON (``{"lab/r1": "token"}``) or ``lab/r1=token,lab/r2=token``.
    """

    model_config = SettingsConfigDict(env_prefix="TOPOMERGE_", extra="ignore")

    database_url: str | None = Field(
        default=None,
        description="SQLAlchemy URL, e.g. postgresql+psycopg://user@host/db; SQLite at "
        "db_path when unset.",
    )
    db_path: Path = Field(
        default=Path("topomerge.db"), description="SQLite file used when database_url is unset."
    )
    database_schema: str | None = Field(
        default=None,
        description="PostgreSQL schema to keep the tables in (created when missing).",
    )
    host: str = Field(default="127.0.0.1", description="Address `topomerge serve` binds.")
    port: int = Field(default=8000, ge=0, le=65535, description="Port `topomerge serve` binds.")
    admin_tokens: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="Bearer tokens that may do everything."
    )
    robot_tokens: Annotated[dict[str, str], NoDecode] = Field(
        default_factory=dict,
        description="'space/robot_id' to bearer token: that token writes only that robot.",
    )
    read_tokens: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="Bearer tokens that may only read."
    )
    require_read_token: bool = Field(
        default=False, description="When true, every read needs a token as well."
    )
    max_body_bytes: int = Field(
        default=64 * 1024 * 1024,
        ge=1024,
        description="Largest accepted request body, bytes (413 above).",
    )
    merge_debounce_s: float = Field(
        default=0.1, ge=0.0, le=60.0, description="Wait after a post before merging, s."
    )
    merge_processes: int = Field(
        default=1,
        ge=0,
        le=16,
        description="Worker processes for merges; 0 merges in a thread of the service.",
    )
    merge_niceness: int = Field(
        default=10,
        ge=0,
        le=19,
        description="How much lower the merge processes' CPU priority is (nice), so that "
        "requests stay fast while a long merge runs.",
    )
    merge_timeout_s: float = Field(
        default=60.0,
        gt=0.0,
        le=3600.0,
        description="Longest one merge may run in a worker process, s; the worker is then "
        "killed and the robot whose map is likeliest to blame is left out (needs "
        "merge_processes >= 1).",
    )
    merge_memory_mb: int = Field(
        default=1792,
        ge=0,
        description="Ceiling of each merge worker process's address space (its hard "
        "RLIMIT_AS), MiB. Each merge runs under a soft limit scaled by its grids "
        "(service.merge_budget: what the worker holds plus a fixed part and bytes per "
        "cell of the largest grids and of all grids), at most this; a robot whose grid "
        "takes the estimate over it is left out before the merge, its status naming the "
        "grid, its cells and the budget (a ceiling under the estimate of a merge without "
        "grids, 864 MiB, refuses nothing in advance). 0: no limit.",
    )
    merge_heavy_cells: int = Field(
        default=1_000_000,
        ge=1,
        description="A merge with a grid of more cells runs on the heavy-merge worker, so "
        "it never holds up other spaces' merges.",
    )
    merge_light_slice_s: float = Field(
        default=5.0,
        gt=0.0,
        description="A merge on the light workers that takes longer is stopped and run "
        "again on the heavy-merge worker, s.",
    )
    merge_robot_interval_s: float = Field(
        default=0.5,
        ge=0.0,
        le=60.0,
        description="Least time between merges triggered by one robot's posts, s (a robot "
        "posting faster is merged at this rate).",
    )
    merge_cache_mb: int = Field(
        default=128,
        ge=1,
        description="Parsed maps each merge worker keeps, MiB (plus a quarter of that each "
        "for grids' derived graphs and pairwise results).",
    )
    merge_in_api: bool = Field(
        default=True,
        description="Merge in this API process (the built-in worker). False for API-only "
        "replicas: `topomerge worker` processes merge instead (`serve --no-worker`).",
    )
    share_pair_results: bool | None = Field(
        default=None,
        description="Store pairwise match results in the database so that any process "
        "reuses them; unset: on with PostgreSQL, off with SQLite.",
    )
    worker_lease_s: float = Field(
        default=15.0,
        gt=0.0,
        le=3600.0,
        description="Lease of a `topomerge worker` on a space's merge, s (renewed every "
        "third of it); a dead worker's space is claimed again after it.",
    )
    worker_affinity_s: float = Field(
        default=1.0,
        ge=0.0,
        le=60.0,
        description="A space is left to the `topomerge worker` that merged it last for this "
        "long after a post, s (its merge is incremental there); 0: any free worker.",
    )
    snapshot_cache_mb: int = Field(
        default=256,
        ge=1,
        description="Merged versions and their derived forms (pictures, grid JSON, "
        "planners) kept in memory, MiB.",
    )
    heavy_read_concurrency: int = Field(
        default=2,
        ge=1,
        le=64,
        description="Derived representations (grid JSON, pictures, regions) computed at "
        "once; concurrent first requests for one share one computation.",
    )
    max_streams_per_client: int = Field(
        default=8,
        ge=1,
        description="Event streams one client address may hold open (429 beyond).",
    )
    database_lock_timeout_s: float = Field(
        default=5.0,
        gt=0.0,
        le=300.0,
        description="Longest a request waits for the SQLite writer lock, s; then 503 with "
        "Retry-After.",
    )
    poll_interval_s: float = Field(
        default=0.5,
        gt=0.0,
        le=60.0,
        description="How often to look for merges made by other processes, s.",
    )
    keep_merged_versions: int = Field(
        default=10, ge=1, description="Merged versions kept per space in the database."
    )
    sqlite_synchronous: Literal["FULL", "NORMAL"] = Field(
        default="FULL",
        description="SQLite synchronous pragma: FULL also survives power loss, NORMAL only "
        "process crashes.",
    )
    sse_heartbeat_s: float = Field(
        default=15.0, gt=0.0, description="Comment line sent on idle event streams, s."
    )
    log_format: Literal["text", "json"] = Field(default="text", description="Log line format.")
    log_level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = Field(default="INFO")

    @field_validator("admin_tokens", "read_tokens", mode="before")
    @classmethod
    def _parse_token_list(cls, value: Any) -> Any:
        return _split_list(value)

    @field_validator("robot_tokens", mode="before")
    @classmethod
    def _parse_robot_tokens(cls, value: Any) -> Any:
        return _split_mapping(value)

    @field_validator("database_schema")
    @classmethod
    def _check_schema(cls, value: str | None) -> str | None:
        if value is not None and not _PG_SCHEMA.match(value):
            raise ValueError(
                f"database_schema {value!r} must be lower-case letters, digits and '_', "
                "starting with a letter or '_'"
            )
        return value

    @model_validator(mode="after")
    def _check_tokens(self) -> Self:
        seen: dict[str, str] = {}
        named = [("admin_tokens", t) for t in self.admin_tokens]
        named += [("read_tokens", t) for t in self.read_tokens]
        for identity, token in self.robot_tokens.items():
            space, sep, robot = identity.partition("/")
            if not sep or not is_slug(space) or not is_slug(robot):
                raise ValueError(
                    f"robot_tokens key {identity!r} must be 'space/robot_id' (lower-case slugs)"
                )
            named.append((f"robot_tokens[{identity}]", token))
        for where, token in named:
            if len(token) < MIN_TOKEN_LENGTH:
                raise ValueError(
                    f"{where}: a token must have at least {MIN_TOKEN_LENGTH} characters"
                )
            if token in seen:
                raise ValueError(f"{where}: the same token is also given as {seen[token]}")
            seen[token] = where
        return self

    @property
    def auth_enabled(self) -> bool:
        """True when any token is configured; with none, every request is allowed."""
        return bool(self.admin_tokens or self.robot_tokens or self.read_tokens)

    def resolved_database_url(self) -> str:
        """The SQLAlchemy URL to connect to: ``database_url``, or SQLite at ``db_path``."""
        if self.database_url:
            return self.database_url
        return f"sqlite:///{self.db_path.expanduser().resolve()}"


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The settings from the environment, read once (tests override this dependency)."""
    return Settings()
