"""``topomerge bench replay``: a real robot's log as k robots, mapped, posted, merged, scored.

Each CARMEN log (default: the Intel Research Lab log in ../shared/data/logs) is cut into
k = 2, 3 and 4 disjoint time windows (``robots.replay.time_windows``). Each window is one
robot: it starts in its own frame, maps from its raw odometry and laser alone
(``robots.mapper.RobotMapper``: scan matching, laser grid, laser landmarks), and posts its
map to the embedded service (SQLite, in process, as ``topomerge demo`` runs it), which
merges them. The corrected poses of the log (GMapping's) are the ground truth and are only
read here, never by the mapper.

Definitions (also in BENCHMARKS.md):

- A *pair* is two windows of one (log, k) run; ``runs`` counts pairs.
- A pair is *overlapping* when the windows saw a common place: at least
  ``COMMON_CELLS`` cells of 0.5 m hold scan end points (within 8 m of the robot) of both
  windows, placed by the corrected poses.
- A pair is *merged* when the service put both robots in one component; the merge is
  *correct* when the relative pose of their frames (the windows' first frames) is within
  0.5 m and 3 degrees of the one the corrected poses give, else *wrong*. A *false merge*
  is a robot anchored to a robot it shares no common place with.
- Odometry error: the relative position error over every stretch of 10, 20 and 40 m of
  the path (KITTI's translational error, Geiger et al. 2012), as a percentage of the
  stretch length, for the raw odometry and for the mapper's corrected pose.
- ``replay_speedup``: log seconds replayed per wall second (mapping, posting, merging).
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from topomerge.bench.scoring import (
    ROTATION_TOLERANCE_DEG,
    TRANSLATION_TOLERANCE_M,
    median,
    pose_error,
    rate,
    within_tolerance,
)

__all__ = ["DEFAULT_LOG", "ROBOT_COUNTS", "command", "run_benchmark"]

DEFAULT_LOG = (
    Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "logs" / "intel.gfs.log"
)
ROBOT_COUNTS = (2, 3, 4)
MAX_RANGE_M = 30.0  # ranges kept from the log (the Intel building is about 35 m across)
COMMON_CELL_M = 0.5
COMMON_CELLS = 40  # about 20 m of wall seen by both windows
COMMON_REACH_M = 8.0
SEGMENTS_M = (10.0, 20.0, 40.0)
SETTLE_TIMEOUT_S = 120.0


@dataclass
class WindowResult:
    """One window's robot: its map and how good its own pose estimate was."""

    robot_id: str
    start: float
    end: float
    log_seconds: float
    scans: int
    distance_m: float
    nodes: int
    links: int
    odometry_error_pct_raw: float | None
    odometry_error_pct_corrected: float | None
    final_error_m_raw: float
    final_error_m_corrected: float
    matched_scans: int
    wall_s: float
    true_first: tuple[float, float, float] = (0.0, 0.0, 0.0)
    cells: list[int] = field(default_factory=list)
    robot_map: Any = None


def _sorted_log(path: Path) -> Any:
    """Read a log, its scans in time order (the Intel log has four out of order)."""
    from robots.replay import read_carmen_log

    log = read_carmen_log(path)
    log.lasers.sort(key=lambda s: s.timestamp)
    return log


def _segment_error(est: np.ndarray, true: np.ndarray) -> float | None:
    """Mean relative position error over stretches of SEGMENTS_M metres, % of the length."""
    from schemas.geometry import relative

    dist = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(true[:, :2], axis=0).T))])
    errors: list[float] = []
    for length in SEGMENTS_M:
        ends = np.searchsorted(dist, dist + length)
        for i, j in enumerate(ends):
            if j >= len(dist):
                break
            span = dist[j] - dist[i]
            rt, re = np.array(relative(true[i], true[j])), np.array(relative(est[i], est[j]))
            errors.append(math.hypot(rt[0] - re[0], rt[1] - re[1]) / span)
    return round(100.0 * float(np.mean(errors)), 3) if errors else None


