"""``topomerge bench merge``: the whole pipeline, simulated sonar robots to merged map.

Two simulated robots (robots.simulation) explore a world from random start poses; each
builds its own map on line (robots.mapper); every 30 simulated seconds both maps are
merged (merging.merge_maps, the function the service's worker runs) and the merge is
scored against ground truth.

Definitions (also in BENCHMARKS.md):

- Two robots' nodes are *the same true landmark* when, placed in the world by the
  robots' true poses at the moment they were detected, they lie within 1 m of the same
  ground-truth landmark of a compatible kind (worlds with a landmark list), or within
  1 m of each other with the same kind (floor plans, which list no landmarks); pairs are
  one-to-one, nearest first.
- The *oracle alignment* is the least-squares rigid fit of B's map frame into A's over
  those pairs: it carries the robots' own drift, so it is the best a merge could do.
- A merge is *correct* when B's estimated pose in A's frame is within 0.5 m and 3 degrees
  of the oracle alignment and more than half of its anchors are true pairs.
- A run is *overlapping* when the robots share at least four true landmarks at the end;
  *disjoint* runs put the robots in two halves of one building separated by a 4 m wall
  band, or in two different buildings: any merge there is a false merge.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Any

import typer

from topomerge.bench.scoring import (
    MIN_SHARED,
    ROTATION_TOLERANCE_DEG,
    TRANSLATION_TOLERANCE_M,
    median,
    pose_error,
    rate,
    within_tolerance,
)

__all__ = ["DEFAULT_FLOORPLANS", "DEFAULT_WORLDS", "command", "run_benchmark"]

DEFAULT_WORLDS = ("hospital", "office_loop", "maze", "corridor_grid")
FLOORPLAN_DIR = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "floorplans"
DEFAULT_FLOORPLANS = ("lab_intel.png", "Freiburg79_scan.png")
SAME_LANDMARK_M = 1.0
MERGE_EVERY_S = 30.0
SPLIT_GAP_M = 4.0
SONAR = "pioneer_at"  # Dedeoglu et al.'s (1999) Pioneer AT: 7 transducers, sides and front


@dataclass
class RunResult:
    """One run's outcome (JSON row)."""

    world: str
    kind: str  # "same_building", "split" or "cross"
    seed: int
    compass: bool
    minutes: float
    shared: int
    accepted: bool
    correct: bool
    translation_error_m: float | None
    rotation_error_deg: float | None
    start_translation_error_m: float | None
    start_rotation_error_deg: float | None
    anchors: int
    true_anchors: int
    minutes_to_first_correct_merge: float | None
    minutes_to_first_merge: float | None
    nodes: tuple[int, int]
    reason: str
    wall_s: float


def _compatible(a: str, b: str) -> bool:
    return a == b or {a, b} == {"door", "opening"}


def _node_truth(
    world: Any, mapper: Any, robot_map: Any
) -> list[tuple[str, str, tuple[float, float]]]:
    """(node id, kind, true world position of its first detection) for every node."""
    where = mapper.truth.node_true_positions()
    return [(n.id, n.kind, where[n.id]) for n in robot_map.nodes if n.id in where]


def _same_landmarks(world: Any, ta: list[Any], tb: list[Any]) -> list[tuple[str, str]]:
    """One-to-one pairs of node ids (A, B) that are the same true landmark."""
    import numpy as np

    pairs: list[tuple[float, str, str]] = []
    if world.landmarks:

        def label(entries: list[Any]) -> dict[str, tuple[str, float]]:
            out: dict[str, tuple[str, float]] = {}
            for node_id, kind, (x, y) in entries:
                best = None
                for lm in world.landmarks:
                    if not _compatible(kind, lm.kind):
                        continue
                    d = math.hypot(lm.x - x, lm.y - y)
                    if d <= SAME_LANDMARK_M and (best is None or d < best[1]):
                        best = (lm.id, d)
                if best is not None:
                    out[node_id] = best
            return out

        la, lb = label(ta), label(tb)
        for ida, (lm_a, da) in la.items():
            for idb, (lm_b, db) in lb.items():
                if lm_a == lm_b:
                    pairs.append((da + db, ida, idb))
    else:
        for ida, ka, pa in ta:
            for idb, kb, pb in tb:
                if ka == kb:
                    d = float(np.hypot(pa[0] - pb[0], pa[1] - pb[1]))
                    if d <= SAME_LANDMARK_M:
                        pairs.append((d, ida, idb))
    pairs.sort()
    used_a: set[str] = set()
    used_b: set[str] = set()
    out: list[tuple[str, str]] = []
    for _, a, b in pairs:
        if a not in used_a and b not in used_b:
            used_a.add(a)
            used_b.add(b)
            out.append((a, b))
    return out


