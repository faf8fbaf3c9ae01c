"""The load: robots posting snapshots at 1 Hz and readers polling the merged map."""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field
from typing import Any

from topomerge.bench.service.fleet import with_seq

__all__ = ["Record", "poll_rate", "reader", "robot"]


@dataclass
class Record:
    """What the robots and readers saw: latencies, acknowledgements, versions, errors."""

    post_ms: list[float] = field(default_factory=list)
    get_ms: list[float] = field(default_factory=list)
    saturated_ms: list[float] = field(default_factory=list)
    acks: list[tuple[float, int]] = field(default_factory=list)
    seen: list[tuple[float, int]] = field(default_factory=list)
    errors: dict[str, int] = field(default_factory=dict)

    def error(self, kind: str) -> None:
        self.errors[kind] = self.errors.get(kind, 0) + 1


async def robot(
    client: Any,
    url: str,
    snapshots: list[bytes],
    first_seq: int,
    phase: float,
    t_end: float,
    record: Record,
) -> None:
    seq = first_seq
    due = time.perf_counter() + phase
    headers = {"content-type": "application/json"}
    while True:
        await asyncio.sleep(max(0.0, due - time.perf_counter()))
        if time.perf_counter() >= t_end:
            return
        seq += 1
        body = with_seq(snapshots[seq % len(snapshots)], seq)
        started = time.perf_counter()
        try:
            answer = await client.post(url, content=body, headers=headers)
        except Exception as exc:
            record.error(f"post {type(exc).__name__}")
        else:
            done = time.perf_counter()
            if answer.status_code in (200, 202):
                record.post_ms.append(1000.0 * (done - started))
                record.acks.append((done, int(answer.json()["merged_version"])))
            else:
                record.error(f"post {answer.status_code}")
        due += 1.0  # 1 Hz


async def reader(
    client: Any,
    url: str,
    t_end: float,
    stop: asyncio.Event,
    record: Record,
    latencies: list[float],
    hz: float,
) -> int:
    """GET the merged map until ``stop``; paced at ``hz`` (0: back to back). Latencies of
    answers before ``t_end`` go to ``latencies``; every answer's version to ``record.seen``.
    Returns the number of answers before ``t_end``."""
    answered = 0
    due = time.perf_counter()
    while not stop.is_set():
        if hz > 0:
            due += 1.0 / hz
        started = time.perf_counter()
        try:
            answer = await client.get(url)
        except Exception as exc:
            record.error(f"get {type(exc).__name__}")
            answer = None
        done = time.perf_counter()
        if answer is not None and answer.status_code == 200:
            if done <= t_end:
                latencies.append(1000.0 * (done - started))
                answered += 1
            record.seen.append((done, int(answer.headers["x-merged-version"])))
        elif answer is not None:
            record.error(f"get {answer.status_code}")
        if hz > 0:
            await asyncio.sleep(max(0.0, due - time.perf_counter()))
        elif answer is None or answer.status_code != 200:
            await asyncio.sleep(0.01)
    return answered


async def poll_rate(
    url: str, readers: int, seconds: float, hz: float = 0.0
) -> tuple[int, list[float], int]:
    """``readers`` loops GETting ``url`` for ``seconds``, back to back or at ``hz`` each;
    returns (answers, latencies in ms, errors)."""
    import httpx

    count, errors, latencies = 0, 0, []
    t_end = time.perf_counter() + seconds
    async with httpx.AsyncClient(timeout=10.0, limits=httpx.Limits(max_connections=64)) as client:

        async def loop() -> None:
            nonlocal count, errors
            due = time.perf_counter()
            while time.perf_counter() < t_end:
                if hz > 0:
                    due += 1.0 / hz
                    await asyncio.sleep(max(0.0, due - time.perf_counter()))
                started = time.perf_counter()
                try:
                    answer = await client.get(url)
                except Exception:
                    errors += 1
                    continue
                if answer.status_code == 200:
                    count += 1
                    latencies.append(1000.0 * (time.perf_counter() - started))
                else:
                    errors += 1

        await asyncio.gather(*(loop() for _ in range(readers)))
    return count, latencies, errors