def _map_window(task: dict[str, Any]) -> WindowResult:
    """Map one window (in a worker process); keep its snapshot and its truth."""
    from robots.mapper import RobotMapper
    from robots.replay import carmen_frames
    from schemas.geometry import compose

    t0 = time.perf_counter()
    log = _sorted_log(Path(task["log"]))
    mapper = RobotMapper(task["robot_id"])
    est, true, odom = [], [], []
    cells: set[tuple[int, int]] = set()
    first_t = last_t = None
    for frame in carmen_frames(log, start=task["start"], end=task["end"], max_range=MAX_RANGE_M):
        mapper.process(frame)
        assert frame.true_pose is not None
        est.append(mapper.pose.copy())
        true.append(frame.true_pose)
        odom.append(frame.odom_pose)
        first_t = frame.t if first_t is None else first_t
        last_t = frame.t
        # where the window's scans ended, by the corrected pose: to judge overlap
        z = frame.ranges
        keep = z < min(COMMON_REACH_M, MAX_RANGE_M - 1e-6)
        a = frame.true_pose[2] + frame.sonar.angles[keep]
        x = frame.true_pose[0] + z[keep] * np.cos(a)
        y = frame.true_pose[1] + z[keep] * np.sin(a)
        for i, j in zip(
            np.floor(y / COMMON_CELL_M).astype(int).tolist(),
            np.floor(x / COMMON_CELL_M).astype(int).tolist(),
            strict=True,
        ):
            cells.add((i, j))
    snapshot = mapper.snapshot(seq=1)
    e, t, o = np.array(est), np.array(true), np.array(odom)
    raw_final = np.array(compose(t[0], o[-1]))
    cor_final = np.array(compose(t[0], e[-1]))
    return WindowResult(
        robot_id=task["robot_id"],
        start=task["start"],
        end=task["end"],
        log_seconds=round(float((last_t or 0.0) - (first_t or 0.0)), 3),
        scans=len(est),
        distance_m=round(mapper.distance, 2),
        nodes=len(snapshot.nodes),
        links=len(snapshot.links),
        odometry_error_pct_raw=_segment_error(o, t),
        odometry_error_pct_corrected=_segment_error(e, t),
        final_error_m_raw=round(math.hypot(*(raw_final[:2] - t[-1][:2])), 3),
        final_error_m_corrected=round(math.hypot(*(cor_final[:2] - t[-1][:2])), 3),
        matched_scans=mapper.matcher.matched if mapper.matcher is not None else 0,
        wall_s=round(time.perf_counter() - t0, 2),
        true_first=(float(t[0][0]), float(t[0][1]), float(t[0][2])),
        cells=[i * 100_003 + j for i, j in cells],
        robot_map=snapshot,
    )


def _merge(windows: list[WindowResult], space: str) -> Any:
    """Post every window's map to an embedded service and wait for their merge."""
    from robots.client import MapClient
    from topomerge.demo.local_service import LocalService
    from topomerge.demo.service_reader import ServiceReader

    with (
        LocalService(merge_processes=0) as service,
        MapClient(service.url, space, retries=3) as client,
        ServiceReader(service.url, space) as reader,
    ):
        for w in windows:
            client.post_map(w.robot_map)
        deadline = time.monotonic() + SETTLE_TIMEOUT_S
        while time.monotonic() < deadline:
            found = reader.merged()
            if found is not None:
                merged = found[0]
                seqs = {r.robot_id: r.seq for r in merged.robots}
                if all(seqs.get(w.robot_id) == w.robot_map.seq for w in windows):
                    return merged
            time.sleep(0.2)
        found = reader.merged()
        return None if found is None else found[0]