def _split_world(world: Any, side: str, cut_x: float) -> Any:
    """One half of a building: everything beyond a wall band around ``cut_x`` is shut off."""
    import numpy as np

    from robots.world import World
    from robots.world_bitmap import world_from_grid
    from schemas import OccupancyGrid

    edge = cut_x - SPLIT_GAP_M / 2 if side == "left" else cut_x + SPLIT_GAP_M / 2
    keep_left = side == "left"
    if world.grid is not None:
        cells = world.grid.to_array().copy()
        xs = world.grid.origin.x + (np.arange(world.grid.width) + 0.5) * world.grid.resolution
        beyond = xs >= edge if keep_left else xs <= edge
        cells[:, beyond] = 100
        grid = OccupancyGrid.from_array(cells, world.grid.resolution, world.grid.origin)
        return world_from_grid(grid, name=f"{world.name}-{side}")
    walls = []
    for x0, y0, x1, y1 in world.walls.tolist():
        inside0 = (x0 <= edge) if keep_left else (x0 >= edge)
        inside1 = (x1 <= edge) if keep_left else (x1 >= edge)
        if inside0 and inside1:
            walls.append((x0, y0, x1, y1))
        elif inside0 or inside1:
            f = (edge - x0) / (x1 - x0)
            ym = y0 + f * (y1 - y0)
            walls.append((x0, y0, edge, ym) if inside0 else (edge, ym, x1, y1))
    _, ymin, _, ymax = world.bounds
    walls.append((edge, ymin - 1.0, edge, ymax + 1.0))
    doors = [
        d for d in world.doors if ((d.centre[0] <= edge) if keep_left else (d.centre[0] >= edge))
    ]
    landmarks = [lm for lm in world.landmarks if ((lm.x <= edge) if keep_left else (lm.x >= edge))]
    return World(walls, doors=doors, landmarks=landmarks, name=f"{world.name}-{side}")


def _load(world_spec: str) -> Any:
    from robots.world_json import load_world

    return load_world(world_spec)


def _robot(world: Any, pose: Any, compass: bool, seed: int) -> Any:
    from robots.simulation import RobotConfig, SimulatedRobot

    config = RobotConfig() if compass else RobotConfig(compass=None)
    return SimulatedRobot(world, pose, SONAR, config=config, rng=seed)


