"""``topomerge bench merge-synthetic``: pairwise and N-robot merging on procedural buildings."""

from __future__ import annotations

import json
import math
import platform
import statistics
import time
from collections.abc import Iterator
from dataclasses import dataclass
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

__all__ = ["command", "run_benchmark", "synthetic_pairs"]

LAYOUTS = ("irregular", "wings", "corridor_grid")
MERGE_SIZES = (10, 50, 200, 1000)


@dataclass
class _PairOutcome:
    layout: str
    compass: bool
    overlap: bool
    shared: int
    accepted: bool
    correct: bool
    translation_error: float | None
    rotation_error: float | None
    truth_translation_error: float | None
    truth_rotation_error: float | None
    anchors: int
    true_anchors: int
    reason: str
    refusal: str | None
    ms: float


def _building(layout: str, rng: Any) -> Any:
    from topomerge.bench.synthetic_buildings import corridor_grid, irregular_building

    if layout == "corridor_grid":
        return corridor_grid(rng, n_cells=int(rng.integers(6, 10)))
    if layout == "wings":
        return irregular_building(
            rng,
            nx_cells=int(rng.integers(7, 11)),
            ny_cells=int(rng.integers(2, 4)),
            keep_extra=float(rng.uniform(0.1, 0.3)),
            door_spacing=float(rng.uniform(5.0, 9.0)),
            name="wings",
        )
    return irregular_building(
        rng,
        nx_cells=int(rng.integers(5, 9)),
        ny_cells=int(rng.integers(4, 7)),
        keep_extra=float(rng.uniform(0.2, 0.5)),
        door_spacing=float(rng.uniform(5.0, 10.0)),
    )


def _score_pair(layout: str, compass: bool, va: Any, vb: Any, overlap: bool) -> _PairOutcome:
    from merging import merge_maps
    from schemas.geometry import compose, invert
    from topomerge.bench.synthetic_buildings import oracle_alignment, true_correspondences

    shared = len(true_correspondences(va, vb))
    t0 = time.perf_counter()
    result = merge_maps([va.robot_map, vb.robot_map])
    ms = 1000.0 * (time.perf_counter() - t0)
    match = result.matches[(va.robot_map.robot_id, vb.robot_map.robot_id)]
    accepted = match.accepted
    anchors = true_anchors = 0
    t_err = r_err = tt_err = tr_err = None
    correct = False
    if match.best is not None:
        # for the best transform, accepted or not: anchor recall counts refused pairs too
        anchors = match.best.count
        true_anchors = sum(
            1
            for i, j in zip(match.best.a.tolist(), match.best.b.tolist(), strict=True)
            if va.truth[i] is not None and va.truth[i] == vb.truth[j]
        )
    if accepted and match.best is not None:
        oracle = oracle_alignment(va, vb)
        truth = compose(invert(va.frame_pose), vb.frame_pose)
        tt_err, tr_err = pose_error(match.best.pose, truth)
        if oracle is not None:
            t_err, r_err = pose_error(match.best.pose, oracle)
            correct = within_tolerance(t_err, r_err) and true_anchors > anchors / 2
    return _PairOutcome(
        layout,
        compass,
        overlap,
        shared,
        accepted,
        correct,
        t_err,
        r_err,
        tt_err,
        tr_err,
        anchors,
        true_anchors,
        match.reason,
        None if match.refusal is None else match.refusal.value,
        ms,
    )