def _score_pairs(windows: list[WindowResult], merged: Any) -> list[dict[str, Any]]:
    from schemas.geometry import relative

    status = {r.robot_id: r for r in merged.robots} if merged is not None else {}
    cells = {w.robot_id: set(w.cells) for w in windows}
    rows: list[dict[str, Any]] = []
    for ia in range(len(windows)):
        for ib in range(ia + 1, len(windows)):
            a, b = windows[ia], windows[ib]
            shared = len(cells[a.robot_id] & cells[b.robot_id])
            sa, sb = status.get(a.robot_id), status.get(b.robot_id)
            merged_pair = (
                sa is not None
                and sb is not None
                and sa.component == sb.component
                and sa.pose is not None
                and sb.pose is not None
            )
            row: dict[str, Any] = {
                "a": a.robot_id,
                "b": b.robot_id,
                "shared_cells": shared,
                "overlapping": shared >= COMMON_CELLS,
                "merged": merged_pair,
                "correct": False,
                "translation_error_m": None,
                "rotation_error_deg": None,
                "direct": False,
                "reason": (sb.reason if sb is not None else "not in the merged map"),
            }
            if merged_pair and sa is not None and sb is not None:
                pa = (sa.pose.x, sa.pose.y, sa.pose.theta)
                pb = (sb.pose.x, sb.pose.y, sb.pose.theta)
                est = np.array(relative(np.array(pa), np.array(pb)))
                truth = np.array(relative(np.array(a.true_first), np.array(b.true_first)))
                te, re = pose_error(
                    (float(est[0]), float(est[1]), float(est[2])),
                    (float(truth[0]), float(truth[1]), float(truth[2])),
                )
                row["translation_error_m"] = round(te, 4)
                row["rotation_error_deg"] = round(re, 4)
                row["correct"] = within_tolerance(te, re)
                row["direct"] = sa.anchored_to == b.robot_id or sb.anchored_to == a.robot_id
            rows.append(row)
    return rows


def run_benchmark(
    logs: list[Path],
    robot_counts: tuple[int, ...] = ROBOT_COUNTS,
    workers: int | None = None,
) -> dict[str, Any]:
    """Map, merge and score every (log, k) run; see the module docstring."""
    from rich.progress import Progress

    from robots.replay import time_windows

    workers = workers or min(2, os.cpu_count() or 1)
    t0 = time.perf_counter()
    runs: list[dict[str, Any]] = []
    pairs: list[dict[str, Any]] = []
    windows_all: list[WindowResult] = []
    tasks: list[tuple[str, int, list[dict[str, Any]]]] = []
    for path in logs:
        log = _sorted_log(path)
        for k in robot_counts:
            spans = time_windows(log, k)
            tasks.append(
                (
                    str(path),
                    k,
                    [
                        {"log": str(path), "robot_id": f"w{i}", "start": s, "end": e}
                        for i, (s, e) in enumerate(spans)
                    ],
                )
            )
    total = sum(len(t[2]) for t in tasks)
    with Progress(transient=True) as progress, ProcessPoolExecutor(max_workers=workers) as pool:
        bar = progress.add_task("mapping windows", total=total + len(tasks))
        for path_s, k, window_tasks in tasks:
            windows: list[WindowResult] = []
            for w in pool.map(_map_window, window_tasks):
                windows.append(w)
                progress.advance(bar)
            progress.update(bar, description=f"merging {Path(path_s).name} k={k}")
            merged = _merge(windows, f"{Path(path_s).stem.replace('.', '-')}-k{k}".lower())
            progress.advance(bar)
            scored = _score_pairs(windows, merged)
            for row in scored:
                row["log"] = Path(path_s).name
                row["k"] = k
            pairs.extend(scored)
            windows_all.extend(windows)
            runs.append(
                {
                    "log": Path(path_s).name,
                    "k": k,
                    "windows": [
                        {
                            key: v
                            for key, v in asdict(w).items()
                            if key not in ("cells", "robot_map")
                        }
                        for w in windows
                    ],
                    "components": len(merged.components) if merged is not None else None,
                }
            )
            progress.update(bar, description="mapping windows")
    wall = time.perf_counter() - t0
    result = _summary(pairs, windows_all, wall)
    return {
        "benchmark": "replay",
        "logs": [str(p) for p in logs],
        "robot_counts": list(robot_counts),
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
        },
        "tolerances": {
            "translation_m": TRANSLATION_TOLERANCE_M,
            "rotation_deg": ROTATION_TOLERANCE_DEG,
            "common_cells": COMMON_CELLS,
            "common_cell_m": COMMON_CELL_M,
        },
        **result,
        "wall_s": round(wall, 2),
        "rows": pairs,
        "run_details": runs,
    }


