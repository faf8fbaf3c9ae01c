"""Peak address space and resident memory of one merge, as a merge worker runs it.

The case's maps are generated in one process and handed, as the compressed bodies the
service stores, to a fresh Python process that imports the engine and the service's
merge job (as a merge worker process does), runs one
:func:`service.merge_job.run_merge` of them, and reads ``VmPeak`` (peak address space)
and ``VmHWM`` (peak resident set) from ``/proc/self/status`` before and after; one JSON
line per case. The
figures calibrate :mod:`service.merge_budget` (its docstring quotes them).

Cases:

- ``fleet:N:SIDE:RES`` -- the first snapshot of N robots of ``topomerge bench service``'s
  fleet (:func:`topomerge.bench.service.fleet.generate_fleet`, seed 0) with SIDE x SIDE
  grids of RES m (RES 0: the bench's own choice; ``fleet:20:400:0`` is what ``bench
  service`` posts, ``fleet:20:1600:0.05`` the 80 m x 80 m grids at 5 cm);
- ``pair1600:SEED`` -- the first floor-plan pair of ``bench merge-grids`` (seed SEED),
  each grid embedded in a 1600 x 1600 mostly-unknown canvas, as grid-only maps (the
  pairs ``scripts/profile_merge_1600.py`` profiles);
- ``lattice:SIDE`` -- one grid-only SIDE x SIDE lattice map of ``topomerge bench
  abuse`` (``huge_grid_4096`` posts SIDE 4096) beside one small corridor map.

With ``--budget`` each merge runs as a merge worker with the default settings runs it:
the robots whose grids are over the ceiling are left out first
(:func:`service.merge_budget.plan_budget`) and the merge runs under the worker's soft and
hard ``RLIMIT_AS``; the row adds the estimate, the soft limit and the refusals.

Usage::

    python scripts/measure_merge_memory.py fleet:2:400:0 fleet:20:400:0 \
        fleet:20:1600:0.05 pair1600:11 lattice:2048
    python scripts/measure_merge_memory.py --budget fleet:20:1600:0.05 lattice:4096
"""

# imports inside the functions: each process imports only what its step needs, so that
# the measured worker holds what a merge worker holds
# ruff: noqa: PLC0415

from __future__ import annotations

import argparse
import hashlib
import json
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

_MiB = 1024 * 1024


def _status() -> dict[str, int]:
    """VmPeak, VmSize, VmHWM and VmRSS of this process, bytes."""
    out: dict[str, int] = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmPeak", "VmSize", "VmHWM", "VmRSS"):
            out[key] = int(value.split()[0]) * 1024
    return out


def _fleet_bodies(robots: int, side: int, resolution: float) -> list[tuple[str, bytes]]:
    from topomerge.bench.service.fleet import generate_fleet, with_seq

    fleet = generate_fleet(robots, grid_side=side, resolution=resolution or None, variants=1, rng=0)
    return [(f"r{r:02d}", with_seq(snaps[0], 1)) for r, snaps in enumerate(fleet)]


def _pair_bodies(seed: int) -> list[tuple[str, bytes]]:
    import numpy as np

    from topomerge.bench.grid_pairs import floorplan_pairs
    from topomerge.bench.merge_grids import DATA, SIDE_1600, _embed, _worlds

    rng = np.random.default_rng(seed)
    worlds, _ = _worlds(DATA, False, rng)
    pair = next(p for p in floorplan_pairs(worlds, 8, rng) if p.source == "floorplan")
    pair.grid_a = _embed(pair.grid_a, SIDE_1600)
    pair.grid_b = _embed(pair.grid_b, SIDE_1600)
    return [(m.robot_id, m.model_dump_json().encode()) for m in pair.robot_maps()]


def _lattice_bodies(side: int) -> list[tuple[str, bytes]]:
    from topomerge.bench.abuse import _corridor_map, _lattice_grid_map

    return [
        ("small", json.dumps(_corridor_map("small", 1)).encode()),
        ("huge", json.dumps(_lattice_grid_map("huge", side, with_nodes=False)).encode()),
    ]


def _bodies(case: str) -> list[tuple[str, bytes]]:
    kind, *args = case.split(":")
    if kind == "fleet":
        return _fleet_bodies(int(args[0]), int(args[1]), float(args[2]))
    if kind == "pair1600":
        return _pair_bodies(int(args[0]))
    if kind == "lattice":
        return _lattice_bodies(int(args[0]))
    raise SystemExit(f"unknown case {case!r}")


def _generate(case: str, path: Path) -> None:
    """Write the case's maps as stored (robot id, sha256, zlib body) to ``path``."""
    from merging.grid_overlay import known_box
    from schemas import RobotMap
    from service.merge_job import compress

    rows = []
    for robot_id, posted in _bodies(case):
        robot_map = RobotMap.model_validate_json(posted)
        body = robot_map.model_dump_json().encode()  # canonical, as the service stores it
        grid = robot_map.grid
        bbox = 0
        if grid is not None:
            r0, r1, c0, c1 = known_box(grid.to_array()) or (0, 0, 0, 0)
            bbox = (r1 - r0) * (c1 - c0)
        rows.append((robot_id, hashlib.sha256(body).hexdigest(), compress(body), bbox))
    path.write_bytes(pickle.dumps(rows))