def synthetic_pairs(
    seed: int, trials: int, noise: Any = None
) -> Iterator[tuple[str, bool, Any, Any, bool]]:
    """The benchmark's pairs: per trial an overlapping pair, then a disjoint one if any.

    Layouts cycle through :data:`LAYOUTS`, compass and odometry robots alternate every
    full cycle; a trial whose two views share fewer than ``MIN_SHARED`` true landmarks
    is drawn again. The disjoint view starts outside view A and may not enter it (skipped
    when it found nothing or still shares a landmark).

    Parameters
    ----------
    seed : int
        Seed of every random choice (the benchmark's default is 2026; tune on others).
    trials : int
        Overlapping pairs.
    noise : topomerge.bench.synthetic_buildings.NoiseModel, optional
        The robots' noise (default: the benchmark's).

    Yields
    ------
    layout, compass, view_a, view_other, overlapping
    """
    import numpy as np

    from topomerge.bench.synthetic_buildings import cut_view, true_correspondences

    rng = np.random.default_rng(seed)
    trial = 0
    while trial < trials:
        layout = LAYOUTS[trial % len(LAYOUTS)]
        compass = bool((trial // len(LAYOUTS)) % 2)
        building = _building(layout, rng)
        budget_a, budget_b = (int(x) for x in rng.integers(10, 45, size=2))
        start = int(rng.integers(building.size))
        va = cut_view(building, "a", start, budget_a, rng, compass=compass, noise=noise)
        other = int(rng.choice(sorted(va.visited)))
        vb = cut_view(building, "b", other, budget_b, rng, compass=compass, noise=noise)
        rest = [n for n in range(building.size) if n not in va.visited]
        if len(true_correspondences(va, vb)) < MIN_SHARED or not rest:
            continue  # draw again: this pair does not meet the definition
        away = int(rng.choice(rest))
        vd = cut_view(
            building, "d", away, budget_b, rng, compass=compass, forbidden=va.visited, noise=noise
        )
        yield layout, compass, va, vb, True
        if vd.robot_map.nodes and not true_correspondences(va, vd):
            yield layout, compass, va, vd, False
        trial += 1


def _pair_trials(seed: int, pairs: int, progress: Any) -> list[_PairOutcome]:
    out: list[_PairOutcome] = []
    task = progress.add_task("pairs", total=pairs)
    for layout, compass, va, other, overlap in synthetic_pairs(seed, pairs):
        out.append(_score_pair(layout, compass, va, other, overlap))
        if overlap:
            progress.advance(task)
    return out


def _merge_timing(seed: int, progress: Any) -> dict[str, float]:
    import numpy as np

    from merging import merge_maps
    from topomerge.bench.synthetic_buildings import cut_view, irregular_building

    rng = np.random.default_rng(seed + 1)
    timings: dict[str, float] = {}
    task = progress.add_task("merge timing", total=len(MERGE_SIZES))
    for size in MERGE_SIZES:
        cells = max(3, math.ceil(math.sqrt(size / 2.2)) + 1)
        building = irregular_building(rng, cells, cells, keep_extra=0.4, door_spacing=7.0)
        budget = int(size / 1.0)  # 20 % missed and 25 % added leave the count about equal
        samples = []
        repeats = 3 if size >= 1000 else 9
        for _ in range(repeats):
            start = int(rng.integers(building.size))
            va = cut_view(building, "a", start, budget, rng, compass=False)
            vb = cut_view(
                building, "b", int(rng.choice(sorted(va.visited))), budget, rng, compass=False
            )
            t0 = time.perf_counter()
            merge_maps([va.robot_map, vb.robot_map])
            samples.append(1000.0 * (time.perf_counter() - t0))
        nodes = (len(va.robot_map.nodes) + len(vb.robot_map.nodes)) // 2
        timings[str(size)] = round(statistics.median(samples), 2)
        timings[f"{size}_actual_nodes"] = nodes
        progress.advance(task)
    return timings


def _n_robot_trials(seed: int, runs: int, robots: int, progress: Any) -> list[dict[str, Any]]:
    import numpy as np

    from merging import merge_maps
    from schemas.geometry import compose, invert
    from topomerge.bench.synthetic_buildings import (
        cut_view,
        irregular_building,
        oracle_alignment,
        true_correspondences,
    )

    rng = np.random.default_rng(seed + 2)
    out = []
    task = progress.add_task(f"{robots}-robot merges", total=runs)
    for run in range(runs):
        building = irregular_building(rng, 8, 7, keep_extra=0.35)
        compass = bool(run % 2)
        views = []
        start = int(rng.integers(building.size))
        for k in range(robots):
            view = cut_view(
                building, f"r{k}", start, int(rng.integers(25, 45)), rng, compass=compass
            )
            views.append(view)
            start = int(rng.choice(sorted(view.visited)))
        result = merge_maps([v.robot_map for v in views])
        together = len(result.merged.components) == 1
        correct = together
        checked = 0
        for va, vb in ((a, b) for i, a in enumerate(views) for b in views[i + 1 :]):
            if len(true_correspondences(va, vb)) < MIN_SHARED:
                continue
            pa = result.poses[va.robot_map.robot_id]
            pb = result.poses[vb.robot_map.robot_id]
            sa = result.merged.robot(va.robot_map.robot_id)
            sb = result.merged.robot(vb.robot_map.robot_id)
            if sa is None or sb is None or sa.component != sb.component:
                correct = False
                continue
            est = compose(invert((pa.x, pa.y, pa.theta)), (pb.x, pb.y, pb.theta))
            oracle = oracle_alignment(va, vb)
            assert oracle is not None
            t_err, r_err = pose_error(est, oracle)
            checked += 1
            if not within_tolerance(t_err, r_err):
                correct = False
        out.append(
            {"together": together, "correct": correct, "pairs_checked": checked, "compass": compass}
        )
        progress.advance(task)
    return out


def _summarise(rows: list[_PairOutcome]) -> dict[str, Any]:
    over = [r for r in rows if r.overlap]
    disj = [r for r in rows if not r.overlap]
    good = [r for r in over if r.correct]
    accepted = [r for r in rows if r.accepted]
    anchors = sum(r.anchors for r in accepted)
    return {
        "overlapping_pairs": len(over),
        "correct_merges": len(good),
        "success_rate": rate(len(good), len(over)),
        "wrong_merges": sum(1 for r in over if r.accepted and not r.correct),
        "refused_overlapping": sum(1 for r in over if not r.accepted),
        "disjoint_pairs": len(disj),
        "false_merges": sum(1 for r in disj if r.accepted),
        "median_translation_error_m": median(
            [r.translation_error for r in good if r.translation_error is not None]
        ),
        "median_rotation_error_deg": median(
            [r.rotation_error for r in good if r.rotation_error is not None]
        ),
        "median_translation_error_vs_truth_m": median(
            [r.truth_translation_error for r in good if r.truth_translation_error is not None]
        ),
        "median_rotation_error_vs_truth_deg": median(
            [r.truth_rotation_error for r in good if r.truth_rotation_error is not None]
        ),
        "anchor_precision": rate(sum(r.true_anchors for r in accepted), anchors),
        # true anchors of the best transform (accepted or not) over the shared landmarks
        "median_anchor_recall": median([r.true_anchors / r.shared for r in over if r.shared]),
        "median_pair_ms": median([r.ms for r in rows]),
    }


def run_benchmark(seed: int = 2026, pairs: int = 300, n_robot_runs: int = 30) -> dict[str, Any]:
    """Run the whole benchmark and return the JSON-ready result (see BENCHMARKS.md)."""
    from rich.progress import Progress

    with Progress(transient=True) as progress:
        rows = _pair_trials(seed, pairs, progress)
        timing = _merge_timing(seed, progress)
        n_robot = _n_robot_trials(seed, n_robot_runs, 5, progress)
    summary = _summarise(rows)
    by_layout = {}
    for layout in LAYOUTS:
        for compass in (True, False):
            subset = [r for r in rows if r.layout == layout and r.compass == compass]
            by_layout[f"{layout}/{'compass' if compass else 'odometry'}"] = _summarise(subset)
    by_shared = {}
    for lo, hi in ((4, 5), (6, 7), (8, 11), (12, 10_000)):
        subset = [
            r for r in rows if r.overlap and lo <= r.shared <= hi and r.layout != "corridor_grid"
        ]
        key = f"{lo}+" if hi > 1000 else f"{lo}-{hi}"
        by_shared[key] = {
            "pairs": len(subset),
            "success_rate": rate(sum(r.correct for r in subset), len(subset)),
        }
    non_aliased = [r for r in rows if r.layout != "corridor_grid"]
    reasons: dict[str, int] = {}
    for r in rows:
        if r.overlap and not r.accepted:
            key = r.refusal or "accepted_but_not_counted"
            reasons[key] = reasons.get(key, 0) + 1
    return {
        "benchmark": "merge-synthetic",
        "seed": seed,
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "cpus": __import__("os").cpu_count(),
        },
        "tolerances": {
            "translation_m": TRANSLATION_TOLERANCE_M,
            "rotation_deg": ROTATION_TOLERANCE_DEG,
            "min_shared_true_landmarks": MIN_SHARED,
        },
        **summary,
        "non_aliased": _summarise(non_aliased),
        "by_layout": by_layout,
        "success_by_shared_landmarks": by_shared,
        "refusal_reasons_on_overlapping": reasons,
        "merge_ms": timing,
        "n_robot_success_rate": rate(sum(r["correct"] for r in n_robot), len(n_robot)),
        "n_robot_runs": len(n_robot),
        "n_robot_together_rate": rate(sum(r["together"] for r in n_robot), len(n_robot)),
    }


def _print_table(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"merge-synthetic (seed {result['seed']})")
    for col in (
        "layout",
        "overlapping",
        "correct",
        "success",
        "wrong",
        "disjoint",
        "false",
        "t err m",
        "r err deg",
    ):
        table.add_column(col, justify="right" if col != "layout" else "left")

    def row(name: str, s: dict[str, Any]) -> None:
        table.add_row(
            name,
            str(s["overlapping_pairs"]),
            str(s["correct_merges"]),
            "-" if s["success_rate"] is None else f"{100 * s['success_rate']:.1f} %",
            str(s["wrong_merges"]),
            str(s["disjoint_pairs"]),
            str(s["false_merges"]),
            "-"
            if s["median_translation_error_m"] is None
            else f"{s['median_translation_error_m']:.3f}",
            "-"
            if s["median_rotation_error_deg"] is None
            else f"{s['median_rotation_error_deg']:.2f}",
        )

    for name, s in result["by_layout"].items():
        row(name, s)
    row("all but corridor_grid", result["non_aliased"])
    row("all", result)
    console = Console(width=max(Console().width, 110))
    console.print(table)
    timing = ", ".join(
        f"{k} nodes: {v} ms" for k, v in result["merge_ms"].items() if "actual" not in k
    )
    console.print(f"merge time (median, two robots): {timing}")
    console.print(
        f"anchor precision {result['anchor_precision']}; 5-robot success "
        f"{result['n_robot_success_rate']} over {result['n_robot_runs']} runs"
    )


def command(
    json_out: Annotated[Path, typer.Option("--json", help="Write the result here.")],
    seed: Annotated[int, typer.Option(help="Seed of every random choice.")] = 2026,
    pairs: Annotated[int, typer.Option(help="Overlapping pairs (each with a disjoint one).")] = 300,
    n_robot_runs: Annotated[int, typer.Option("--n-robot-runs", help="5-robot merges.")] = 30,
) -> None:
    """Merge synthetic robot views of procedural buildings and score them against ground truth.

    Example: [bold]topomerge bench merge-synthetic --json out/merge_synthetic.json[/bold]
    """
    if pairs < 1:
        raise typer.BadParameter("--pairs must be at least 1")
    result = run_benchmark(seed=seed, pairs=pairs, n_robot_runs=n_robot_runs)
    json_out.parent.mkdir(parents=True, exist_ok=True)
    json_out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    _print_table(result)
    typer.echo(f"wrote {json_out}")
