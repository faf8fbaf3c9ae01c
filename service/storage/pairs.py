"""Pairwise match results shared by every merge worker, keyed by the two maps' digests,
and which of them is each pair of robots' latest in a space."""

from __future__ import annotations

import time
from collections.abc import Collection, Mapping

from sqlalchemy import ColumnElement, and_, delete, exists, func, or_, select

from service.storage.store import Store
from service.storage.tables import pair_latest, pair_matches, robot_maps

__all__ = ["PairStore"]

_CHUNK = 400
"""Rows per INSERT (PostgreSQL takes at most 65535 bind parameters per statement)."""


class PairStore:
    """Read and write pickled pair results (:class:`service.pair_cache.SharedMatchCache`).

    A row is keyed (digest_a, digest_b, fingerprint): the SHA-256 of the two maps' stored
    JSON in the engine's order, and a digest of the engine's configuration and version.
    A map's digest names its body (and its seq), so a row never goes stale; rows whose
    maps are no longer any robot's latest are removed by :meth:`prune`, except each pair
    of robots' latest result in a space (``topomerge_pair_latest``), which a merge process
    without the space's results in memory starts from (:meth:`load_previous`).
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

    def load_previous(
        self, space: str, digests: Mapping[str, str], fingerprint: str
    ) -> dict[tuple[str, str], bytes]:
        """Each pair of robots' latest stored result in ``space`` that is not for their
        current maps (one of the two posted since), by (robot_a, robot_b).

        Parameters
        ----------
        space : str
            The space.
        digests : mapping of str to str
            Robot id to the SHA-256 of its current map.
        fingerprint : str
            The engine fingerprint.

        Returns
        -------
        dict of (str, str) to bytes
            Pickled results; pairs whose latest result is for the current maps are
            left to :meth:`load` (found by their digests).
        """
        current = sorted(set(digests.values()))
        if len(digests) < 2:
            return {}
        query = (
            select(
                pair_latest.c.robot_a,
                pair_latest.c.robot_b,
                pair_latest.c.digest_a,
                pair_latest.c.digest_b,
                pair_matches.c.value,
            )
            .join(
                pair_matches,
                and_(
                    pair_matches.c.digest_a == pair_latest.c.digest_a,
                    pair_matches.c.digest_b == pair_latest.c.digest_b,
                    pair_matches.c.fingerprint == pair_latest.c.fingerprint,
                ),
            )
            .where(
                (pair_latest.c.space == space)
                & (pair_latest.c.fingerprint == fingerprint)
                & or_(
                    pair_latest.c.digest_a.not_in(current), pair_latest.c.digest_b.not_in(current)
                )
            )
        )
        out: dict[tuple[str, str], bytes] = {}
        with self.store.read_transaction() as conn:
            for robot_a, robot_b, digest_a, digest_b, value in conn.execute(query):
                if robot_a not in digests or robot_b not in digests:
                    continue  # a robot deleted since (pruned later)
                if (digests[robot_a], digests[robot_b]) != (digest_a, digest_b):
                    out[(robot_a, robot_b)] = bytes(value)
        return out

    def save_latest(
        self, space: str, latest: Mapping[tuple[str, str], tuple[str, str]], fingerprint: str
    ) -> int:
        """Record which stored results are the latest of pairs of robots in ``space``.

        Parameters
        ----------
        space : str
            The space (it must exist).
        latest : mapping of (str, str) to (str, str)
            (robot_a, robot_b) to the (digest_a, digest_b) of a stored result.
        fingerprint : str
            The engine fingerprint.

        Returns
        -------
        int
            Rows written.
        """
        if not latest:
            return 0
        now = time.time()
        rows = [
            {
                "space": space,
                "robot_a": ra,
                "robot_b": rb,
                "fingerprint": fingerprint,
                "digest_a": da,
                "digest_b": db,
                "updated_at": now,
            }
            for (ra, rb), (da, db) in sorted(latest.items())
        ]
        keys = ("space", "robot_a", "robot_b", "fingerprint")
        with self.store.write_transaction() as conn:
            for start in range(0, len(rows), _CHUNK):
                conn.execute(
                    self.store.upsert(pair_latest, keys, ("digest_a", "digest_b", "updated_at")),
                    rows[start : start + _CHUNK],
                )
        return len(rows)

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
        """Delete results of maps that are no robot's latest map any more, unless they are
        a pair of robots' latest result, and the latest-result rows of deleted robots;
        returns the result rows deleted."""
        current = select(robot_maps.c.sha256)

        def robot_gone(robot: ColumnElement[str]) -> ColumnElement[bool]:
            return ~exists().where(
                (robot_maps.c.space == pair_latest.c.space) & (robot_maps.c.robot_id == robot)
            )

        referenced = exists().where(
            (pair_latest.c.digest_a == pair_matches.c.digest_a)
            & (pair_latest.c.digest_b == pair_matches.c.digest_b)
            & (pair_latest.c.fingerprint == pair_matches.c.fingerprint)
        )
        with self.store.write_transaction() as conn:
            conn.execute(
                delete(pair_latest).where(
                    or_(robot_gone(pair_latest.c.robot_a), robot_gone(pair_latest.c.robot_b))
                )
            )
            return int(
                conn.execute(
                    delete(pair_matches).where(
                        or_(
                            pair_matches.c.digest_a.not_in(current),
                            pair_matches.c.digest_b.not_in(current),
                        )
                        & ~referenced
                    )
                ).rowcount
            )

    def count(self) -> int:
        """Rows stored."""
        with self.store.read_transaction() as conn:
            return int(conn.execute(select(func.count()).select_from(pair_matches)).scalar_one())