def _score(
    world_a: Any, world_b: Any, mappers: list[Any], maps: list[Any], result: Any
) -> dict[str, Any]:
    import numpy as np

    from merging.rigid_fit import fit_rigid_2d
    from schemas.geometry import compose, invert

    ta = _node_truth(world_a, mappers[0], maps[0])
    tb = _node_truth(world_b, mappers[1], maps[1])
    pairs = _same_landmarks(world_a, ta, tb) if world_a is world_b else []
    match = result.matches[(maps[0].robot_id, maps[1].robot_id)]
    out: dict[str, Any] = {
        "shared": len(pairs),
        "accepted": match.accepted,
        "correct": False,
        "reason": match.reason,
        "refusal": None if match.refusal is None else match.refusal.value,
        "t_err": None,
        "r_err": None,
        "start_t": None,
        "start_r": None,
        "anchors": 0,
        "true_anchors": 0,
    }
    if match.best is None:
        return out
    true_set = set(pairs)
    ids_a = [n.id for n in maps[0].nodes]
    ids_b = [n.id for n in maps[1].nodes]
    anchors = [
        (ids_a[i], ids_b[j])
        for i, j in zip(match.best.a.tolist(), match.best.b.tolist(), strict=True)
    ]
    # counted for the best transform, accepted or not: anchor recall is how many of the
    # shared landmarks the consistency check keeps (odometry-bent maps lose anchors)
    out["anchors"] = len(anchors)
    out["true_anchors"] = sum(1 for p in anchors if p in true_set)
    if not match.accepted:
        return out
    pa, pb = result.poses[maps[0].robot_id], result.poses[maps[1].robot_id]
    est = compose(invert((pa.x, pa.y, pa.theta)), (pb.x, pb.y, pb.theta))
    wa, wb = mappers[0].truth.world_from_map, mappers[1].truth.world_from_map
    if wa is not None and wb is not None:
        truth = compose(invert(tuple(wa)), tuple(wb))
        out["start_t"], out["start_r"] = pose_error(est, truth)
    if len(pairs) >= 2:
        xy_a = {n.id: (n.x, n.y) for n in maps[0].nodes}
        xy_b = {n.id: (n.x, n.y) for n in maps[1].nodes}
        oracle = fit_rigid_2d(
            np.array([xy_b[b] for _, b in pairs]), np.array([xy_a[a] for a, _ in pairs])
        )
        out["t_err"], out["r_err"] = pose_error(est, oracle)
        out["correct"] = (
            within_tolerance(out["t_err"], out["r_err"])
            and out["true_anchors"] > out["anchors"] / 2
        )
    return out


def _run(task: dict[str, Any]) -> RunResult:
    """One run, in a worker process: simulate, map, merge every 30 s, score."""
    import numpy as np

    from merging import merge_maps
    from robots.mapper import RobotMapper
    from robots.simulation import run_robots

    t0 = time.perf_counter()
    rng = np.random.default_rng(task["seed"])
    base = _load(task["world"])
    if task["kind"] == "cross":
        world_a, world_b = base, _load(task["other"])
    elif task["kind"] == "split":
        xmin, _, xmax, _ = base.bounds
        cut = 0.5 * (xmin + xmax)
        world_a, world_b = _split_world(base, "left", cut), _split_world(base, "right", cut)
    else:
        world_a = world_b = base
    starts = [
        world_a.random_free_pose(rng, clearance=0.6),
        world_b.random_free_pose(rng, clearance=0.6),
    ]
    robots = [
        _robot(w, s, task["compass"], task["seed"] * 10 + k)
        for k, (w, s) in enumerate(zip((world_a, world_b), starts, strict=True))
    ]
    mappers = [RobotMapper(f"r{k}") for k in range(2)]
    first_merge = first_correct = None
    score: dict[str, Any] = {}
    maps: list[Any] = []
    steps_per_merge = round(MERGE_EVERY_S / robots[0].config.dt)
    total = task["minutes"] * 60.0
    cache: dict[Any, Any] = {}
    previous = None
    seq = 0
    for step, frames in enumerate(run_robots(robots, total), start=1):
        for mapper, frame in zip(mappers, frames, strict=True):
            mapper.process(frame)
        if step % steps_per_merge and step != round(total / robots[0].config.dt):
            continue
        seq += 1
        maps = [m.snapshot(seq=seq) for m in mappers]
        result = merge_maps(maps, previous=previous, cache=cache)
        previous = result.merged
        score = _score(world_a, world_b, mappers, maps, result)
        minutes = frames[0].t / 60.0
        if score["accepted"] and first_merge is None:
            first_merge = minutes
        if score["correct"] and first_correct is None:
            first_correct = minutes
    return RunResult(
        world=task["world"]
        if task["kind"] != "cross"
        else f"{task['world']}+{_label(task['other'])}",
        kind=task["kind"],
        seed=task["seed"],
        compass=task["compass"],
        minutes=task["minutes"],
        shared=score.get("shared", 0),
        accepted=bool(score.get("accepted")),
        correct=bool(score.get("correct")),
        translation_error_m=score.get("t_err"),
        rotation_error_deg=score.get("r_err"),
        start_translation_error_m=score.get("start_t"),
        start_rotation_error_deg=score.get("start_r"),
        anchors=score.get("anchors", 0),
        true_anchors=score.get("true_anchors", 0),
        minutes_to_first_correct_merge=first_correct,
        minutes_to_first_merge=first_merge,
        nodes=(len(maps[0].nodes), len(maps[1].nodes)) if maps else (0, 0),
        reason=score.get("reason", ""),
        wall_s=round(time.perf_counter() - t0, 2),
    )


