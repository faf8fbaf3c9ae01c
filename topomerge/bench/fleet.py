"""``topomerge bench fleet``: API replicas and merge workers on PostgreSQL, under load and
under faults (kill -9 of a worker and of an API process)."""

from __future__ import annotations

import json
import os
import platform
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import typer

from topomerge.bench.service.measure import percentile
from topomerge.bench.service.processes import Server, start_server

__all__ = ["command", "run_fleet"]

_POST = "/v1/spaces/{space}/robots/{robot}/maps"
_MAP = "/v1/spaces/{space}/map"


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


@dataclass
class _Load:
    """What the clients saw in one load period."""

    post_ms: list[float] = field(default_factory=list)
    get_ms: list[float] = field(default_factory=list)
    errors: int = 0
    acked: dict[tuple[str, str], int] = field(default_factory=dict)
    """(space, robot) to the highest acknowledged seq."""
    revision: dict[str, int] = field(default_factory=dict)
    """Space to the highest acknowledged revision (the post answer's merged_version)."""
    lock: threading.Lock = field(default_factory=threading.Lock)


class _Fleet:
    """The processes: API replicas (``serve --no-worker``) and ``topomerge worker``s."""

    def __init__(self, db: str, workdir: Path, apis: int, workers: int) -> None:
        self.schema = f"bench_fleet_{os.getpid()}_{uuid.uuid4().hex[:6]}"
        self.env = {
            "TOPOMERGE_DATABASE_SCHEMA": self.schema,
            "TOPOMERGE_MERGE_PROCESSES": "1",
            "TOPOMERGE_POLL_INTERVAL_S": "0.2",
            "TOPOMERGE_WORKER_LEASE_S": "3",
            # a cold merge of the big space takes minutes on a small machine (100 robots:
            # 4950 pairs, over half an hour on the loaded 2-core VM): do not let the 60 s
            # default budget leave robots out of it
            "TOPOMERGE_MERGE_TIMEOUT_S": "3600",  # the most settings allow
        }
        self.db = db
        self.workdir = workdir
        cli = [sys.executable, "-m", "topomerge.cli.main"]
        self.apis: list[Server] = [
            start_server(
                [*cli, "serve", "--no-worker", "--port", "0", "--db", db],
                workdir / f"api-{i}.log",
                self.env,
            )
            for i in range(apis)
        ]
        self.workers: list[subprocess.Popen[bytes]] = []
        for i in range(workers):
            with (workdir / f"worker-{i}.log").open("wb") as log:
                self.workers.append(
                    subprocess.Popen(
                        [*cli, "worker", "--db", db],
                        stdout=log,
                        stderr=subprocess.STDOUT,
                        env={**os.environ, **self.env},
                        start_new_session=True,
                    )
                )

    def signal_workers(self, sig: signal.Signals) -> None:
        for worker in self.workers:
            if worker.poll() is None:
                os.killpg(worker.pid, sig)

    def stop(self) -> None:
        self.signal_workers(signal.SIGCONT)
        for worker in self.workers:
            if worker.poll() is None:
                os.killpg(worker.pid, signal.SIGKILL)
                worker.wait(10.0)
        for api in self.apis:
            if api.process.poll() is None:
                os.killpg(api.process.pid, signal.SIGKILL)
                api.process.wait(10.0)
        from sqlalchemy import create_engine, text

        engine = create_engine(self.db)
        with engine.begin() as conn:
            conn.execute(text(f'DROP SCHEMA IF EXISTS "{self.schema}" CASCADE'))
        engine.dispose()


def _robot_ids(templates: list[list[bytes]]) -> list[str]:
    return [str(json.loads(variants[0])["robot_id"]) for variants in templates]


def _alive_urls(fleet: _Fleet) -> list[str]:
    return [a.base_url for a in fleet.apis if a.process.poll() is None]