def _child(case: str, path: Path, budgeted: bool) -> dict[str, Any]:
    from service import merge_job
    from service.merge_budget import grid_size, plan_budget
    from service.merge_job import LEFT_OUT_PREFIX, JobMap, LeftOut, MergeJob
    from service.merge_worker import _address_space, _merge_limit, _set_soft_limit
    from service.settings import Settings

    rows = pickle.loads(path.read_bytes())
    maps = tuple(JobMap(robot_id, 1, sha, body) for robot_id, sha, body, _ in rows)
    shapes = [grid_size(m.body) for m in maps]
    budget: dict[str, Any] = {}
    left: tuple[LeftOut, ...] = ()
    if budgeted:  # as a merge worker with the default settings runs it
        ceiling = Settings().merge_memory_mb * _MiB
        plan = plan_budget({m.robot_id: s for m, s in zip(maps, shapes, strict=True)}, ceiling)
        left = tuple(
            LeftOut(m.robot_id, m.sha256, f"{LEFT_OUT_PREFIX}: {plan.refused[m.robot_id]}")
            for m in maps
            if m.robot_id in plan.refused
        )
        soft = _merge_limit(ceiling, _address_space(), plan.need_bytes)
        _set_soft_limit(soft, ceiling)
        budget = {
            "ceiling_mib": ceiling // _MiB,
            "estimate_mib": plan.estimate_bytes // _MiB,
            "soft_limit_mib": soft // _MiB,
            "refused": plan.refused,
        }
    before = _status()
    started = time.perf_counter()
    output = merge_job.run_merge(
        MergeJob(space="measure", version=1, stamp=0.0, maps=maps, previous=None, left_out=left)
    )
    seconds = time.perf_counter() - started
    after = _status()
    merged = json.loads(output.merged_json)
    return {
        "case": case,
        "robots": len(maps),
        "grids": [[s.width, s.height, s.known] if s else None for s in shapes],
        "known_bbox_cells": [bbox for *_, bbox in rows],
        "anchored": sum(1 for r in merged["robots"] if r["anchored"]),
        "left_out": [x.robot_id for x in output.left_out],
        "seconds": round(seconds, 1),
        "before_peak_as_mib": round(before["VmPeak"] / _MiB, 1),
        "before_rss_mib": round(before["VmRSS"] / _MiB, 1),
        "peak_as_mib": round(after["VmPeak"] / _MiB, 1),
        "peak_rss_mib": round(after["VmHWM"] / _MiB, 1),
        **budget,
    }


def _idle() -> dict[str, Any]:
    """A worker process after its imports: the budget's base."""
    from service import merge_job  # noqa: F401 - what a worker imports

    status = _status()
    return {
        "case": "idle",
        "peak_as_mib": round(status["VmPeak"] / _MiB, 1),
        "peak_rss_mib": round(status["VmHWM"] / _MiB, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="*", help="fleet:N:SIDE:RES, pair1600:SEED, lattice:SIDE")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--generate", help=argparse.SUPPRESS)
    parser.add_argument("--maps", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--json", type=Path, help="Also write the rows here.")
    parser.add_argument(
        "--budget",
        action="store_true",
        help="Merge as a worker with the default settings does: robots over the ceiling "
        "left out first (service.merge_budget), under the soft and hard RLIMIT_AS.",
    )
    args = parser.parse_args()
    if args.generate is not None:
        _generate(args.generate, args.maps)
        return
    if args.child is not None:
        row = _idle() if args.child == "idle" else _child(args.child, args.maps, args.budget)
        print(json.dumps(row))
        return
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for case in ["idle", *args.cases]:
            measured = _run_case(case, Path(tmp) / "maps.pickle", args.budget)
            if measured is not None:
                print(json.dumps(measured), flush=True)
                rows.append(measured)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")


def _run_case(case: str, maps: Path, budget: bool) -> dict[str, Any] | None:
    """Generate the case's maps in one process and measure their merge in another."""
    child = ["--child", case, *(["--budget"] if budget else [])]
    steps = [["--child", "idle"]] if case == "idle" else [["--generate", case], child]
    done = None
    for step in steps:
        done = subprocess.run(
            [sys.executable, __file__, *step, "--maps", str(maps)],
            capture_output=True,
            text=True,
            check=False,
        )
        if done.returncode != 0:
            print(f"{case}: failed\n{done.stderr[-2000:]}", file=sys.stderr)
            return None
    assert done is not None
    row: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return row


if __name__ == "__main__":
    main()
