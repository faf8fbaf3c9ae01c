"""A busy database: bounded lock waits answer 503 with Retry-After, and /readyz says so;
a merge that never ends is reported as stuck."""

from __future__ import annotations

import sqlite3
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

import service.merge_job

URL = "/v1/spaces/lab/robots/r1/maps"


def test_a_write_behind_a_held_writer_queue_is_503_with_retry_after(
    client_factory: Any, make_map: Any
) -> None:
    client = client_factory(database_lock_timeout_s=0.2)
    store = client.app.state.runtime.store  # type: ignore[attr-defined]
    assert store._sqlite_writer.acquire()
    try:
        answer = client.post(URL, json=make_map())
    finally:
        store._sqlite_writer.release()
    assert answer.status_code == 503
    assert answer.headers["retry-after"] == "1"
    assert answer.json()["error"] == "busy"
    ready = client.get("/readyz")
    assert ready.status_code == 503
    assert "writes failed" in ready.json()["database"]
    assert client.post(URL, json=make_map()).status_code == 202


def test_a_write_behind_another_process_lock_is_503(
    client_factory: Any, make_map: Any, tmp_path: Path
) -> None:
    client = client_factory(database_lock_timeout_s=0.2)
    assert client.post(URL, json=make_map(seq=1)).status_code == 202
    other = sqlite3.connect(tmp_path / "topomerge.db", isolation_level=None)
    other.execute("BEGIN IMMEDIATE")
    try:
        answer = client.post(URL, json=make_map(seq=2))
    finally:
        other.execute("ROLLBACK")
        other.close()
    assert answer.status_code == 503
    assert answer.headers["retry-after"] == "1"
    assert client.post(URL, json=make_map(seq=2)).status_code == 202


def test_a_merge_that_never_ends_makes_readyz_report_it(
    client_factory: Any, make_map: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    release = threading.Event()

    def hangs(*_args: Any, **_kwargs: Any) -> Any:
        release.wait(30.0)
        raise RuntimeError("released")

    monkeypatch.setattr(service.merge_job, "merge_maps", hangs)
    client: TestClient = client_factory(merge_timeout_s=0.1)
    try:
        assert client.post(URL, json=make_map()).status_code == 202
        deadline = time.monotonic() + 20.0
        ready = client.get("/readyz")
        while ready.status_code == 200 and time.monotonic() < deadline:
            time.sleep(0.05)
            ready = client.get("/readyz")
        assert ready.status_code == 503
        assert ready.json()["merge_worker"].startswith("stuck: the merge of space 'lab'")
        assert ready.json()["database"] == "ok"
    finally:
        release.set()
