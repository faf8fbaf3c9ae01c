"""Merge workers apart from the API: an API-only replica stores posts, a worker merges."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from fastapi.testclient import TestClient

import merging.merge
import service.merge_job
from service.fleet_worker import FleetWorker
from service.settings import Settings
from service.storage.pairs import PairStore

URL = "/v1/spaces/lab/robots/{robot}/maps"


def _worker(settings: Settings) -> FleetWorker:
    worker = FleetWorker(settings)
    worker.start()
    return worker


def test_an_api_only_replica_stores_posts_and_a_worker_merges_them(
    client_factory: Callable[..., TestClient],
    settings_factory: Callable[..., Settings],
    make_map: Callable[..., dict[str, Any]],
    wait_merged: Any,
) -> None:
    client = client_factory(merge_in_api=False)
    ready = client.get("/readyz").json()
    assert ready["merge_worker"].startswith("external")
    accepted = client.post(URL.format(robot="r1"), json=make_map("r1")).json()
    worker = _worker(settings_factory())
    try:
        row = worker.store.space("lab")
        assert row is not None
        assert row.merged_version is None
        assert worker.step()
        assert not worker.step()  # nothing left to merge
        answer = wait_merged(client, "lab", accepted["merged_version"])
        assert [r["robot_id"] for r in answer.json()["robots"]] == ["r1"]
        assert worker.stats.merged == 1
        assert worker.stats.claims == 1
    finally:
        worker.close()


def test_a_second_worker_reuses_the_pair_results_of_the_first(
    client_factory: Callable[..., TestClient],
    settings_factory: Callable[..., Settings],
    make_map: Callable[..., dict[str, Any]],
    real_engine: None,
) -> None:
    client = client_factory(merge_in_api=False)
    for i in range(3):
        client.post(URL.format(robot=f"r{i}"), json=make_map(f"r{i}", nodes=5, offset=2.0 * i))
    settings = settings_factory(share_pair_results=True, worker_affinity_s=0.0)  # any worker
    first = _worker(settings)
    try:
        assert first.step()
        assert first.scheduler.pair_new == 3
        assert first.scheduler.pair_hits == 0
    finally:
        first.close()
    # a new robot; a worker with empty caches (another process) merges next
    service.merge_job.configure_caches(1 << 24, 1 << 24, 1 << 24)
    client.post(URL.format(robot="r3"), json=make_map("r3", nodes=5, offset=6.0))
    second = _worker(settings)
    try:
        assert second.step()
        assert second.scheduler.pair_hits == 3  # r0-r1, r0-r2, r1-r2 from the database
        assert second.scheduler.pair_new == 3  # only r3's pairs were matched
        assert PairStore(second.store).count() == 6
    finally:
        second.close()


def test_a_worker_without_the_spaces_results_starts_from_the_stored_latest_ones(
    client_factory: Callable[..., TestClient],
    settings_factory: Callable[..., Settings],
    make_map: Callable[..., dict[str, Any]],
    real_engine: None,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    client = client_factory(merge_in_api=False)
    for i in range(3):
        client.post(URL.format(robot=f"r{i}"), json=make_map(f"r{i}", nodes=5, offset=2.0 * i))
    settings = settings_factory(share_pair_results=True, worker_affinity_s=0.0)  # any worker
    first = _worker(settings)
    try:
        assert first.step()
    finally:
        first.close()
    calls = [0]
    original = merging.merge.match_pair

    def counted(*args: Any, **kwargs: Any) -> Any:
        calls[0] += 1
        return original(*args, **kwargs)

    monkeypatch.setattr(merging.merge, "match_pair", counted)
    # r1 posts its next seq (the same landmarks and grid: a new body and digest); a
    # worker with empty caches (another process) merges next
    service.merge_job.configure_caches(1 << 24, 1 << 24, 1 << 24)
    client.post(URL.format(robot="r1"), json=make_map("r1", 2, nodes=5, offset=2.0))
    second = _worker(settings)
    try:
        assert second.step()
        assert second.scheduler.pair_hits == 1  # r0-r2 by the maps' digests
        assert second.scheduler.pair_previous == 2  # r0-r1, r1-r2 by robot ids
        assert second.scheduler.pair_new == 2
        assert calls[0] == 0  # nothing the decision reads changed: no pair matched again
        # the old r1 map's results were replaced as the pairs' latest: pruned
        assert PairStore(second.store).prune() == 2
        assert PairStore(second.store).count() == 3
    finally:
        second.close()


def test_a_failing_merge_is_released_with_a_backoff(
    client_factory: Callable[..., TestClient],
    settings_factory: Callable[..., Settings],
    make_map: Callable[..., dict[str, Any]],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    client = client_factory(merge_in_api=False)
    client.post(URL.format(robot="r1"), json=make_map("r1"))
    worker = _worker(settings_factory())

    def broken(_space: str) -> Any:
        raise RuntimeError("engine exploded")

    monkeypatch.setattr(worker.scheduler, "merge_once", broken)
    try:
        assert worker.step()
        job = worker.jobs.job("lab")
        assert job is not None
        assert job.worker is None
        assert job.attempts == 1
        assert job.last_error == "RuntimeError: engine exploded"
        assert not worker.step()  # waits for its backoff
    finally:
        worker.close()


def test_a_merge_stopped_at_its_soft_deadline_goes_on_and_lands(
    client_factory: Callable[..., TestClient],
    settings_factory: Callable[..., Settings],
    make_map: Callable[..., dict[str, Any]],
    wait_merged: Any,
    real_engine: None,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import dataclasses

    import service.merge_worker

    client = client_factory(merge_in_api=False)
    for i in range(3):
        client.post(URL.format(robot=f"r{i}"), json=make_map(f"r{i}", nodes=5, offset=2.0 * i))
    original = service.merge_job.run_merge
    stops = [0]

    def first_stopped(job: Any) -> Any:
        if stops[0] == 0:  # the first attempt runs out of its time before any search
            stops[0] += 1
            return original(dataclasses.replace(job, stop_after_s=-1.0))
        return original(job)

    monkeypatch.setattr(service.merge_worker.merge_job, "run_merge", first_stopped)
    worker = _worker(settings_factory())
    try:
        assert worker.step()
        assert stops[0] == 1
        assert worker.stats.merged == 1  # the second attempt went on and landed
        row = worker.store.space("lab")
        assert row is not None
        assert row.merged_version == row.revision
    finally:
        worker.close()
