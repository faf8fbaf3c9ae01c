"""One merge as a picklable job: stored bytes in, merged JSON bytes out (runs in a worker
process or thread, never on the event loop)."""

from __future__ import annotations

import hashlib
import json
import resource
import time
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from cachetools import LRUCache

from merging import MergeDeadlineError, MergeState, merge_maps, with_derived_topology
from schemas import Component, MergedMap, ReasonCode, RobotMap, RobotStatus
from service.pair_cache import SharedMatchCache

__all__ = [
    "LEFT_OUT_PREFIX",
    "JobMap",
    "LeftOut",
    "MergeJob",
    "MergeOutput",
    "compress",
    "configure_caches",
    "decompress",
    "etag_for",
    "run_merge",
    "suspects",
]

LEFT_OUT_PREFIX = "left out of the merge"
"""How the reason of a robot the service left out of a merge starts."""

_MiB = 1024 * 1024
_LEAVE_ONE_OUT_TRIES = 4
"""At most this many robots are tried one by one when a merge fails (each a full merge)."""

# Per worker process, empty at import, filled by run_merge; each bounded in bytes
# (estimates: a parsed map costs about four times its canonical JSON, a pairwise result
# about 4 KiB). configure_caches() sets the bounds.
_parsed: LRUCache[str, RobotMap] = LRUCache(maxsize=128 * _MiB)
"""Parsed maps by SHA-256: a robot that did not post since the last merge is not parsed
again."""
_derived: LRUCache[str, RobotMap] = LRUCache(maxsize=32 * _MiB)
"""Grid-only maps with the graph derived from their grid (merging.with_derived_topology),
by the map's SHA-256: a 4096 x 4096 grid took a minute to derive, on every merge."""
_match_caches: LRUCache[str, dict[Any, Any]] = LRUCache(maxsize=32 * _MiB)
"""The engine's pairwise results per space (merging.MatchCache, keyed by robot ids and
seqs, which the service guarantees identify a map within a space): pairs of robots that
did not post since the last merge are not matched again."""

_states: LRUCache[str, MergeState] = LRUCache(maxsize=64 * _MiB)
"""The engine's incremental state per space (merging.MergeState: each group's anchoring
and each grid's overlay layer): a merge after one post re-solves only the posting
robot's group and re-samples only grids that moved. Content-keyed, so a state left by
an older merge of the space is as safe as none; a worker that has none (restarted, or
the space's last merge ran elsewhere) merges in full, with the same result."""

_MATCH_ENTRY_BYTES = 4096


def _map_bytes(robot_map: RobotMap) -> int:
    nodes = len(robot_map.nodes) * 600 + len(robot_map.links) * 300
    poses = len(robot_map.trajectory or ()) * 200
    cells = robot_map.grid.width * robot_map.grid.height if robot_map.grid is not None else 0
    return 2048 + nodes + poses + 3 * cells  # base64 text (4/3 per cell) and the int8 array


def _match_cache_bytes(cache: dict[Any, Any]) -> int:
    return 1024 + _MATCH_ENTRY_BYTES * len(cache)


def _state_bytes(state: MergeState) -> int:
    """The overlay layers' arrays (float64 log-odds and a bool mask per cell), about
    2 KiB per group's anchoring, and each map's features (two bool layers per grid cell
    and some 4 KiB of arrays; the maps themselves are counted by the parsed-map cache)."""
    cells = sum(layer.logodds.size for layer in state.layers.values())
    grids = sum(
        m.grid.width * m.grid.height for m, _ in state.features.values() if m.grid is not None
    )
    return 1024 + 9 * cells + 2048 * len(state.anchoring) + 2 * grids + 4096 * len(state.features)


def configure_caches(
    parsed_bytes: int, derived_bytes: int, match_bytes: int, state_bytes: int = 64 * _MiB
) -> None:
    """Set the byte bounds of this process's caches (emptying them).

    Parameters
    ----------
    parsed_bytes, derived_bytes, match_bytes : int
        Bounds of the parsed-map, derived-graph and pairwise-match caches, bytes.
    state_bytes : int
        Bound of the per-space incremental merge states, bytes.
    """
    global _parsed, _derived, _match_caches, _states  # noqa: PLW0603 - per-process caches
    _parsed = LRUCache(maxsize=parsed_bytes, getsizeof=_map_bytes)
    _derived = LRUCache(maxsize=derived_bytes, getsizeof=_map_bytes)
    _match_caches = LRUCache(maxsize=match_bytes, getsizeof=_match_cache_bytes)
    _states = LRUCache(maxsize=state_bytes, getsizeof=_state_bytes)


