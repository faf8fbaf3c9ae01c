"""Merge jobs and shared pair results in the database, on SQLite and PostgreSQL."""

from __future__ import annotations

import time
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


def test_a_pairs_latest_result_outlives_its_maps_until_the_robot_is_deleted(store: Store) -> None:
    pairs = PairStore(store)
    fp = "f" * 64
    for robot in ("r1", "r2", "r3"):
        _post(store, robot, 1)
    d = {r: f"{r}-1".ljust(64, "0") for r in ("r1", "r2", "r3")}
    pairs.save({(d["r1"], d["r2"]): b"v12", (d["r1"], d["r3"]): b"v13"}, fp)
    assert (
        pairs.save_latest(
            "lab", {("r1", "r2"): (d["r1"], d["r2"]), ("r1", "r3"): (d["r1"], d["r3"])}, fp
        )
        == 2
    )
    assert pairs.load_previous("lab", d, fp) == {}  # both latest results are for these maps
    _post(store, "r2", 2)  # r2 posts: its old map is nobody's latest
    now = {**d, "r2": "r2-2".ljust(64, "0")}
    assert pairs.prune() == 0  # the r1-r2 result is still that pair's latest
    assert pairs.load_previous("lab", now, fp) == {("r1", "r2"): b"v12"}
    assert pairs.load_previous("lab", now, "e" * 64) == {}  # another configuration
    assert pairs.load_previous("other", now, fp) == {}  # another space
    # the next merge stores the pair's new result and moves the latest pointer to it
    pairs.save({(d["r1"], now["r2"]): b"v12-2"}, fp)
    pairs.save_latest("lab", {("r1", "r2"): (d["r1"], now["r2"])}, fp)
    assert pairs.load_previous("lab", now, fp) == {}
    assert pairs.prune() == 1  # the old r1-r2 result goes now
    assert pairs.load([d["r1"], now["r2"]], fp) == {(d["r1"], now["r2"]): b"v12-2"}
    store.delete_robot("lab", "r3")
    # r3's latest-result rows go with it, and then its result is nobody's
    assert pairs.prune() == 1
    assert pairs.count() == 1


def test_a_space_is_left_to_its_last_worker_for_the_affinity_window(store: Store) -> None:
    jobs = JobQueue(store)
    _post(store, "r1", 1)
    jobs.enqueue_dirty()
    first = jobs.claim("w1", 10.0, affinity_s=1.0)  # nobody merged it yet: any worker
    assert first is not None
    _merged(store, "lab", first.revision)
    assert jobs.release(first)
    _post(store, "r1", 2)  # a new post: the space needs a merge again
    posted = time.time()
    assert jobs.claim("w2", 10.0, now=posted + 0.2, affinity_s=1.0) is None  # w1's for now
    mine = jobs.claim("w1", 10.0, now=posted + 0.2, affinity_s=1.0)
    assert mine is not None  # the last worker takes it at once
    assert jobs.release(mine, now=posted + 0.3)
    # w1 is now busy elsewhere or dead: after the window any free worker takes it
    later = jobs.claim("w2", 10.0, now=posted + 1.5, affinity_s=1.0)
    assert later is not None
    assert later.worker == "w2"
