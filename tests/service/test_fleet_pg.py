"""Two `topomerge worker` processes on PostgreSQL behind an API-only replica: kill -9 one
in the middle of a merge, and the space still catches up with every acknowledged post."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from service.storage import Store, create_storage_engine
from service.storage.jobs import JobQueue

SPACE = "fleet"
ROBOTS = 6


@pytest.fixture
def spawn_worker(tmp_path: Path) -> Iterator[Callable[..., subprocess.Popen[bytes]]]:
    """Start `topomerge worker --db URL` subprocesses (own process groups), killed after."""
    started: list[subprocess.Popen[bytes]] = []

    def spawn(url: str, schema: str, lease: float) -> subprocess.Popen[bytes]:
        log = (tmp_path / f"worker-{len(started)}.log").open("wb")
        env = {
            **os.environ,
            "TOPOMERGE_DATABASE_SCHEMA": schema,
            "TOPOMERGE_MERGE_PROCESSES": "0",
            "TOPOMERGE_POLL_INTERVAL_S": "0.05",
            # either worker may take the space at any merge (the test waits for the
            # victim to hold it), not only the one that merged it last
            "TOPOMERGE_WORKER_AFFINITY_S": "0",
        }
        command = [sys.executable, "-m", "topomerge.cli.main", "worker", "--db", url]
        process = subprocess.Popen(
            [*command, "--lease", str(lease)],
            stdout=log,
            stderr=subprocess.STDOUT,
            env=env,
            cwd=tmp_path,
            start_new_session=True,
        )
        started.append(process)
        return process

    yield spawn
    for process in started:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(10.0)


def _post_round(client: httpx.Client, make_map: Any, seq: int) -> dict[str, int]:
    """Every robot posts seq; returns robot id to acknowledged seq (and the revision)."""
    acked: dict[str, int] = {}
    for i in range(ROBOTS):
        body = make_map(f"r{i}", seq, nodes=4 + seq, offset=2.0 * i, rng=seq + 10 * i)
        answer = client.post(f"/v1/spaces/{SPACE}/robots/r{i}/maps", json=body)
        assert answer.status_code in (200, 201, 202), answer.text
        acked[f"r{i}"] = seq
        acked["_revision"] = answer.json()["merged_version"]
    return acked


@pytest.mark.postgres
def test_a_killed_worker_mid_merge_loses_no_acknowledged_post(
    spawn_service: Callable[..., Any],
    spawn_worker: Callable[..., subprocess.Popen[bytes]],
    make_map: Any,
    pg_url: str,
    pg_schema: str,
    tmp_path: Path,
) -> None:
    api = spawn_service(pg_url, TOPOMERGE_DATABASE_SCHEMA=pg_schema, TOPOMERGE_MERGE_IN_API="0")
    store = Store(create_storage_engine(pg_url, schema=pg_schema), schema=pg_schema)
    jobs = JobQueue(store)
    victim = spawn_worker(pg_url, pg_schema, 1.0)
    other = spawn_worker(pg_url, pg_schema, 1.0)
    killed_holding = False
    try:
        with httpx.Client(base_url=api.base_url, timeout=10.0) as client:
            acked: dict[str, int] = {}
            for seq in range(1, 15):
                acked = _post_round(client, make_map, seq)
                # wait (briefly) for the victim to hold this space's merge, then kill it
                deadline = time.monotonic() + 5.0
                while time.monotonic() < deadline:
                    job = jobs.job(SPACE)
                    if job is not None and job.worker and f":{victim.pid}:" in job.worker:
                        os.killpg(victim.pid, signal.SIGKILL)
                        victim.wait(10.0)
                        killed_holding = True
                        break
                    time.sleep(0.005)
                if killed_holding:
                    break
            assert killed_holding, "the victim never held the merge (the test did nothing)"
            # posts acknowledged after the kill are merged too (by the other worker)
            acked = _post_round(client, make_map, 20)
            deadline = time.monotonic() + 60.0
            merged: dict[str, Any] = {}
            while time.monotonic() < deadline:
                answer = client.get(f"/v1/spaces/{SPACE}/map")
                if (
                    answer.status_code == 200
                    and int(answer.headers["x-merged-version"]) >= acked["_revision"]
                ):
                    merged = answer.json()
                    break
                time.sleep(0.05)
            logs = "\n".join(p.read_text() for p in sorted(tmp_path.glob("worker-*.log")))
            assert merged, f"the space never caught up:\n{logs}\n{api.log()}"
        seqs = {r["robot_id"]: r["seq"] for r in merged["robots"]}
        assert seqs == {f"r{i}": 20 for i in range(ROBOTS)}
        assert other.poll() is None
        job = jobs.job(SPACE)
        assert job is not None
        assert job.worker is None or f":{other.pid}:" in job.worker
    finally:
        store.dispose()
