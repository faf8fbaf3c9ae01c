"""``topomerge bench abuse``: each hostile input against a fresh service while a normal
space keeps posting.

For every probe a fresh ``topomerge serve`` process starts on loopback (SQLite, default
settings but for a short debounce). Two robots of the space ``normal`` post small maps
(12 landmarks, a 100 x 100 grid) at 1 Hz each throughout, and a reader polls the merged
map every 20 ms. First ``baseline_seconds`` without the probe, then the probe runs and
the robots keep posting for ``probe_seconds`` more. Reported per probe: the HTTP status
codes the probe got, the normal space's freshness (from a post's answer to the first
read of a merged version including it) p99 during the probe against the baseline (posts
read before the probe started), the
service's peak RSS (the process and its merge workers) and CPU seconds.

Targets (issue "hostile and unlucky input"): every probe answered 4xx or merged around,
freshness p99 during any probe within 2x of without, peak RSS under 1 GiB.
"""

from __future__ import annotations

import base64
import contextlib
import gzip
import json
import os
import platform
import sqlite3
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import httpx
import numpy as np
import typer

__all__ = ["PROBES", "command", "run_benchmark"]

TARGET_FRESHNESS_RATIO = 2.0
TARGET_PEAK_RSS_MIB = 1024.0

_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096
_TICKS = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
_JSON = {"content-type": "application/json"}


# -- maps ---------------------------------------------------------------------------------


def _corridor_map(robot_id: str, seq: int, *, nodes: int = 12, side: int = 100) -> dict[str, Any]:
    """A small valid map: a straight corridor of landmarks and a grid around it."""
    xs = [1.5 * i for i in range(nodes)]
    node_list = [
        {
            "id": f"n{i}",
            "kind": "dead_end" if i in (0, nodes - 1) else "corner",
            "x": x,
            "y": 0.0,
            "exits": [0.0],
        }
        for i, x in enumerate(xs)
    ]
    links = [
        {"source": f"n{i}", "target": f"n{i + 1}", "length": 1.5, "bearing": 0.0}
        for i in range(nodes - 1)
    ]
    cells = np.full((side, side), -1, dtype=np.int8)
    cells[45:55, :] = 0
    cells[44, :] = 100
    cells[55, :] = 100
    return {
        "robot_id": robot_id,
        "seq": seq,
        "stamp": float(seq),
        "heading_reference": "compass",
        "nodes": node_list,
        "links": links,
        "grid": _grid(cells, 0.2, -1.0, -10.0),
    }


def _grid(cells: np.ndarray[Any, Any], resolution: float, x: float, y: float) -> dict[str, Any]:
    return {
        "resolution": resolution,
        "width": int(cells.shape[1]),
        "height": int(cells.shape[0]),
        "origin": {"x": x, "y": y, "theta": 0.0},
        "data": base64.b64encode(cells.tobytes()).decode("ascii"),
    }


def _lattice_grid_map(robot_id: str, side: int, *, with_nodes: bool) -> dict[str, Any]:
    """A large grid with corridors every 2 m (a building of side x side cells at 5 cm)."""
    cells = np.full((side, side), 100, dtype=np.int8)
    for start in range(10, side - 10, 40):
        cells[start : start + 12, 5:-5] = 0
        cells[5:-5, start : start + 12] = 0
    body: dict[str, Any] = {
        "robot_id": robot_id,
        "seq": 1,
        "heading_reference": "odometry",
        "grid": _grid(cells, 0.05, 0.0, 0.0),
    }
    if with_nodes:
        body["topology_source"] = "robot"
        body["nodes"] = [{"id": "a", "kind": "corner", "x": 1.0, "y": 1.0, "exits": [0.0]}]
    else:
        body["topology_source"] = "grid"
    return body


# -- the service --------------------------------------------------------------------------