def _summary(
    pairs: list[dict[str, Any]], windows: list[WindowResult], wall: float
) -> dict[str, Any]:
    over = [p for p in pairs if p["overlapping"]]
    good = [p for p in over if p["merged"] and p["correct"]]
    distance = sum(w.distance_m for w in windows)

    def weighted(key: str) -> float | None:
        vals = [(getattr(w, key), w.distance_m) for w in windows if getattr(w, key) is not None]
        if not vals:
            return None
        total = sum(float(v) * d for v, d in vals)
        return round(total / max(1e-9, sum(d for _, d in vals)), 3)

    return {
        "runs": len(pairs),
        "overlapping_runs": len(over),
        "correct_merges": len(good),
        "success_rate": rate(len(good), len(over)),
        "merged_pairs": sum(1 for p in pairs if p["merged"]),
        "wrong_merges": sum(1 for p in pairs if p["merged"] and not p["correct"]),
        "false_merges": sum(1 for p in pairs if p["direct"] and not p["overlapping"]),
        "median_translation_error_m": median([p["translation_error_m"] for p in good]),
        "median_rotation_error_deg": median([p["rotation_error_deg"] for p in good]),
        "odometry_error_pct_raw": weighted("odometry_error_pct_raw"),
        "odometry_error_pct_corrected": weighted("odometry_error_pct_corrected"),
        "final_error_m_raw_median": median([w.final_error_m_raw for w in windows]),
        "final_error_m_corrected_median": median([w.final_error_m_corrected for w in windows]),
        "landmarks_per_100m": round(100.0 * sum(w.nodes for w in windows) / distance, 2)
        if distance > 0
        else None,
        "replay_speedup": round(sum(w.log_seconds for w in windows) / wall, 1) if wall else None,
    }


def _print(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="replay (real log as k robots, merged by the embedded service)")
    table.add_column("figure")
    table.add_column("value", justify="right")
    targets = {
        "success_rate": ">= 90 %",
        "wrong_merges": "0",
        "false_merges": "0",
        "median_translation_error_m": "<= 0.3",
        "median_rotation_error_deg": "<= 2",
        "odometry_error_pct_corrected": "<= 3",
        "replay_speedup": ">= 50",
    }
    table.add_column("target", justify="right")
    for key in (
        "runs",
        "overlapping_runs",
        "merged_pairs",
        "correct_merges",
        "success_rate",
        "wrong_merges",
        "false_merges",
        "median_translation_error_m",
        "median_rotation_error_deg",
        "odometry_error_pct_raw",
        "odometry_error_pct_corrected",
        "final_error_m_raw_median",
        "final_error_m_corrected_median",
        "landmarks_per_100m",
        "replay_speedup",
    ):
        v = result.get(key)
        text = "-" if v is None else (f"{100 * v:.0f} %" if key == "success_rate" else str(v))
        table.add_row(key, text, targets.get(key, ""))
    Console(width=max(Console().width, 100)).print(table)


def command(
    json_out: Annotated[Path, typer.Option("--json", help="Write the result here.")],
    log: Annotated[
        list[Path] | None,
        typer.Option("--log", help="CARMEN log (ODOM + FLASER); repeat for several."),
    ] = None,
    robots: Annotated[
        list[int] | None, typer.Option("--robots", help="Robot counts k (default 2, 3, 4).")
    ] = None,
    workers: Annotated[int, typer.Option(help="Worker processes (default: up to 2).")] = 0,
) -> None:
    """A real robot's log as k robots: each maps its window, the service merges, truth scores.

    Default log: ../shared/data/logs/intel.gfs.log.

    Example: [bold]topomerge bench replay --json out/bench_replay.json[/bold]
    """
    logs = list(log) if log else [DEFAULT_LOG]
    for path in logs:
        if not path.exists():
            raise typer.BadParameter(f"no such log: {path}")
    counts = tuple(robots) if robots else ROBOT_COUNTS
    if any(k < 2 for k in counts):
        raise typer.BadParameter("--robots must be >= 2")
    result = run_benchmark(logs, counts, workers=workers or None)
    json_out.parent.mkdir(parents=True, exist_ok=True)
    json_out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    _print(result)
    typer.echo(f"wrote {json_out}")