def _run_load(
    fleet: _Fleet,
    templates: list[list[bytes]],
    spaces: list[str],
    seconds: float,
    interval: float,
    seq0: int,
    load: _Load,
    events: list[tuple[float, Any]] | None = None,
) -> None:
    """Each robot of each space posts every ``interval`` s (its phase random) and one
    reader per space GETs the map every ``interval / 2`` s, for ``seconds``; requests
    go to the live API replicas in turn (a client that saw an error tries the next)."""
    import httpx

    from topomerge.bench.service.fleet import with_seq

    start = time.monotonic()
    stop_at = start + seconds
    rng = random.Random(seq0)
    jobs: list[tuple[float, str, str | None, int]] = []
    ids = _robot_ids(templates)
    for space in spaces:
        for r, _ in enumerate(templates):
            phase = rng.uniform(0.0, interval)
            k = 0
            while phase + k * interval < seconds:
                jobs.append((phase + k * interval, space, ids[r], seq0 + k))
                k += 1
        k = 0
        while k * interval / 2 < seconds:
            jobs.append((rng.uniform(0.0, interval / 2) + k * interval / 2, space, None, 0))
            k += 1
    jobs.sort()
    events = sorted(events or [], key=lambda e: e[0])
    cursor = [0]
    cursor_lock = threading.Lock()

    def client_thread(index: int) -> None:
        with httpx.Client(timeout=10.0) as client:
            turn = index
            while True:
                with cursor_lock:
                    if cursor[0] >= len(jobs):
                        return
                    at, space, robot, seq = jobs[cursor[0]]
                    cursor[0] += 1
                delay = start + at - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                if time.monotonic() > stop_at:
                    return
                urls = _alive_urls(fleet)
                if not urls:  # every API process is down: a failed request, not a crash
                    with load.lock:
                        load.errors += 1
                    continue
                for _attempt in range(2):
                    turn += 1
                    base = urls[turn % len(urls)]
                    t0 = time.perf_counter()
                    try:
                        if robot is None:
                            answer = client.get(base + _MAP.format(space=space))
                            ok = answer.status_code in (200, 404)
                        else:
                            r = ids.index(robot)
                            body = with_seq(templates[r][seq % len(templates[r])], seq)
                            answer = client.post(
                                base + _POST.format(space=space, robot=robot),
                                content=body,
                                headers={"content-type": "application/json"},
                            )
                            ok = answer.status_code in (200, 201, 202)
                    except httpx.HTTPError:
                        ok = False
                    ms = 1000.0 * (time.perf_counter() - t0)
                    with load.lock:
                        if not ok:
                            load.errors += 1
                            continue
                        if robot is None:
                            load.get_ms.append(ms)
                        else:
                            load.post_ms.append(ms)
                            key = (space, robot)
                            load.acked[key] = max(load.acked.get(key, 0), seq)
                            revision = int(answer.json()["merged_version"])
                            load.revision[space] = max(load.revision.get(space, 0), revision)
                    break

    threads = [threading.Thread(target=client_thread, args=(i,)) for i in range(16)]
    for thread in threads:
        thread.start()
    for at, action in events:
        delay = start + at - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        action()
    for thread in threads:
        thread.join()


def _catch_up(fleet: _Fleet, load: _Load, timeout: float) -> tuple[int, int]:
    """Wait until every space's merged map holds every acknowledged seq; returns (lost
    posts, stuck spaces) at the end of ``timeout``."""
    import httpx

    deadline = time.monotonic() + timeout
    missing: dict[str, int] = {}
    with httpx.Client(timeout=10.0) as client:
        while True:
            base = _alive_urls(fleet)[0]
            missing = {}
            for space in sorted(load.revision):
                answer = client.get(base + _MAP.format(space=space))
                merged: dict[str, int] = {}
                if answer.status_code == 200:
                    merged = {r["robot_id"]: r["seq"] for r in answer.json()["robots"]}
                behind = sum(
                    1
                    for (s, robot), seq in load.acked.items()
                    if s == space and merged.get(robot, -1) < seq
                )
                if behind:
                    missing[space] = behind
            if not missing or time.monotonic() > deadline:
                break
            time.sleep(0.5)
    return sum(missing.values()), len(missing)