configure_caches(128 * _MiB, 32 * _MiB, 32 * _MiB, 64 * _MiB)


def compress(data: bytes) -> bytes:
    """zlib level 1: grids are mostly one value, so this is fast and small."""
    return zlib.compress(data, 1)


def decompress(data: bytes) -> bytes:
    """Inverse of :func:`compress`."""
    return zlib.decompress(data)


def etag_for(version: int, merged_json: bytes) -> str:
    """The strong ETag of a merged version: its number and a digest of its bytes."""
    return f'"v{version}-{hashlib.sha256(merged_json).hexdigest()[:16]}"'


@dataclass(frozen=True)
class JobMap:
    """One robot's stored map in a job.

    Attributes
    ----------
    robot_id : str
    seq : int
    sha256 : str
        Of the canonical JSON; identifies the map.
    body : bytes
        zlib-compressed canonical JSON.
    """

    robot_id: str
    seq: int
    sha256: str
    body: bytes


@dataclass(frozen=True)
class LeftOut:
    """A robot whose map was left out of a merge, and why (words for people)."""

    robot_id: str
    sha256: str
    reason: str


@dataclass(frozen=True)
class MergeJob:
    """The inputs of one merge.

    Attributes
    ----------
    space : str
        The space (the engine's match cache is per space).
    version : int
        The space revision the maps were read at; becomes the merged version.
    stamp : float
        Unix time written into the merged map, s.
    maps : tuple of JobMap
        Each robot's stored map.
    previous : bytes or None
        zlib of the last merged map's JSON.
    left_out : tuple of LeftOut
        Maps (by SHA-256) already known to make merges fail or exceed the budget: they
        are not merged, and their robots' statuses say why.
    """

    space: str
    version: int
    stamp: float
    maps: tuple[JobMap, ...]
    previous: bytes | None
    left_out: tuple[LeftOut, ...] = ()
    pairs: dict[tuple[str, str], bytes] | None = None
    """Stored pair results (pickled CachedMatch by the two maps' SHA-256), read from the
    database before the merge; None when pair results are not shared."""
    stop_after_s: float | None = None
    """Start no new pair search after this many seconds of merging (``merge_maps``'s
    ``deadline``): the merge then returns ``pending`` with the pairs matched so far kept,
    to be run again; None: no such stop (the process is killed at its budget)."""
    previous_pairs: dict[tuple[str, str], bytes] = field(default_factory=dict)
    """Each pair of robots' latest stored result where one of the two has posted since
    (pickled CachedMatch by robot ids): what a merge process without this space's
    results in memory starts from."""
    memory_need: int = 0
    """Address space the merge may take beyond what its worker process holds, bytes
    (:func:`service.merge_budget.merge_need`; the worker's soft ``RLIMIT_AS``, at most
    its ceiling); 0: up to the ceiling."""


@dataclass(frozen=True)
class MergeOutput:
    """The result of one merge, serialised (plain JSON, not compressed)."""

    merged_json: bytes
    grid_json: bytes | None
    poses_json: bytes
    seconds: float
    """CPU-side wall time of the merge itself (parsing excluded), s."""
    left_out: tuple[LeftOut, ...] = field(default=())
    """The robots this merge left out (those of the job and any it found failing)."""
    new_pairs: dict[tuple[str, str], bytes] = field(default_factory=dict)
    """Pair results this merge computed that ``job.pairs`` did not hold, to store."""
    pair_hits: int = 0
    """Pairs answered from ``job.pairs``."""
    previous_hits: int = 0
    """Pairs that started from their previous stored result (``job.previous_pairs``)."""
    latest_pairs: dict[tuple[str, str], tuple[str, str]] = field(default_factory=dict)
    """(digest_a, digest_b) of each pair of robots' new latest stored result, by robot
    ids, to record (:meth:`service.storage.pairs.PairStore.save_latest`)."""
    pending: str | None = None
    """Why the merge stopped before every pair was matched (``job.stop_after_s``); the
    merged fields are then empty and the job is to be run again (its pairs so far are
    in ``new_pairs`` and in this process's cache)."""


def suspects(maps: Sequence[JobMap], previous_seqs: dict[str, int]) -> list[JobMap]:
    """The order in which to leave robots out when a merge fails: robots whose map is new
    since the last merged version first (the last merge succeeded without it), then the
    larger stored map first.

    Parameters
    ----------
    maps : sequence of JobMap
    previous_seqs : dict of str to int
        Robot id to the seq the last merged map used.

    Returns
    -------
    list of JobMap
    """
    return sorted(
        maps,
        key=lambda m: (previous_seqs.get(m.robot_id) == m.seq, -len(m.body), m.robot_id),
    )


