"""One run of the service benchmark: start the servers, drive the load, measure."""

from __future__ import annotations

import asyncio
import bisect
import math
import os
import platform
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from topomerge.bench.service.fleet import generate_fleet, with_seq
from topomerge.bench.service.load import Record, poll_rate, reader, robot
from topomerge.bench.service.processes import BASELINE_FACTORY, start_server
from topomerge.bench.service.prometheus import sample_sum, server_quantile

__all__ = [
    "TARGET_FRESHNESS_P99_MS",
    "TARGET_GET_P99_MS",
    "TARGET_GET_RPS_SHARE",
    "TARGET_POST_P99_MS",
    "BenchResult",
    "freshness",
    "percentile",
    "run_benchmark",
]

_WARMUP_TIMEOUT_S = 900.0
"""Longest wait for the first merge of every robot before the measured phase, s."""

# Targets (recorded in BENCHMARKS.md).
TARGET_POST_P99_MS = 100.0
TARGET_GET_P99_MS = 20.0
TARGET_FRESHNESS_P99_MS = 1000.0
TARGET_GET_RPS_SHARE = 0.5
"""GET rps at least this share of the bare endpoint's."""
_POST_ROUTE = "/v1/spaces/{space}/robots/{robot_id}/maps"
_MAP_ROUTE = "/v1/spaces/{space}/map"


def freshness(acks: list[tuple[float, int]], seen: list[tuple[float, int]]) -> list[float]:
    """Per acknowledged post, ms from its answer to the first GET serving a version that
    includes it (inf when never seen)."""
    seen = sorted(seen)
    times = [t for t, _ in seen]
    running: list[int] = []
    best = -1
    for _, version in seen:
        best = max(best, version)
        running.append(best)
    out = []
    for t_ack, version in acks:
        lo = bisect.bisect_left(times, t_ack)
        i = bisect.bisect_left(running, version, lo=lo)
        out.append(1000.0 * max(0.0, times[i] - t_ack) if i < len(seen) else math.inf)
    return out


def percentile(values: list[float], q: float) -> float | None:
    """The ``q`` percentile (nearest rank: always one of the values); None without values
    or when it is infinite (a post never seen merged: ``unobserved_posts`` counts them)."""
    if not values:
        return None
    value = float(np.percentile(np.asarray(values, dtype=float), q, method="inverted_cdf"))
    return value if math.isfinite(value) else None


@dataclass
class BenchResult:
    """The figures of one run (also the JSON written by the command)."""

    values: dict[str, Any]