def _tree(pid: int) -> list[int]:
    """The process and its descendants (from /proc)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(entry.name))
    found, todo = [], [pid]
    while todo:
        current = todo.pop()
        found.append(current)
        todo.extend(children.get(current, []))
    return found


def _usage(pid: int) -> tuple[float, float]:
    """(RSS MiB, CPU s) of the process tree; CPU includes reaped children's."""
    rss = 0.0
    cpu = 0.0
    for member in _tree(pid):
        try:
            fields = Path(f"/proc/{member}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        # fields from state (index 0): utime 11, stime 12, cutime 13, cstime 14, rss 21
        cpu += sum(int(fields[i]) for i in (11, 12, 13, 14)) / _TICKS
        rss += int(fields[21]) * _PAGE / (1024 * 1024)
    return rss, cpu


@dataclass
class _Service:
    server: Any
    pid: int
    base: str
    db_path: Path
    peak_rss_mib: float = 0.0
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def watch(self) -> None:
        def sample() -> None:
            while not self._stop.wait(0.1):
                rss, _ = _usage(self.pid)
                self.peak_rss_mib = max(self.peak_rss_mib, rss)

        self._thread = threading.Thread(target=sample, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.server.stop()


def _start_service(workdir: Path, name: str) -> _Service:
    from topomerge.bench.service.processes import start_server

    db_path = workdir / f"{name}.db"
    server = start_server(
        [sys.executable, "-m", "topomerge.cli.main", "serve", "--port", "0", "--db", str(db_path)],
        workdir / f"{name}.log",
        {"TOPOMERGE_MERGE_DEBOUNCE_S": "0.05", "TOPOMERGE_POLL_INTERVAL_S": "0.25"},
    )
    base = server.base_url
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline:
        with contextlib.suppress(httpx.HTTPError):
            ready = httpx.get(f"{base}/readyz", timeout=5.0).json()
            if ready.get("merge_worker") == "ok":
                break
        time.sleep(0.1)
    service = _Service(server, server.process.pid, base, db_path)
    service.watch()
    return service


# -- the normal space ---------------------------------------------------------------------


@dataclass
class _Normal:
    """Two robots posting at 1 Hz each and a reader polling, in threads."""

    base: str
    acks: list[tuple[float, int]] = field(default_factory=list)
    seen: list[tuple[float, int]] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)
    _threads: list[threading.Thread] = field(default_factory=list)

    def start(self) -> None:
        for index, robot in enumerate(("r1", "r2")):
            thread = threading.Thread(target=self._robot, args=(robot, 0.5 * index), daemon=True)
            self._threads.append(thread)
        self._threads.append(threading.Thread(target=self._reader, daemon=True))
        for thread in self._threads:
            thread.start()

    def stop(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(10.0)

    def _robot(self, robot: str, phase: float) -> None:
        seq = 0
        due = time.monotonic() + phase
        with httpx.Client(base_url=self.base, timeout=30.0) as client:
            while not self._stop.wait(max(0.0, due - time.monotonic())):
                seq += 1
                try:
                    answer = client.post(
                        f"/v1/spaces/normal/robots/{robot}/maps", json=_corridor_map(robot, seq)
                    )
                except httpx.HTTPError as exc:
                    self.errors.append(f"post {type(exc).__name__}")
                else:
                    if answer.status_code in (200, 202):
                        self.acks.append((time.monotonic(), answer.json()["merged_version"]))
                    else:
                        self.errors.append(f"post {answer.status_code}")
                due += 1.0

    def _reader(self) -> None:
        with httpx.Client(base_url=self.base, timeout=30.0) as client:
            while not self._stop.wait(0.02):
                try:
                    answer = client.get("/v1/spaces/normal/map")
                except httpx.HTTPError:
                    continue
                if answer.status_code == 200:
                    self.seen.append((time.monotonic(), int(answer.headers["x-merged-version"])))

    def freshness(self, start: float, end: float, read_before: float = float("inf")) -> list[float]:
        """ms from each post answered in [start, end) to the first read including it
        (only reads before ``read_before``: a baseline post must not be one the probe
        delayed)."""
        out = []
        seen = list(self.seen)
        for at, version in list(self.acks):
            if not start <= at < end:
                continue
            later = [t for t, v in seen if t >= at and v >= version]
            if later and later[0] < read_before:
                out.append(1000.0 * (later[0] - at))
        return out


def _p99(values: list[float]) -> float | None:
    if not values:
        return None
    if len(values) == 1:
        return round(values[0], 1)
    return round(statistics.quantiles(values, n=100, method="inclusive")[98], 1)


# -- the probes ---------------------------------------------------------------------------

Probe = Callable[[_Service], dict[str, Any]]
"""Runs against the service; returns at least ``statuses`` (list of int) and ``ok``."""


def _post(base: str, robot: str, content: bytes, headers: dict[str, str]) -> int:
    answer = httpx.post(
        f"{base}/v1/spaces/evil/robots/{robot}/maps", content=content, headers=headers, timeout=60
    )
    return answer.status_code


def _poison_count(service: _Service) -> dict[str, Any]:
    text = json.dumps(_corridor_map("p", 1)).replace('"exits"', '"detections": 1e999, "exits"', 1)
    text = text.replace("1e999", "1" + "0" * 400)
    status = _post(service.base, "p", text.encode(), _JSON)
    return {"statuses": [status], "ok": status == 422}


def _poison_coordinate(service: _Service) -> dict[str, Any]:
    body = _corridor_map("p", 1)
    body["nodes"][0]["x"] = 1e300
    status = _post(service.base, "p", json.dumps(body).encode(), _JSON)
    return {"statuses": [status], "ok": status == 422}


def _merged_reason(service: _Service, robot: str, timeout: float) -> str | None:
    """The robot's reason in the first merged map of space 'evil' that has it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        answer = httpx.get(f"{service.base}/v1/spaces/evil/map", timeout=30)
        if answer.status_code == 200:
            for status in answer.json()["robots"]:
                if status["robot_id"] == robot:
                    return str(status["reason"])
        time.sleep(0.5)
    return None


def _huge_grid(service: _Service) -> dict[str, Any]:
    body = gzip.compress(json.dumps(_lattice_grid_map("huge", 4096, with_nodes=False)).encode())
    headers = {**_JSON, "content-encoding": "gzip"}
    first = _post(service.base, "small", json.dumps(_corridor_map("small", 1)).encode(), _JSON)
    status = _post(service.base, "huge", body, headers)
    reason = _merged_reason(service, "huge", 90.0)
    return {
        "statuses": [first, status],
        "ok": status == 202 and reason is not None,
        "note": f"{len(body) // 1024} KiB gzipped; in the merged map: {reason!r}",
    }


def _gzip_trailing(service: _Service) -> dict[str, Any]:
    packed = gzip.compress(json.dumps(_corridor_map("t", 1)).encode())

    def chunks() -> Iterator[bytes]:
        yield packed
        for _ in range(72 * 16):  # 72 MiB of zeros after the stream
            yield b"\0" * 65536

    headers = {**_JSON, "content-encoding": "gzip"}
    try:
        status = httpx.post(
            f"{service.base}/v1/spaces/evil/robots/t/maps",
            content=chunks(),
            headers=headers,
            timeout=60,
        ).status_code
    except httpx.HTTPError as exc:
        return {"statuses": [], "ok": True, "note": f"connection closed early ({exc})"}
    second = _post(service.base, "t2", packed + gzip.compress(b"{}"), headers)
    return {"statuses": [status, second], "ok": status == 422 and second == 422}


def _gzip_malformed(service: _Service) -> dict[str, Any]:
    headers = {**_JSON, "content-encoding": "gzip"}
    status = _post(service.base, "m", b"\x1f\x8b\x08\x00" + os.urandom(4096), headers)
    return {"statuses": [status], "ok": status == 422}


def _duplicate_keys(service: _Service) -> dict[str, Any]:
    text = json.dumps(_corridor_map("d", 1)).replace('"seq": 1,', '"seq": 1, "seq": 2,', 1)
    status = _post(service.base, "d", text.encode(), _JSON)
    return {"statuses": [status], "ok": status == 422}


def _no_content_type(service: _Service) -> dict[str, Any]:
    status = _post(service.base, "n", json.dumps(_corridor_map("n", 1)).encode(), {})
    return {"statuses": [status], "ok": status == 415}


def _foreign_host(service: _Service) -> dict[str, Any]:
    statuses = [
        httpx.get(f"{service.base}/v1/spaces", headers={"host": "rebind.example"}).status_code,
        httpx.delete(
            f"{service.base}/v1/spaces/normal/robots/r1", headers={"host": "rebind.example"}
        ).status_code,
    ]
    return {"statuses": statuses, "ok": statuses == [403, 403]}


def _heavy_reads(service: _Service) -> dict[str, Any]:
    body = gzip.compress(json.dumps(_lattice_grid_map("wide", 2048, with_nodes=True)).encode())
    status = _post(service.base, "wide", body, {**_JSON, "content-encoding": "gzip"})
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        if httpx.get(f"{service.base}/v1/spaces/evil/map", timeout=30).status_code == 200:
            break
        time.sleep(0.2)
    urls = ["/map/grid"] * 3 + ["/map/regions.png"]
    statuses: list[int] = []

    def read(url: str) -> None:
        try:
            statuses.append(
                httpx.get(f"{service.base}/v1/spaces/evil{url}", timeout=120).status_code
            )
        except httpx.HTTPError:
            statuses.append(0)

    threads = [threading.Thread(target=read, args=(url,)) for url in urls]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(150.0)
    return {
        "statuses": [status, *sorted(statuses)],
        "ok": status == 202 and all(s in (200, 404) for s in statuses),
        "note": "3 concurrent /map/grid + 1 /map/regions.png of a 2048 x 2048 merged grid",
    }


def _sqlite_lock(service: _Service) -> dict[str, Any]:
    other = sqlite3.connect(service.db_path, isolation_level=None, timeout=30)
    other.execute("BEGIN IMMEDIATE")
    try:
        started = time.monotonic()
        answer = httpx.post(
            f"{service.base}/v1/spaces/evil/robots/l/maps",
            json=_corridor_map("l", 1),
            timeout=60,
        )
        waited = time.monotonic() - started
        ready = httpx.get(f"{service.base}/readyz", timeout=30).status_code
        time.sleep(3.0)
    finally:
        other.execute("ROLLBACK")
        other.close()
    return {
        "statuses": [answer.status_code, ready],
        "ok": answer.status_code == 503 and "retry-after" in answer.headers,
        "note": f"writer lock held 3+ s by another process; post answered after {waited:.1f} s",
    }


def _sse_flood(service: _Service) -> dict[str, Any]:
    statuses: list[int] = []
    with contextlib.ExitStack() as stack:
        client = stack.enter_context(httpx.Client(base_url=service.base, timeout=30))
        for _ in range(20):
            stream = stack.enter_context(client.stream("GET", "/v1/spaces/normal/events"))
            statuses.append(stream.status_code)
    counts = {s: statuses.count(s) for s in sorted(set(statuses))}
    return {"statuses": sorted(set(statuses)), "ok": 429 in counts, "note": f"20 streams: {counts}"}


def _sse_future_id(service: _Service) -> dict[str, Any]:
    headers = {"Last-Event-ID": "1000000000"}
    got = None
    with httpx.stream(
        "GET", f"{service.base}/v1/spaces/normal/events", headers=headers, timeout=30
    ) as stream:
        status = stream.status_code
        deadline = time.monotonic() + 10.0
        for line in stream.iter_lines():
            if line.startswith("data:"):
                got = json.loads(line[5:])["version"]
                break
            if time.monotonic() > deadline:
                break
    return {"statuses": [status], "ok": got is not None, "note": f"first event version {got}"}


def _chatty_robot(service: _Service) -> dict[str, Any]:
    statuses: set[int] = set()
    with httpx.Client(base_url=service.base, timeout=30) as client:
        for seq in range(1, 201):
            answer = client.post(
                "/v1/spaces/evil/robots/chatty/maps", json=_corridor_map("chatty", seq)
            )
            statuses.add(answer.status_code)
    return {"statuses": sorted(statuses), "ok": statuses <= {200, 202, 422}}


PROBES: dict[str, Probe] = {
    "poison_count_10e400": _poison_count,
    "poison_coordinate_1e300": _poison_coordinate,
    "huge_grid_4096": _huge_grid,
    "gzip_trailing_and_second_member": _gzip_trailing,
    "gzip_malformed": _gzip_malformed,
    "duplicate_keys": _duplicate_keys,
    "no_content_type": _no_content_type,
    "foreign_host": _foreign_host,
    "heavy_reads_2048": _heavy_reads,
    "sqlite_lock_held": _sqlite_lock,
    "sse_flood_20": _sse_flood,
    "sse_future_last_event_id": _sse_future_id,
    "chatty_robot_200_posts": _chatty_robot,
}
"""The hostile inputs, by name."""


def _run_probe(
    name: str, probe: Probe, workdir: Path, baseline_s: float, probe_s: float
) -> dict[str, Any]:
    service = _start_service(workdir, name)
    normal = _Normal(service.base)
    try:
        normal.start()
        time.sleep(baseline_s)
        start = time.monotonic()
        _, cpu_before = _usage(service.pid)
        rss_before = service.peak_rss_mib
        try:
            outcome = probe(service)
        except Exception as exc:  # report, do not stop the other probes
            outcome = {"statuses": [], "ok": False, "note": f"{type(exc).__name__}: {exc}"}
        remaining = probe_s - (time.monotonic() - start)
        if remaining > 0:
            time.sleep(remaining)
        end = time.monotonic()
        _, cpu_after = _usage(service.pid)
        time.sleep(1.5)  # the last posts of the window get read
    finally:
        normal.stop()
        service.close()
    before = normal.freshness(0.0, start, read_before=start)
    during = normal.freshness(start, end)
    base_p99, probe_p99 = _p99(before), _p99(during)
    ratio = round(probe_p99 / base_p99, 2) if base_p99 and probe_p99 is not None else None
    return {
        "probe": name,
        **outcome,
        "probe_seconds": round(end - start, 1),
        "baseline_freshness_p99_ms": base_p99,
        "freshness_p99_ms": probe_p99,
        "freshness_ratio": ratio,
        "posts_during": len(during),
        "normal_errors": len(normal.errors),
        "peak_rss_mib": round(max(service.peak_rss_mib, rss_before), 1),
        "cpu_seconds": round(cpu_after - cpu_before, 2),
    }


def _cpu_model() -> str:
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


def run_benchmark(
    probes: list[str] | None = None, *, baseline_seconds: float = 6.0, probe_seconds: float = 12.0
) -> dict[str, Any]:
    """Run the probes, each against a fresh service; returns the JSON-ready results."""
    names = probes or list(PROBES)
    unknown = [n for n in names if n not in PROBES]
    if unknown:
        raise typer.BadParameter(f"unknown probes {unknown}; known: {', '.join(PROBES)}")
    results = []
    with tempfile.TemporaryDirectory(prefix="topomerge-abuse-") as tmp:
        for name in names:
            results.append(
                _run_probe(name, PROBES[name], Path(tmp), baseline_seconds, probe_seconds)
            )
    return {
        "cpu_model": _cpu_model(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "baseline_seconds": baseline_seconds,
        "probe_seconds": probe_seconds,
        "targets": {
            "freshness_ratio_at_most": TARGET_FRESHNESS_RATIO,
            "peak_rss_mib_below": TARGET_PEAK_RSS_MIB,
        },
        "probes": results,
    }


def command(
    json_out: Annotated[Path, typer.Option("--json", help="Where to write the results.")] = Path(
        "out/bench_abuse.json"
    ),
    probe: Annotated[
        list[str] | None, typer.Option(help="Run only this probe (repeatable).")
    ] = None,
    baseline_seconds: Annotated[
        float, typer.Option(help="Normal posting before each probe, s.")
    ] = 6.0,
    probe_seconds: Annotated[
        float, typer.Option(help="Normal posting measured from each probe's start, s.")
    ] = 12.0,
) -> None:
    """Hostile inputs against a fresh service each, while a normal space keeps posting.

    Example: [bold]topomerge bench abuse --json out/bench_abuse.json[/bold]
    """
    from rich.console import Console
    from rich.table import Table

    values = run_benchmark(probe, baseline_seconds=baseline_seconds, probe_seconds=probe_seconds)
    json_out.parent.mkdir(parents=True, exist_ok=True)
    json_out.write_text(json.dumps(values, indent=2) + "\n", encoding="utf-8")
    table = Table(title=f"topomerge bench abuse ({values['cpu_model']})")
    for column in (
        "probe",
        "statuses",
        "ok",
        "fresh p99 ms (base)",
        "ratio",
        "peak RSS MiB",
        "CPU s",
    ):
        table.add_column(column)
    for row in values["probes"]:
        table.add_row(
            row["probe"],
            ",".join(str(s) for s in row["statuses"]),
            "yes" if row["ok"] else "NO",
            f"{row['freshness_p99_ms']} ({row['baseline_freshness_p99_ms']})",
            str(row["freshness_ratio"]),
            str(row["peak_rss_mib"]),
            str(row["cpu_seconds"]),
        )
    Console().print(table)