def _tasks(worlds: list[str], runs: int, minutes: float, seed: int) -> list[dict[str, Any]]:
    tasks: list[dict[str, Any]] = []
    for w_index, world in enumerate(worlds):
        for r in range(runs):
            tasks.append(
                {
                    "world": world,
                    "kind": "same_building",
                    "seed": seed + 1000 * w_index + r,
                    "compass": r % 2 == 0,
                    "minutes": minutes,
                }
            )
        for k in range(2):  # one split run with a compass, one without
            tasks.append(
                {
                    "world": world,
                    "kind": "split",
                    "seed": seed + 1000 * w_index + 500 + k,
                    "compass": k == 0,
                    "minutes": minutes,
                }
            )
        if len(worlds) > 1:
            tasks.append(
                {
                    "world": world,
                    "kind": "cross",
                    "other": worlds[(w_index + 1) % len(worlds)],
                    "seed": seed + 1000 * w_index + 700,
                    "compass": w_index % 2 == 1,
                    "minutes": minutes,
                }
            )
    return tasks


def _label(world: str) -> str:
    """A world's short name: a shipped name as is, a floor-plan path by its file stem."""
    return Path(world).stem if world.endswith((".png", ".pgm", ".json")) else world


def _summary(rows: list[RunResult]) -> dict[str, Any]:
    over = [r for r in rows if r.kind == "same_building" and r.shared >= MIN_SHARED]
    disjoint = [r for r in rows if r.kind in ("split", "cross")]
    good = [r for r in over if r.correct]
    accepted = [r for r in rows if r.accepted]
    anchors = sum(r.anchors for r in accepted if r.kind == "same_building")
    return {
        "runs": len(rows),
        "overlapping_runs": len(over),
        "non_overlapping_same_building_runs": sum(
            1 for r in rows if r.kind == "same_building" and r.shared < MIN_SHARED
        ),
        "correct_merges": len(good),
        "success_rate": rate(len(good), len(over)),
        "wrong_merges": sum(1 for r in over if r.accepted and not r.correct),
        "disjoint_runs": len(disjoint),
        "false_merges": sum(1 for r in disjoint if r.accepted),
        "median_translation_error_m": median([r.translation_error_m for r in good]),
        "median_rotation_error_deg": median([r.rotation_error_deg for r in good]),
        "median_start_translation_error_m": median([r.start_translation_error_m for r in good]),
        "median_start_rotation_error_deg": median([r.start_rotation_error_deg for r in good]),
        "anchor_precision": rate(
            sum(r.true_anchors for r in accepted if r.kind == "same_building"), anchors
        ),
        "median_minutes_to_first_correct_merge": median(
            [r.minutes_to_first_correct_merge for r in good]
        ),
        # true anchors of the best transform (accepted or not) over the true landmarks the
        # two maps share, at the last merge of each overlapping run
        "median_anchor_recall": median([r.true_anchors / r.shared for r in over if r.shared]),
    }