def _one_space(fleet: _Fleet, templates: list[list[bytes]], posts: int) -> dict[str, Any]:
    """One space of many robots: after it caught up, single posts one at a time; per
    post the engine's merge time (stored with the merged version) and the freshness
    (answer to the first GET serving a version that includes it)."""
    import httpx

    from service.storage import Store, create_storage_engine
    from topomerge.bench.service.fleet import with_seq

    store = Store(create_storage_engine(fleet.db, schema=fleet.schema), schema=fleet.schema)
    space = "big"
    ids = _robot_ids(templates)
    merge_ms: list[float] = []
    fresh_ms: list[float] = []
    try:
        with httpx.Client(timeout=30.0) as client:
            base = _alive_urls(fleet)[0]
            revision = 0
            for r, variants in enumerate(templates):
                answer = client.post(
                    base + _POST.format(space=space, robot=ids[r]),
                    content=with_seq(variants[0], 1),
                    headers={"content-type": "application/json"},
                )
                revision = _revision(answer)
            _wait_version(client, base, space, revision, 7200.0)
            rng = random.Random(7)
            for k in range(posts):
                r = rng.randrange(len(templates))
                body = with_seq(templates[r][1 + k % (len(templates[r]) - 1)], 2 + k)
                answer = client.post(
                    base + _POST.format(space=space, robot=ids[r]),
                    content=body,
                    headers={"content-type": "application/json"},
                )
                acked = time.perf_counter()
                revision = _revision(answer)
                version = _wait_version(client, base, space, revision, 600.0)
                fresh_ms.append(1000.0 * (time.perf_counter() - acked))
                row = store.merged(space, version)
                if row is not None:
                    merge_ms.append(1000.0 * row.merge_seconds)
    finally:
        store.dispose()
    return {
        "robots": len(templates),
        "posts": posts,
        "merge_after_post_ms_median": percentile(merge_ms, 50),
        "merge_after_post_ms_p99": percentile(merge_ms, 99),
        "freshness_p99_ms": percentile(fresh_ms, 99),
        "freshness_ms_median": percentile(fresh_ms, 50),
        "merge_after_post_ms": [round(ms, 1) for ms in merge_ms],
    }


def _revision(answer: Any) -> int:
    """The revision a post answer acknowledged (raises with the answer when refused)."""
    if answer.status_code not in (200, 201, 202):
        raise RuntimeError(f"post refused: {answer.status_code} {answer.text[:300]}")
    return int(answer.json()["merged_version"])


def _wait_version(client: Any, base: str, space: str, version: int, timeout: float) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        answer = client.get(base + _MAP.format(space=space))
        if answer.status_code == 200:
            served = int(answer.headers["x-merged-version"])
            if served >= version:
                return served
        time.sleep(0.02)
    raise RuntimeError(f"space {space!r} did not reach version {version} in {timeout:g} s")


def run_fleet(
    db: str,
    *,
    spaces: int = 50,
    robots: int = 10,
    big_robots: int = 100,
    big_posts: int = 20,
    seconds: float = 20.0,
    interval: float = 5.0,
    nodes: int = 12,
    rng: int = 0,
    big_only: bool = False,
    logs: Path | None = None,
) -> dict[str, Any]:
    """Run every part of the benchmark against fresh processes; returns the JSON values.

    Parts: ``spaces_50x10`` (``spaces`` x ``robots`` posting every ``interval`` s and a
    reader per space, through 2 API replicas and 2 workers), ``contention_ratio_get_p99``
    (GET p99 of that load over GET p99 of the same load with the workers stopped by
    SIGSTOP, same run), ``fault`` (the load again; kill -9 of worker 0 at a third and of
    API 0 at two thirds; then catch-up), ``robots_100`` (one space of ``big_robots``).
    With ``big_only`` only the last part runs; with ``logs`` the processes' logs are
    copied there at the end.
    """
    from schemas import MAX_ROBOTS_PER_SPACE
    from topomerge.bench.service.fleet import generate_fleet

    if big_robots > MAX_ROBOTS_PER_SPACE:
        raise ValueError(f"a space holds at most {MAX_ROBOTS_PER_SPACE} robots")
    small = generate_fleet(robots, nodes=nodes, grid_side=120, variants=3, rng=rng)
    names = [f"s{i:02d}" for i in range(spaces)]
    out: dict[str, Any] = {
        "cpu_model": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "load_average_start": list(os.getloadavg()),
    }
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        fleet = _Fleet(db, Path(tmp), apis=2, workers=2)
        try:
            if not big_only:
                _run_small_spaces(fleet, small, names, seconds, interval, spaces, robots, out)
            big = generate_fleet(big_robots, nodes=nodes, grid_side=120, variants=3, rng=rng + 1)
            out["robots_100"] = _one_space(fleet, big, big_posts)
        finally:
            fleet.stop()
            if logs is not None:
                logs.mkdir(parents=True, exist_ok=True)
                for log in Path(tmp).glob("*.log"):
                    shutil.copy(log, logs / log.name)
    out["load_average_end"] = list(os.getloadavg())
    return out


