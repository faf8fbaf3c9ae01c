"""The engine's pairwise cache backed by the database: results any worker reuses."""

from __future__ import annotations

import hashlib
import pickle
from collections.abc import Iterator, Mapping, MutableMapping
from functools import lru_cache
from pathlib import Path

from cachetools import LRUCache

import merging
from merging import CachedMatch, MergeConfig

__all__ = ["SharedMatchCache", "engine_fingerprint"]

_decoded: LRUCache[bytes, CachedMatch] = LRUCache(maxsize=20_000)
"""Unpickled stored results by the BLAKE2b of their bytes, per process: every merge of
a space reads all its pairs again, and unpickling the 4950 of a 100-robot space took
about 0.3 s per merge (loaded 2-core VM). Keyed by the bytes, so it never answers for
a value the database does not hold."""


@lru_cache(maxsize=4)
def _source_digest() -> str:
    """SHA-256 of the merging package's source: new engine code, new fingerprint."""
    root = Path(merging.__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def engine_fingerprint(config: MergeConfig | None = None) -> str:
    """What a stored pair result depends on besides the two maps: the configuration
    (its repr) and the engine's source.

    Parameters
    ----------
    config : MergeConfig, optional
        The configuration merges run with (the default one when None).

    Returns
    -------
    str
        64 hex digits.
    """
    text = repr(config if config is not None else MergeConfig()) + _source_digest()
    return hashlib.sha256(text.encode()).hexdigest()


class SharedMatchCache(MutableMapping[tuple[str, str], CachedMatch]):
    """A :data:`merging.MatchCache` that reads stored results by the maps' digests.

    The engine asks for ``(robot_a, robot_b)``; this looks up the pair of the two maps'
    SHA-256 in ``stored`` (rows loaded from the database before the merge) and, failing
    that, in ``local`` (this process's last results by robot id, which the engine may
    re-verify when a map grew a little). What the engine writes goes to ``local``, and a
    pair not stored yet is pickled into :attr:`new` for the caller to save.

    ``merging.CachedMatch`` and its ``PairMatch`` must stay picklable (plain dataclasses
    and numpy arrays); a stored value that no longer unpickles (the engine changed) is
    treated as missing, and the fingerprint changes with the engine's source anyway.

    Parameters
    ----------
    digests : mapping of str to str
        Robot id to the SHA-256 of its map in this merge.
    stored : mapping of (str, str) to bytes
        Pickled results by (digest_a, digest_b).
    local : mutable mapping, optional
        This process's cache by robot ids (updated in place).
    """

    def __init__(
        self,
        digests: Mapping[str, str],
        stored: Mapping[tuple[str, str], bytes],
        local: MutableMapping[tuple[str, str], CachedMatch] | None = None,
    ) -> None:
        self._digests = dict(digests)
        self._stored = dict(stored)
        self._local: MutableMapping[tuple[str, str], CachedMatch] = {} if local is None else local
        self.new: dict[tuple[str, str], bytes] = {}
        """Pickled results of pairs that were not stored, by (digest_a, digest_b)."""
        self.hits = 0
        """Lookups answered from the stored results."""

    def _digest_key(self, key: tuple[str, str]) -> tuple[str, str] | None:
        a, b = self._digests.get(key[0]), self._digests.get(key[1])
        return (a, b) if a is not None and b is not None else None

    def __getitem__(self, key: tuple[str, str]) -> CachedMatch:
        digest_key = self._digest_key(key)
        blob = self._stored.get(digest_key) if digest_key is not None else None
        if blob is not None:
            seal = hashlib.blake2b(blob, digest_size=16).digest()
            value = _decoded.get(seal)
            if value is None:
                try:
                    value = pickle.loads(blob)  # written by this service's workers (trusted)
                except Exception:  # an older engine's value: compute it again
                    value = None
                if isinstance(value, CachedMatch):
                    _decoded[seal] = value
            if isinstance(value, CachedMatch):
                self.hits += 1
                return value
        return self._local[key]

    def __setitem__(self, key: tuple[str, str], value: CachedMatch) -> None:
        self._local[key] = value
        digest_key = self._digest_key(key)
        if digest_key is not None and digest_key not in self._stored:
            blob = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
            self._stored[digest_key] = blob
            self.new[digest_key] = blob

    def __delitem__(self, key: tuple[str, str]) -> None:
        del self._local[key]

    def __iter__(self) -> Iterator[tuple[str, str]]:
        return iter(self._local)

    def __len__(self) -> int:
        return len(self._local)
