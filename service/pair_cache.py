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


def _decode(blob: bytes) -> CachedMatch | None:
    """A stored result unpickled (once per process and value), or None when it no
    longer unpickles (an older engine's value: computed again)."""
    seal = hashlib.blake2b(blob, digest_size=16).digest()
    value = _decoded.get(seal)
    if value is None:
        try:
            value = pickle.loads(blob)  # written by this service's workers (trusted)
        except Exception:
            return None
        if not isinstance(value, CachedMatch):
            return None
        _decoded[seal] = value
    return value


def _newer(a: CachedMatch | None, b: CachedMatch | None) -> CachedMatch | None:
    """The later of two results of one pair of robots (seqs only grow), ``a`` on a tie
    or when neither is later on both maps."""
    if a is None or b is None:
        return a if b is None else b
    later = b.seq_a >= a.seq_a and b.seq_b >= a.seq_b and (b.seq_a, b.seq_b) != (a.seq_a, a.seq_b)
    return b if later else a


class SharedMatchCache(MutableMapping[tuple[str, str], CachedMatch]):
    """A :data:`merging.MatchCache` that reads stored results by the maps' digests.

    The engine asks for ``(robot_a, robot_b)``; this looks up the pair of the two maps'
    SHA-256 in ``stored`` (rows loaded from the database before the merge) and, failing
    that, the later of ``local`` (this process's last results by robot id) and
    ``previous`` (the pair's latest stored result, for maps one of the robots has
    replaced since), which the engine keeps when the new maps changed nothing its
    decision reads, re-verifies at its last pose, or searches again when a map grew.
    What the engine writes goes to ``local``; a pair not stored yet is pickled into
    :attr:`new`, and every pair whose latest stored result changes is named in
    :attr:`latest`, for the caller to save.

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
    previous : mapping of (str, str) to bytes, optional
        Pickled latest results by (robot_a, robot_b) of pairs whose maps changed since
        (:meth:`service.storage.pairs.PairStore.load_previous`).
    """

    def __init__(
        self,
        digests: Mapping[str, str],
        stored: Mapping[tuple[str, str], bytes],
        local: MutableMapping[tuple[str, str], CachedMatch] | None = None,
        previous: Mapping[tuple[str, str], bytes] | None = None,
    ) -> None:
        self._digests = dict(digests)
        self._stored = dict(stored)
        self._local: MutableMapping[tuple[str, str], CachedMatch] = {} if local is None else local
        self._previous = dict(previous or {})
        self.new: dict[tuple[str, str], bytes] = {}
        """Pickled results of pairs that were not stored, by (digest_a, digest_b)."""
        self.latest: dict[tuple[str, str], tuple[str, str]] = {}
        """(digest_a, digest_b) of the stored result that is now the latest of a pair of
        robots, by (robot_a, robot_b): pairs with a new result or a stale latest one."""
        self.hits = 0
        """Lookups answered from the stored results."""
        self.previous_hits = 0
        """Lookups answered from a pair's previous stored result (newer than ``local``)."""

    def _digest_key(self, key: tuple[str, str]) -> tuple[str, str] | None:
        a, b = self._digests.get(key[0]), self._digests.get(key[1])
        return (a, b) if a is not None and b is not None else None

    def __getitem__(self, key: tuple[str, str]) -> CachedMatch:
        digest_key = self._digest_key(key)
        blob = self._stored.get(digest_key) if digest_key is not None else None
        if blob is not None:
            value = _decode(blob)
            if value is not None:
                self.hits += 1
                return value
        local = self._local.get(key)
        earlier = self._previous.get(key)
        previous = _decode(earlier) if earlier is not None else None
        found = _newer(local, previous)
        if found is None:
            raise KeyError(key)
        if found is not local:
            self.previous_hits += 1
        return found

    def __setitem__(self, key: tuple[str, str], value: CachedMatch) -> None:
        self._local[key] = value
        digest_key = self._digest_key(key)
        if digest_key is None:
            return
        if digest_key not in self._stored:
            blob = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
            self._stored[digest_key] = blob
            self.new[digest_key] = blob
            self.latest[key] = digest_key
        elif key in self._previous:
            self.latest[key] = digest_key

    def __delitem__(self, key: tuple[str, str]) -> None:
        del self._local[key]

    def __iter__(self) -> Iterator[tuple[str, str]]:
        return iter(self._local)

    def __len__(self) -> int:
        return len(self._local)