def run_benchmark(
    *,
    robots: int = 20,
    seconds: float = 30.0,
    readers: int = 4,
    reader_hz: float = 20.0,
    nodes: int = 60,
    grid_side: int = 400,
    saturation_seconds: float | None = None,
    db: str | None = None,
    seed: int = 0,
    progress: bool = True,
) -> BenchResult:
    """Run the service benchmark; see the module docstring.

    Parameters
    ----------
    robots : int
        Simulated robots, each posting at 1 Hz.
    seconds : float
        Length of the measured phase.
    readers : int
        Concurrent readers of GET /map.
    reader_hz : float
        Each reader's poll rate in the measured phase (latency and freshness).
    nodes, grid_side : int
        Landmarks and grid cells per side of each posted map.
    saturation_seconds : float, optional
        Length of the throughput phases (robots still posting, readers back to back;
        then the bare endpoint alone); ``min(seconds, 10)`` when omitted.
    db : str, optional
        Database URL for the service (TOPOMERGE_DATABASE_SCHEMA applies); a fresh SQLite
        file when omitted. The run uses a space of its own.
    seed : int
        Seed of the generated building and the robots' phases.
    progress : bool
        Show a progress bar.

    Returns
    -------
    BenchResult
    """
    import httpx

    fleet = generate_fleet(robots, nodes=nodes, grid_side=grid_side, rng=seed)
    gen = np.random.default_rng(seed + 1)
    span = saturation_seconds if saturation_seconds is not None else min(seconds, 10.0)
    # a space of its own, so a run against a shared database never meets an earlier run
    space = f"bench-{os.getpid()}-{int(time.time())}"
    body_bytes = statistics.mean(len(s) for snaps in fleet for s in snaps)
    with tempfile.TemporaryDirectory(prefix="topomerge-bench-") as tmp:
        work = Path(tmp)
        command = [sys.executable, "-m", "topomerge.cli.main", "serve", "--port", "0"]
        command += ["--db", db or str(work / "bench.db")]
        # INFO: the server's "running on" line names its port
        service = start_server(command, work / "service.log", {"TOPOMERGE_LOG_LEVEL": "INFO"})
        try:
            for _ in range(600):
                if httpx.get(f"{service.base_url}/readyz", timeout=5.0).status_code == 200:
                    break
                time.sleep(0.1)
            values = asyncio.run(
                _measure(
                    service.base_url, space, fleet, seconds, span, readers, reader_hz, gen, progress
                )
            )
            metrics = httpx.get(f"{service.base_url}/metrics", timeout=10.0).text
            payload = httpx.get(f"{service.base_url}/v1/spaces/{space}/map", timeout=10.0)
        finally:
            service.stop()
        (work / "payload.json").write_bytes(payload.content)
        baseline = start_server(
            [
                sys.executable,
                "-m",
                "uvicorn",
                "--factory",
                BASELINE_FACTORY,
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-access-log",
                "--log-level",
                "info",
            ],
            work / "baseline.log",
            {"TOPOMERGE_BENCH_PAYLOAD": str(work / "payload.json")},
        )
        try:
            count, latencies, base_errors = asyncio.run(
                poll_rate(f"{baseline.base_url}/map", readers, span)
            )
            # the same paced readers as the measured phase: the latency floor of this
            # client on this machine
            _, paced_latencies, paced_errors = asyncio.run(
                poll_rate(f"{baseline.base_url}/map", readers, span, reader_hz)
            )
            base_errors += paced_errors
        finally:
            baseline.stop()
    merges = sample_sum(metrics, "topomerge_merges_total", outcome="merged")
    merge_sum = sample_sum(metrics, "topomerge_merge_duration_seconds_sum")
    merge_count = sample_sum(metrics, "topomerge_merge_duration_seconds_count")
    values.update(
        {
            "baseline_rps": count / span,
            "baseline_saturated_get_p50_ms": percentile(latencies, 50),
            "baseline_saturated_get_p99_ms": percentile(latencies, 99),
            "baseline_get_p50_ms": percentile(paced_latencies, 50),
            "baseline_get_p99_ms": percentile(paced_latencies, 99),
            "baseline_errors": base_errors,
            "server_post_p50_ms_at_most": server_quantile(metrics, "POST", _POST_ROUTE, 0.5),
            "server_post_p99_ms_at_most": server_quantile(metrics, "POST", _POST_ROUTE, 0.99),
            "server_get_p50_ms_at_most": server_quantile(metrics, "GET", _MAP_ROUTE, 0.5),
            "server_get_p99_ms_at_most": server_quantile(metrics, "GET", _MAP_ROUTE, 0.99),
            "merges": int(merges or 0),
            "merge_mean_ms": (
                1000.0 * merge_sum / merge_count if merge_sum is not None and merge_count else None
            ),
            "merged_map_bytes": len(payload.content),
            "post_body_bytes": int(body_bytes),
            "nodes_per_map": nodes,
            "grid_cells_per_map": grid_side * grid_side,
            "database": "postgresql" if db and db.startswith("postgresql") else "sqlite",
            "machine": {
                "platform": platform.platform(),
                "python": platform.python_version(),
                "cpus": os.cpu_count(),
                "processor": platform.processor() or platform.machine(),
            },
        }
    )
    values["get_rps_share_of_baseline"] = (
        values["get_rps"] / values["baseline_rps"] if values["baseline_rps"] else None
    )
    return BenchResult(values)