def _parse(job_map: JobMap) -> RobotMap:
    cached = _parsed.get(job_map.sha256)
    if cached is not None:
        return cached
    robot_map = RobotMap.model_validate_json(decompress(job_map.body))
    _parsed[job_map.sha256] = robot_map
    return robot_map


def _with_topology(sha256: str, robot_map: RobotMap) -> RobotMap:
    """The map with its grid's graph when it sent only a grid, derived once per digest."""
    if robot_map.grid is None or robot_map.topology_source == "robot":
        return robot_map
    if robot_map.topology_source == "auto" and robot_map.nodes:
        return robot_map
    cached = _derived.get(sha256)
    if cached is None:
        derived = with_derived_topology(robot_map)
        # 'robot': the engine takes the derived graph as it is instead of deriving again
        cached = derived.model_copy(update={"topology_source": "robot"})
        _derived[sha256] = cached
    return cached


def _match_cache(space: str) -> dict[Any, Any]:
    cache = _match_caches.get(space)
    if cache is None:
        cache = _match_caches[space] = {}
    return cache


def _left_out_status(left: LeftOut, seq: int, index: int) -> tuple[RobotStatus, Component]:
    status = RobotStatus(
        robot_id=left.robot_id,
        seq=seq,
        component=index,
        anchored=False,
        confidence=0.0,
        reason=left.reason,
        reason_code=ReasonCode.LEFT_OUT,
    )
    component = Component(
        index=index,
        frame_id="merged" if index == 0 else f"merged/{index}",
        root_robot_id=left.robot_id,
        robot_ids=[left.robot_id],
    )
    return status, component


def _with_left_out(merged: MergedMap, left: list[tuple[LeftOut, int]]) -> MergedMap:
    """Add each left-out robot as a component of its own, unanchored, with its reason."""
    if not left:
        return merged
    robots = list(merged.robots)
    components = list(merged.components)
    for item, seq in sorted(left, key=lambda pair: pair[0].robot_id):
        status, component = _left_out_status(item, seq, len(components))
        robots.append(status)
        components.append(component)
    return merged.model_copy(update={"robots": robots, "components": components})


def _failure(exc: BaseException) -> str:
    if isinstance(exc, MemoryError):
        soft = _soft_address_limit()
        budget = f"budget of {soft // _MiB} MiB of address space" if soft is not None else "budget"
        return f"it needed more memory than the merge's {budget} allows (MemoryError)"
    text = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _soft_address_limit() -> int | None:
    """This process's soft ``RLIMIT_AS`` (a merge worker's budget for its merge), bytes;
    None when there is none."""
    soft, _hard = resource.getrlimit(resource.RLIMIT_AS)
    return None if soft == resource.RLIM_INFINITY else soft


