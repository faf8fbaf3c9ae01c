"""Merge jobs and shared pair results in the database, on SQLite and PostgreSQL."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from service.storage import MergedRow, Store, create_storage_engine
from service.storage.jobs import JobQueue
from service.storage.pairs import PairStore


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def store(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Store]:
    """A migrated store on a fresh database of each kind."""
    if request.param == "sqlite":
        url, schema = f"sqlite:///{tmp_path / 'jobs.db'}", None
    else:
        url, schema = request.getfixturevalue("pg_url"), request.getfixturevalue("pg_schema")
    opened = Store(create_storage_engine(url, schema=schema), schema=schema)
    opened.migrate()
    yield opened
    opened.dispose()


def _post(store: Store, robot: str, seq: int, space: str = "lab") -> int:
    sha = f"{robot}-{seq}".ljust(64, "0")
    return store.put_robot_map(
        space,
        robot,
        seq=seq,
        sha256=sha,
        body=b"x",
        stamp=float(seq),
        node_count=1,
        link_count=0,
        has_grid=False,
    ).revision


def _merged(store: Store, space: str, version: int) -> None:
    store.save_merged(MergedRow(space, version, f'"v{version}"', 1.0, 0.0, b"m", None, b"p"))


def test_a_posted_space_is_claimed_once_until_its_lease_ends(store: Store) -> None:
    jobs = JobQueue(store)
    revision = _post(store, "r1", 1)
    assert jobs.enqueue_dirty(now=100.0) == 1
    claim = jobs.claim("w1", 10.0, now=100.0)
    assert claim is not None
    assert claim.space == "lab"
    assert claim.revision == revision
    assert jobs.claim("w2", 10.0, now=105.0) is None  # held: no second merger
    # w1 died (no renewal): after its lease another worker takes the space
    again = jobs.claim("w2", 10.0, now=111.0)
    assert again is not None
    assert again.worker == "w2"
    assert jobs.renew(claim, 10.0, now=111.0) is None  # w1 lost it
    assert not jobs.release(claim, now=111.0)
    assert jobs.release(again, now=112.0)


def test_a_renewed_lease_keeps_the_claim(store: Store) -> None:
    jobs = JobQueue(store)
    _post(store, "r1", 1)
    jobs.enqueue_dirty(now=100.0)
    claim = jobs.claim("w1", 10.0, now=100.0)
    assert claim is not None
    renewed = jobs.renew(claim, 10.0, now=108.0)
    assert renewed is not None
    assert renewed.lease_until == 118.0
    assert jobs.claim("w2", 10.0, now=112.0) is None


def test_a_merged_space_is_not_claimed_and_a_new_post_makes_it_due_again(store: Store) -> None:
    jobs = JobQueue(store)
    revision = _post(store, "r1", 1)
    jobs.enqueue_dirty(now=100.0)
    claim = jobs.claim("w1", 10.0, now=100.0)
    assert claim is not None
    _merged(store, "lab", revision)
    assert jobs.release(claim, now=101.0)
    assert jobs.claim("w1", 10.0, now=102.0) is None
    _post(store, "r2", 1)
    again = jobs.claim("w1", 10.0, now=103.0)
    assert again is not None
    assert again.revision == revision + 1


def test_a_failed_merge_waits_its_backoff_and_counts_attempts(store: Store) -> None:
    jobs = JobQueue(store)
    _post(store, "r1", 1)
    jobs.enqueue_dirty(now=100.0)
    claim = jobs.claim("w1", 10.0, now=100.0)
    assert claim is not None
    assert jobs.release(claim, error="ValueError: boom", retry_after_s=5.0, now=101.0)
    row = jobs.job("lab")
    assert row is not None
    assert row.attempts == 1
    assert row.last_error == "ValueError: boom"
    assert jobs.claim("w1", 10.0, now=103.0) is None
    assert jobs.claim("w1", 10.0, now=106.5) is not None


def test_claims_go_to_different_spaces_for_two_workers(store: Store) -> None:
    jobs = JobQueue(store)
    _post(store, "r1", 1, space="a")
    _post(store, "r1", 1, space="b")
    assert jobs.enqueue_dirty(now=100.0) == 2
    first = jobs.claim("w1", 10.0, now=100.0)
    second = jobs.claim("w2", 10.0, now=100.0)
    assert first is not None
    assert second is not None
    assert {first.space, second.space} == {"a", "b"}
    assert jobs.claim("w3", 10.0, now=100.0) is None


def test_pair_results_are_found_by_the_maps_digests_and_pruned_with_them(store: Store) -> None:
    pairs = PairStore(store)
    _post(store, "r1", 1)
    _post(store, "r2", 1)
    d1, d2 = "r1-1".ljust(64, "0"), "r2-1".ljust(64, "0")
    pairs.save({(d1, d2): b"v1"}, "f" * 64)
    pairs.save({(d1, d2): b"second"}, "f" * 64)  # the first value stays
    assert pairs.load([d1, d2], "f" * 64) == {(d1, d2): b"v1"}
    assert pairs.load([d1, d2], "e" * 64) == {}  # another configuration
    assert pairs.load([d1], "f" * 64) == {}
    assert pairs.prune() == 0
    _post(store, "r2", 2)  # r2's old map is nobody's latest now
    assert pairs.prune() == 1
    assert pairs.count() == 0


def test_a_worker_is_offered_the_space_it_merged_last_first(store: Store) -> None:
    jobs = JobQueue(store)
    _post(store, "r1", 1, space="a")
    _post(store, "r1", 1, space="b")
    jobs.enqueue_dirty(now=100.0)
    first = jobs.claim("w1", 10.0, now=100.0)
    assert first is not None
    assert first.space == "a"  # the older one
    jobs.release(first, now=101.0)  # not merged: still due, and now the newest touched
    again = jobs.claim("w1", 10.0, now=102.0)
    assert again is not None
    assert again.space == "a"  # its caches are warm for a
    other = jobs.claim("w2", 10.0, now=102.0)
    assert other is not None
    assert other.space == "b"