async def _measure(
    base: str,
    space: str,
    fleet: list[list[bytes]],
    seconds: float,
    saturate: float,
    readers: int,
    reader_hz: float,
    gen: np.random.Generator,
    progress: bool,
) -> dict[str, Any]:
    import httpx
    from rich.progress import Progress

    url_map = f"{base}/v1/spaces/{space}/map"
    limits = httpx.Limits(max_connections=len(fleet) + readers + 8)
    async with httpx.AsyncClient(timeout=30.0, limits=limits) as client:
        # warm-up (not measured): every robot posts once, then the first merge lands
        acks = await asyncio.gather(
            *(
                client.post(
                    f"{base}/v1/spaces/{space}/robots/r{r:02d}/maps",
                    content=with_seq(snaps[0], 1),
                    headers={"content-type": "application/json"},
                )
                for r, snaps in enumerate(fleet)
            )
        )
        wanted = max(int(a.json()["merged_version"]) for a in acks)
        # the first merge of every robot is a cold one (every pair searched, every pair of
        # grids registered): it is waited for, timed and reported apart, so the measured
        # phase sees the steady state of robots that post again
        warm_start = time.perf_counter()
        deadline = warm_start + _WARMUP_TIMEOUT_S
        if progress:
            print(f"waiting for the first merge of {len(fleet)} robots ...", file=sys.stderr)
        warmed = False
        while time.perf_counter() < deadline:
            answer = await client.get(url_map)
            if answer.status_code == 200 and int(answer.headers["x-merged-version"]) >= wanted:
                warmed = True
                break
            await asyncio.sleep(0.1)
        warmup_seconds = time.perf_counter() - warm_start
        record = Record()
        t_start = time.perf_counter()
        t_paced = t_start + seconds  # paced readers: latency and freshness
        t_end = t_paced + saturate  # then back-to-back readers: throughput
        stop_paced, stop_saturated = asyncio.Event(), asyncio.Event()
        robot_tasks = [
            asyncio.create_task(
                robot(
                    client,
                    f"{base}/v1/spaces/{space}/robots/r{r:02d}/maps",
                    snaps,
                    1,
                    float(gen.uniform(0.0, 1.0)),
                    t_end,
                    record,
                )
            )
            for r, snaps in enumerate(fleet)
        ]
        paced = [
            asyncio.create_task(
                reader(client, url_map, t_paced, stop_paced, record, record.get_ms, reader_hz)
            )
            for _ in range(readers)
        ]
        acks_before = 0
        with Progress(transient=True, disable=not progress) as bar:
            job = bar.add_task("robots posting, readers polling", total=seconds + saturate)
            while time.perf_counter() < t_paced:
                await asyncio.sleep(0.25)
                bar.update(job, completed=time.perf_counter() - t_start)
            stop_paced.set()
            await asyncio.gather(*paced)
            acks_before = len(record.acks)
            saturated = [
                asyncio.create_task(
                    reader(client, url_map, t_end, stop_saturated, record, record.saturated_ms, 0)
                )
                for _ in range(readers)
            ]
            while time.perf_counter() < t_end:
                await asyncio.sleep(0.25)
                bar.update(job, completed=time.perf_counter() - t_start)
            await asyncio.gather(*robot_tasks)
            saturated_count = sum(await _stop(stop_saturated, saturated))
        # drain: keep reading until the paced phase's last post is served (at most 15 s)
        paced_acks = record.acks[:acks_before]
        last = max((v for _, v in paced_acks), default=0)
        stop_drain = asyncio.Event()
        drain = asyncio.create_task(
            reader(client, url_map, 0.0, stop_drain, record, [], reader_hz or 20.0)
        )
        drain_end = time.perf_counter() + 15.0
        while (
            time.perf_counter() < drain_end and max((v for _, v in record.seen), default=-1) < last
        ):
            await asyncio.sleep(0.05)
        stop_drain.set()
        await drain
        final = await client.get(url_map)
        statuses = final.json()["robots"] if final.status_code == 200 else []
    fresh = freshness(paced_acks, record.seen)
    finite = [f for f in fresh if math.isfinite(f)]
    unobserved = len(fresh) - len(finite)
    errors = sum(record.errors.values())
    return {
        "robots": len(fleet),
        "readers": readers,
        "reader_hz": reader_hz,
        "seconds": seconds,
        "saturation_seconds": saturate,
        "requests": len(record.post_ms) + len(record.get_ms) + saturated_count + errors,
        "posts": len(record.post_ms),
        "gets": len(record.get_ms) + saturated_count,
        "errors": errors,
        "error_kinds": record.errors,
        "post_p50_ms": percentile(record.post_ms, 50),
        "post_p99_ms": percentile(record.post_ms, 99),
        "get_p50_ms": percentile(record.get_ms, 50),
        "get_p99_ms": percentile(record.get_ms, 99),
        "freshness_p50_ms": percentile(fresh, 50),
        "freshness_p99_ms": percentile(fresh, 99),
        "freshness_max_ms": max(finite) if finite else None,
        "unobserved_posts": unobserved,
        "get_rps": saturated_count / saturate,
        "saturated_get_p50_ms": percentile(record.saturated_ms, 50),
        "saturated_get_p99_ms": percentile(record.saturated_ms, 99),
        "warmup_seconds": warmup_seconds,
        "warmup_complete": warmed,
        "robots_anchored": sum(1 for r in statuses if r["anchored"]),
        "robots_left_out": {
            r["robot_id"]: r["reason"] for r in statuses if r.get("reason_code") == "left_out"
        },
    }


async def _stop(event: asyncio.Event, tasks: list[asyncio.Task[int]]) -> list[int]:
    event.set()
    return list(await asyncio.gather(*tasks))