def run_benchmark(
    worlds: list[str],
    runs: int = 4,
    minutes: float = 10.0,
    seed: int = 2026,
    workers: int | None = None,
) -> dict[str, Any]:
    """Run every task (in parallel processes) and summarise; see the module docstring."""
    from rich.progress import Progress

    tasks = _tasks(worlds, runs, minutes, seed)
    rows: list[RunResult] = []
    workers = workers or min(2, os.cpu_count() or 1)
    with Progress(transient=True) as progress, ProcessPoolExecutor(max_workers=workers) as pool:
        bar = progress.add_task("runs", total=len(tasks))
        for row in pool.map(_run, tasks):
            rows.append(row)
            progress.advance(bar)
    per_world = {_label(w): _summary([r for r in rows if r.world == w]) for w in worlds}
    return {
        "benchmark": "merge",
        "seed": seed,
        "minutes_per_run": minutes,
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
        },
        "tolerances": {
            "translation_m": TRANSLATION_TOLERANCE_M,
            "rotation_deg": ROTATION_TOLERANCE_DEG,
            "min_shared_true_landmarks": MIN_SHARED,
            "same_landmark_m": SAME_LANDMARK_M,
        },
        **_summary(rows),
        # the aliased grid is refused by design (docs/merging.md): the rest, apart
        "without_corridor_grid": _summary([r for r in rows if "corridor_grid" not in r.world]),
        "worlds": per_world,
        "rows": [asdict(r) for r in rows],
    }


def _print(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(
        title=f"merge (end to end, {result['minutes_per_run']} simulated minutes per run)"
    )
    for col in (
        "world",
        "overlapping",
        "correct",
        "success",
        "wrong",
        "disjoint",
        "false",
        "t err m",
        "r err deg",
        "min to merge",
    ):
        table.add_column(col, justify="left" if col == "world" else "right")

    def fmt(v: Any, pct: bool = False) -> str:
        if v is None:
            return "-"
        return f"{100 * v:.0f} %" if pct else (f"{v:.2f}" if isinstance(v, float) else str(v))

    for name, s in [*result["worlds"].items(), ("all", result)]:
        table.add_row(
            name,
            fmt(s["overlapping_runs"]),
            fmt(s["correct_merges"]),
            fmt(s["success_rate"], True),
            fmt(s["wrong_merges"]),
            fmt(s["disjoint_runs"]),
            fmt(s["false_merges"]),
            fmt(s["median_translation_error_m"]),
            fmt(s["median_rotation_error_deg"]),
            fmt(s["median_minutes_to_first_correct_merge"]),
        )
    Console(width=max(Console().width, 120)).print(table)


def command(
    json_out: Annotated[Path, typer.Option("--json", help="Write the result here.")],
    world: Annotated[
        list[str] | None,
        typer.Option("--world", help="World name or floor-plan path; repeat for several."),
    ] = None,
    runs: Annotated[
        int, typer.Option(help="Runs with both robots in one building, per world.")
    ] = 8,
    minutes: Annotated[float, typer.Option(help="Simulated minutes per run.")] = 10.0,
    seed: Annotated[int, typer.Option(help="Seed of every random choice.")] = 2026,
    workers: Annotated[int, typer.Option(help="Worker processes (default: up to 2).")] = 0,
) -> None:
    """Simulated robots explore, map and get merged; every merge is scored against ground truth.

    Default worlds: the four shipped ones and two real floor plans from ../shared/data.

    Example: [bold]topomerge bench merge --json out/merge.json --runs 8[/bold]
    """
    if runs < 1 or minutes <= 0:
        raise typer.BadParameter("--runs must be >= 1 and --minutes > 0")
    worlds = (
        list(world)
        if world
        else [
            *DEFAULT_WORLDS,
            *[
                str(FLOORPLAN_DIR / name)
                for name in DEFAULT_FLOORPLANS
                if (FLOORPLAN_DIR / name).exists()
            ],
        ]
    )
    result = run_benchmark(worlds, runs=runs, minutes=minutes, seed=seed, workers=workers or None)
    json_out.parent.mkdir(parents=True, exist_ok=True)
    json_out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    _print(result)
    typer.echo(f"wrote {json_out}")
