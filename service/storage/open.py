"""The service's Store opened from its settings, the same way by every process that writes."""

from __future__ import annotations

from typing import TYPE_CHECKING

from service.storage.engine import create_storage_engine
from service.storage.store import Store

if TYPE_CHECKING:
    from service.settings import Settings

__all__ = ["open_store"]


def open_store(settings: Settings, *, pool_size: int = 10) -> Store:
    """Open the engine and the Store of ``settings`` (API processes and merge workers).

    The lock timeout is split in half: one half for SQLite's own lock (other processes),
    one half for this process's writer queue (:class:`Store`), so a write waits at most
    ``database_lock_timeout_s`` in all.

    Parameters
    ----------
    settings : Settings
    pool_size : int
        Connections in the engine's pool.
    """
    half = settings.database_lock_timeout_s / 2.0
    engine = create_storage_engine(
        settings.resolved_database_url(),
        schema=settings.database_schema,
        sqlite_synchronous=settings.sqlite_synchronous,
        pool_size=pool_size,
        lock_timeout=half,
    )
    return Store(
        engine,
        schema=settings.database_schema,
        keep_versions=settings.keep_merged_versions,
        lock_timeout=half,
    )