def run_merge(job: MergeJob) -> MergeOutput:
    """Parse the stored maps and run :func:`merging.merge_maps` on them.

    A map that no longer validates is left out. When the merge fails, robots are left
    out one at a time in :func:`suspects` order (at most four tries) and the first merge
    that succeeds is kept: one robot's map can no longer stop its space's merges.

    Parameters
    ----------
    job : MergeJob

    Returns
    -------
    MergeOutput
        The merged map always carries ``job.version`` and ``job.stamp``; ``left_out``
        lists the robots not merged.

    Raises
    ------
    Exception
        The engine's error when leaving out any one of the tried robots did not help.
    """
    known = {left.sha256: left for left in job.left_out}
    left: list[tuple[LeftOut, int]] = []
    kept: list[tuple[JobMap, RobotMap]] = []
    for job_map in job.maps:
        if job_map.sha256 in known:
            given = known[job_map.sha256]
            left.append((LeftOut(job_map.robot_id, job_map.sha256, given.reason), job_map.seq))
            continue
        try:
            kept.append((job_map, _parse(job_map)))
        except (ValueError, zlib.error) as exc:  # pydantic's ValidationError is a ValueError
            reason = f"{LEFT_OUT_PREFIX}: its stored map does not validate ({_failure(exc)})"
            left.append((LeftOut(job_map.robot_id, job_map.sha256, reason), job_map.seq))
    previous = MergedMap.model_validate_json(decompress(job.previous)) if job.previous else None
    previous = _without_left_out(previous)
    started = time.perf_counter()
    shared = _shared_cache(job)
    try:
        result = _merge(job, kept, previous, shared) if kept else None
    except MergeDeadlineError as exc:  # not a map's fault: go on next time
        return _pending(job, shared, time.perf_counter() - started, str(exc))
    except Exception as exc:
        previous_seqs = {r.robot_id: r.seq for r in previous.robots} if previous else {}
        result = None
        for suspect in suspects([j for j, _ in kept], previous_seqs)[:_LEAVE_ONE_OUT_TRIES]:
            rest = [(j, m) for j, m in kept if j is not suspect]
            try:
                result = _merge(job, rest, previous, shared) if rest else None
            except Exception:
                continue
            reason = f"{LEFT_OUT_PREFIX}: merging its map failed ({_failure(exc)})"
            left.append((LeftOut(suspect.robot_id, suspect.sha256, reason), suspect.seq))
            break
        else:
            raise
    seconds = time.perf_counter() - started
    left_out = tuple(item for item, _ in left)
    pairs = _pair_fields(shared)
    if result is None:
        # nothing to merge (every robot deleted or left out): no engine call
        empty = _with_left_out(MergedMap(version=job.version, stamp=job.stamp), left)
        return MergeOutput(
            empty.model_dump_json().encode(),
            None,
            b"{}",
            seconds,
            left_out,
            **pairs,
        )
    merged = result.merged
    if merged.version != job.version or merged.stamp != job.stamp:
        merged = merged.model_copy(update={"version": job.version, "stamp": job.stamp})
    merged = _with_left_out(merged, left)
    grid_json = result.grid.model_dump_json().encode() if result.grid is not None else None
    poses = {robot_id: pose.model_dump() for robot_id, pose in sorted(result.poses.items())}
    return MergeOutput(
        merged.model_dump_json().encode(),
        grid_json,
        json.dumps(poses).encode(),
        seconds,
        left_out,
        **pairs,
    )


def _pending(
    job: MergeJob, shared: SharedMatchCache | None, seconds: float, why: str
) -> MergeOutput:
    """The output of a merge stopped at its deadline: no merged map, the pairs so far."""
    return MergeOutput(b"", None, b"{}", seconds, job.left_out, pending=why, **_pair_fields(shared))


def _pair_fields(shared: SharedMatchCache | None) -> dict[str, Any]:
    """The pair-result fields of a :class:`MergeOutput` from the merge's shared cache."""
    if shared is None:
        return {}
    return {
        "new_pairs": shared.new,
        "pair_hits": shared.hits,
        "previous_hits": shared.previous_hits,
        "latest_pairs": shared.latest,
    }


def _shared_cache(job: MergeJob) -> SharedMatchCache | None:
    """The database-backed pair cache of a job (over this process's cache of the
    space), or None when the job does not share pair results."""
    if job.pairs is None:
        return None
    digests = {m.robot_id: m.sha256 for m in job.maps}
    return SharedMatchCache(
        digests, job.pairs, local=_match_cache(job.space), previous=job.previous_pairs
    )


def _merge(
    job: MergeJob,
    maps: list[tuple[JobMap, RobotMap]],
    previous: MergedMap | None,
    shared: SharedMatchCache | None = None,
) -> Any:
    local = _match_cache(job.space)
    cache: Any = shared if shared is not None else local
    ready = [_with_topology(j.sha256, m) for j, m in maps]
    deadline = time.monotonic() + job.stop_after_s if job.stop_after_s is not None else None
    try:
        result = merge_maps(
            ready,
            previous=previous,
            version=job.version,
            stamp=job.stamp,
            cache=cache,
            state=_states.get(job.space),
            deadline=deadline,
        )
    finally:  # also after a stop at the deadline: the pairs matched so far are kept
        _match_caches[job.space] = local  # re-inserted: its size is counted again
    try:
        _states[job.space] = result.state
    except ValueError:  # larger than the whole bound: the next merge runs in full
        _states.pop(job.space, None)
    return result


def _without_left_out(previous: MergedMap | None) -> MergedMap | None:
    """The previous merged map without the robots it left out (their singleton
    components come last), so the engine does not keep them as roots."""
    if previous is None:
        return None
    out = {r.robot_id for r in previous.robots if r.reason_code is ReasonCode.LEFT_OUT}
    if not out:
        return previous
    return previous.model_copy(
        update={
            "robots": [r for r in previous.robots if r.robot_id not in out],
            "components": [c for c in previous.components if c.root_robot_id not in out],
        }
    )
