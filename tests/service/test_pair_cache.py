"""The database-backed pairwise cache: stored results are reused by any process."""

from __future__ import annotations

import dataclasses
import pickle
from collections.abc import Callable
from typing import Any

import pytest

import merging.merge
from merging import CachedMatch, MergeConfig, merge_maps
from schemas import RobotMap
from service.pair_cache import SharedMatchCache, engine_fingerprint


def _maps(make_map: Callable[..., dict[str, Any]]) -> list[RobotMap]:
    return [
        RobotMap.model_validate(make_map(f"r{i}", 1, nodes=5, offset=2.0 * i, rng=i))
        for i in range(3)
    ]


def _counting(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    calls = [0]
    original = merging.merge.match_pair

    def counted(*args: Any, **kwargs: Any) -> Any:
        calls[0] += 1
        return original(*args, **kwargs)

    monkeypatch.setattr(merging.merge, "match_pair", counted)
    return calls


def test_a_stored_pair_is_not_matched_again_by_a_fresh_process(
    make_map: Callable[..., dict[str, Any]], monkeypatch: pytest.MonkeyPatch
) -> None:
    maps = _maps(make_map)
    digests = {m.robot_id: f"sha-{m.robot_id}" for m in maps}
    calls = _counting(monkeypatch)
    first = SharedMatchCache(digests, {})
    merged = merge_maps(maps, cache=first)
    assert calls[0] == 3
    assert len(first.new) == 3
    assert first.hits == 0
    # another worker: empty local cache, the rows read from the database
    second = SharedMatchCache(digests, first.new)
    again = merge_maps(maps, cache=second)
    assert calls[0] == 3  # no pair matched twice
    assert second.hits == 3
    assert second.new == {}
    assert again.poses == merged.poses


def test_a_changed_map_matches_only_its_own_pairs(
    make_map: Callable[..., dict[str, Any]], monkeypatch: pytest.MonkeyPatch
) -> None:
    maps = _maps(make_map)
    digests = {m.robot_id: f"sha-{m.robot_id}" for m in maps}
    first = SharedMatchCache(digests, {})
    merge_maps(maps, cache=first)
    calls = _counting(monkeypatch)
    changed = RobotMap.model_validate(make_map("r2", 2, nodes=9, offset=4.0, rng=7))
    second = SharedMatchCache({**digests, "r2": "sha-r2-2"}, first.new)
    merge_maps([maps[0], maps[1], changed], cache=second)
    assert second.hits == 1  # r0-r1
    assert set(second.new) == {("sha-r0", "sha-r2-2"), ("sha-r1", "sha-r2-2")}
    assert calls[0] == 2


def test_cached_matches_pickle_and_a_bad_value_counts_as_missing(
    make_map: Callable[..., dict[str, Any]],
) -> None:
    maps = _maps(make_map)
    digests = {m.robot_id: f"sha-{m.robot_id}" for m in maps}
    cache = SharedMatchCache(digests, {})
    merge_maps(maps, cache=cache)
    value = pickle.loads(cache.new[("sha-r0", "sha-r1")])
    assert isinstance(value, CachedMatch)
    assert value.seq_a == 1
    broken = SharedMatchCache(digests, {("sha-r0", "sha-r1"): b"not a pickle"})
    with pytest.raises(KeyError):
        broken[("r0", "r1")]


def test_the_fingerprint_follows_the_configuration() -> None:
    import dataclasses

    config = MergeConfig()
    other = dataclasses.replace(config, cache=dataclasses.replace(config.cache, regrow_nodes=99))
    assert engine_fingerprint() == engine_fingerprint(config)
    assert engine_fingerprint(other) != engine_fingerprint(config)


def test_a_stored_value_is_unpickled_once_per_process(
    make_map: Callable[..., dict[str, Any]], monkeypatch: pytest.MonkeyPatch, real_engine: None
) -> None:
    maps = _maps(make_map)
    digests = {m.robot_id: f"sha-{m.robot_id}" for m in maps}
    first = SharedMatchCache(digests, {})
    merge_maps(maps, cache=first)
    loads = [0]
    original = pickle.loads

    def counted(data: bytes) -> Any:
        loads[0] += 1
        return original(data)

    monkeypatch.setattr(pickle, "loads", counted)
    seen = []
    for _ in range(2):  # two merges, each reading the stored rows afresh
        cache = SharedMatchCache(digests, dict(first.new))
        seen.append(cache[("r0", "r1")])
    assert seen[0] is seen[1]
    assert loads[0] <= 1  # 0 when an earlier test of this process stored the same bytes


def test_a_fresh_process_starts_from_the_pairs_latest_results_after_a_repost(
    make_map: Callable[..., dict[str, Any]], monkeypatch: pytest.MonkeyPatch
) -> None:
    maps = _maps(make_map)
    digests = {m.robot_id: f"sha-{m.robot_id}" for m in maps}
    first = SharedMatchCache(digests, {})
    merged = merge_maps(maps, cache=first)
    assert first.latest == {k: (digests[k[0]], digests[k[1]]) for k in merged_pairs(maps)}
    # r2 posts its next seq: new body (new digest), the same landmarks and grid
    reposted = RobotMap.model_validate(make_map("r2", 2, nodes=5, offset=4.0, rng=2))
    now = {**digests, "r2": "sha-r2-2"}
    previous = {
        key: first.new[(digests[key[0]], digests[key[1]])] for key in [("r0", "r2"), ("r1", "r2")]
    }
    calls = _counting(monkeypatch)
    # another process: nothing in memory, the r0-r1 row by digests, r2's pairs by robot ids
    stored = {("sha-r0", "sha-r1"): first.new[("sha-r0", "sha-r1")]}
    second = SharedMatchCache(now, stored, previous=previous)
    again = merge_maps([maps[0], maps[1], reposted], cache=second)
    assert calls[0] == 0  # nothing the decision reads changed: no pair matched again
    assert second.hits == 1
    assert second.previous_hits == 2
    assert set(second.new) == {("sha-r0", "sha-r2-2"), ("sha-r1", "sha-r2-2")}
    assert second.latest == {
        ("r0", "r2"): ("sha-r0", "sha-r2-2"),
        ("r1", "r2"): ("sha-r1", "sha-r2-2"),
    }
    assert again.poses == merged.poses
    # without the latest results the same process matches r2's pairs again
    cold = SharedMatchCache(now, stored)
    merge_maps([maps[0], maps[1], reposted], cache=cold)
    assert calls[0] == 2


def test_the_later_of_the_local_and_the_stored_latest_result_is_used(
    make_map: Callable[..., dict[str, Any]],
) -> None:
    maps = _maps(make_map)
    digests = {m.robot_id: f"sha-{m.robot_id}" for m in maps}
    first = SharedMatchCache(digests, {})
    merge_maps(maps, cache=first)
    older = pickle.loads(first.new[("sha-r0", "sha-r1")])
    newer = dataclasses.replace(older, seq_b=older.seq_b + 1)
    blob = pickle.dumps(newer)
    # this process's own result is older than the one another process stored
    cache = SharedMatchCache(
        {"r0": "x", "r1": "y"}, {}, local={("r0", "r1"): older}, previous={("r0", "r1"): blob}
    )
    assert cache[("r0", "r1")].seq_b == newer.seq_b
    assert cache.previous_hits == 1
    # and the other way round: the local result wins
    cache = SharedMatchCache(
        {"r0": "x", "r1": "y"},
        {},
        local={("r0", "r1"): newer},
        previous={("r0", "r1"): pickle.dumps(older)},
    )
    assert cache[("r0", "r1")] is newer
    assert cache.previous_hits == 0
    with pytest.raises(KeyError):
        cache[("r0", "r2")]


def merged_pairs(maps: list[RobotMap]) -> list[tuple[str, str]]:
    """The pairs merge_maps walks, in its order."""
    ids = [m.robot_id for m in maps]
    return [(a, b) for i, a in enumerate(ids) for b in ids[i + 1 :]]