def _run_small_spaces(
    fleet: _Fleet,
    small: list[list[bytes]],
    names: list[str],
    seconds: float,
    interval: float,
    spaces: int,
    robots: int,
    out: dict[str, Any],
) -> None:
    """The parts ``spaces_50x10``, ``contention_ratio_*`` and ``fault`` into ``out``."""
    running = _Load()
    _run_load(fleet, small, names, seconds, interval, 1, running)
    out["spaces_50x10"] = {
        "spaces": spaces,
        "robots": robots,
        "seconds": seconds,
        "errors": running.errors,
        "posts": len(running.post_ms),
        "gets": len(running.get_ms),
        "post_p99_ms": percentile(running.post_ms, 99),
        "get_p99_ms": percentile(running.get_ms, 99),
    }
    _catch_up(fleet, running, 300.0)
    paused = _Load()
    fleet.signal_workers(signal.SIGSTOP)
    try:
        _run_load(fleet, small, names, seconds, interval, 1000, paused)
    finally:
        fleet.signal_workers(signal.SIGCONT)
    get_running, get_paused = percentile(running.get_ms, 99), percentile(paused.get_ms, 99)
    out["contention_ratio_get_p99"] = (
        get_running / get_paused if get_running and get_paused else None
    )
    out["contention_ratio_post_p99"] = _ratio(running.post_ms, paused.post_ms)
    out["paused_get_p99_ms"] = get_paused
    _catch_up(fleet, paused, 300.0)
    fault = _Load()

    def kill_worker() -> None:
        os.killpg(fleet.workers[0].pid, signal.SIGKILL)

    def kill_api() -> None:
        os.killpg(fleet.apis[0].process.pid, signal.SIGKILL)

    events = [(seconds / 3, kill_worker), (2 * seconds / 3, kill_api)]
    _run_load(fleet, small, names, seconds, interval, 2000, fault, events)
    lost, stuck = _catch_up(fleet, fault, 300.0)
    out["fault"] = {
        "acknowledged_posts": len(fault.post_ms),
        "lost_posts": lost,
        "stuck_spaces": stuck,
        "client_errors": fault.errors,
    }


def _ratio(running: list[float], paused: list[float]) -> float | None:
    a, b = percentile(running, 99), percentile(paused, 99)
    return a / b if a and b else None


def command(
    db: Annotated[str, typer.Option(help="PostgreSQL URL (a fresh schema is used).")],
    json_out: Annotated[Path, typer.Option("--json", help="Where to write the results.")] = Path(
        "out/bench_fleet.json"
    ),
    spaces: Annotated[int, typer.Option(min=1)] = 50,
    robots: Annotated[int, typer.Option(min=2)] = 10,
    big_robots: Annotated[int, typer.Option(min=2, help="Robots of the one big space.")] = 100,
    big_posts: Annotated[int, typer.Option(min=1)] = 20,
    seconds: Annotated[float, typer.Option(help="Length of each load period, s.")] = 20.0,
    interval: Annotated[float, typer.Option(help="Each robot posts this often, s.")] = 5.0,
    big_only: Annotated[
        bool, typer.Option("--big-only", help="Run only the one big space (robots_100).")
    ] = False,
    logs: Annotated[
        Path | None, typer.Option(help="Copy the API and worker logs into this folder.")
    ] = None,
) -> None:
    """API replicas and merge workers on PostgreSQL: load, contention, faults, one big space.

    Starts 2 `serve --no-worker` and 2 `worker` processes on this machine (so clients,
    APIs, workers and PostgreSQL share its cores).

    Example: [bold]topomerge bench fleet --db postgresql+psycopg://postgres@127.0.0.1/test
    --json out/bench_fleet.json[/bold]
    """
    values = run_fleet(
        db,
        spaces=spaces,
        robots=robots,
        big_robots=big_robots,
        big_posts=big_posts,
        seconds=seconds,
        interval=interval,
        big_only=big_only,
        logs=logs,
    )
    json_out.parent.mkdir(parents=True, exist_ok=True)
    json_out.write_text(json.dumps(values, indent=2) + "\n", encoding="utf-8")
    typer.echo(json.dumps(values, indent=2))
