"""Pairwise match results shared by every merge worker, keyed by the two maps' digests."""

from __future__ import annotations

import time
from collections.abc import Collection, Mapping

from sqlalchemy import delete, func, or_, select

from service.storage.store import Store
from service.storage.tables import pair_matches, robot_maps

__all__ = ["PairStore"]

_CHUNK = 400
"""Rows per INSERT (PostgreSQL takes at most 65535 bind parameters per statement)."""


class PairStore:
    """Read and write pickled pair results (:class:`service.pair_cache.SharedMatchCache`).

    A row is keyed (digest_a, digest_b, fingerprint): the SHA-256 of the two maps' stored
    JSON in the engine's order, and a digest of the engine's configuration and version.
    A map's digest names its body (and its seq), so a row never goes stale; rows whose
    maps are no longer any robot's latest are removed by :meth:`prune`.
    """

    def __init__(self, store: Store) -> None:
        self.store = store

    def load(self, digests: Collection[str], fingerprint: str) -> dict[tuple[str, str], bytes]:
        """Every stored result between two of ``digests`` under ``fingerprint``."""
        wanted = sorted(set(digests))
        if len(wanted) < 2:
            return {}
        query = select(
            pair_matches.c.digest_a, pair_matches.c.digest_b, pair_matches.c.value
        ).where(
            (pair_matches.c.fingerprint == fingerprint)
            & pair_matches.c.digest_a.in_(wanted)
            & pair_matches.c.digest_b.in_(wanted)
        )
        with self.store.read_transaction() as conn:
            return {(r[0], r[1]): bytes(r[2]) for r in conn.execute(query)}

    def save(self, entries: Mapping[tuple[str, str], bytes], fingerprint: str) -> int:
        """Store new results (a key already stored keeps its first value); returns how
        many were offered."""
        if not entries:
            return 0
        now = time.time()
        rows = [
            {
                "digest_a": a,
                "digest_b": b,
                "fingerprint": fingerprint,
                "value": v,
                "created_at": now,
            }
            for (a, b), v in entries.items()
        ]
        with self.store.write_transaction() as conn:
            for start in range(0, len(rows), _CHUNK):
                conn.execute(self.store.insert_ignore(pair_matches), rows[start : start + _CHUNK])
        return len(rows)

    def prune(self) -> int:
        """Delete results of maps that are no robot's latest map any more; returns rows."""
        current = select(robot_maps.c.sha256)
        with self.store.write_transaction() as conn:
            return int(
                conn.execute(
                    delete(pair_matches).where(
                        or_(
                            pair_matches.c.digest_a.not_in(current),
                            pair_matches.c.digest_b.not_in(current),
                        )
                    )
                ).rowcount
            )

    def count(self) -> int:
        """Rows stored."""
        with self.store.read_transaction() as conn:
            return int(conn.execute(select(func.count()).select_from(pair_matches)).scalar_one())
