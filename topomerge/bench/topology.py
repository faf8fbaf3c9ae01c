"""``topomerge bench topology``: grid-to-topology on real floor plans and the shipped worlds.

Three measurements (BENCHMARKS.md, "Grid topology"):

- Rooms: for every ``NAME.png`` with a ``NAME_gt_segmentation.png`` beside it, the
  regions of :func:`merging.topology.segment_regions` against the ground-truth rooms
  (recall per room, precision per region, see :mod:`topomerge.bench.metrics.rooms`) and the
  runtime per megapixel of the input grid.
- Junctions: on each shipped vector world's true occupancy grid, every ground-truth
  corner, T, X and dead end is matched to the nearest junction node of
  :func:`merging.topology.graph_from_grid` within :data:`MATCH_RADIUS_M`; it counts as
  right when the kinds agree, and as wrong when they differ or nothing is that close.
- Planning (Thrun and Bücken 1996, "Performance results"): start/goal pairs drawn uniformly from the
  largest connected piece of the configuration space; grid Dijkstra (cells settled until
  the goal) against Dijkstra over the region graph's critical lines (lines settled), and the
  length of the grid path that follows the topological plan against the optimum.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import statistics
import time
from pathlib import Path
from typing import Annotated, Any

import typer

__all__ = ["MATCH_RADIUS_M", "command", "run_benchmark"]

MATCH_RADIUS_M = 1.5
"""A ground-truth junction is matched to the nearest found junction node this close, metres
(under the corridor width of every shipped world, 1.6-2.4 m, and half their spacing)."""
JUNCTION_KINDS = ("corner", "t_junction", "x_junction", "dead_end")
"""Ground-truth landmark kinds scored for junction-type accuracy."""
FOUND_JUNCTION_KINDS = (*JUNCTION_KINDS, "opening", "unknown")
"""Node kinds of graph_from_grid that are junction candidates (doors and rooms are not)."""
STABILITY_ANGLES_DEG = (17.0, 90.0, -133.0)
"""Each floor plan is also seen in frames rotated by these angles (and shifted)."""
STABILITY_RADIUS_M = 0.5
"""A node of the rotated grid matches when one of the same kind lies this close, metres."""
STABILITY_EXIT_DEG = 10.0
"""... and each of its exits has an exit of the original node within this, degrees."""
GOALS_PER_START = 25
"""Each sampled start is paired with this many goals (one grid Dijkstra per start)."""
TIMING_REPEATS = 5
"""segment_regions runs this many times per map; the best wall time is the headline (as
``timeit`` recommends: the others measure the machine's other load), the median and the
process (CPU) time are reported too."""

# the targets BENCHMARKS.md reports against
TARGET_RECALL = 0.90
TARGET_PRECISION = 0.85
TARGET_MS_PER_MP = 400.0
TARGET_JUNCTIONS = 0.95
TARGET_COST_RATIO = 100.0
TARGET_LOSS_PCT = 2.0


def _machine() -> dict[str, Any]:
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
    }


def _map_pairs(directory: Path) -> list[tuple[str, Path, Path]]:
    pairs = []
    for png in sorted(directory.glob("*.png")):
        if png.stem.endswith("_gt_segmentation"):
            continue
        truth = png.with_name(f"{png.stem}_gt_segmentation.png")
        if truth.is_file():
            pairs.append((png.stem, png, truth))
    return pairs


def _regrid(grid: Any, theta: float, shift: tuple[float, float]) -> Any:
    """The same map seen in another frame: a grid whose axes are turned by ``theta`` and
    whose origin is moved, resampled (nearest cell) from ``grid``; both grids describe the
    same places in the same map frame, so their nodes must coincide."""
    import numpy as np

    from merging.topology.frame import GridFrame
    from schemas import OccupancyGrid, Pose2D

    src = GridFrame.of(grid)
    corners = src.cells_to_xy(
        [-0.5, -0.5, grid.height - 0.5, grid.height - 0.5],
        [-0.5, grid.width - 0.5, -0.5, grid.width - 0.5],
    )
    c, s = math.cos(theta), math.sin(theta)
    local = corners @ np.array([[c, -s], [s, c]])  # corners in the new axes
    lo, hi = local.min(axis=0), local.max(axis=0)
    res = grid.resolution
    width, height = int(np.ceil((hi[0] - lo[0]) / res)), int(np.ceil((hi[1] - lo[1]) / res))
    ox = c * lo[0] - s * lo[1] + shift[0]
    oy = s * lo[0] + c * lo[1] + shift[1]
    dst = GridFrame(res, ox, oy, theta)
    rows, cols = np.mgrid[0:height, 0:width]
    back = np.rint(src.xy_to_cells(dst.cells_to_xy(rows.ravel(), cols.ravel()))).astype(int)
    inside = (back[:, 0] >= 0) & (back[:, 0] < grid.height) & (back[:, 1] >= 0)
    inside &= back[:, 1] < grid.width
    cells = np.full(rows.size, -1, dtype=np.int8)
    cells[inside] = grid.to_array()[back[inside, 0], back[inside, 1]]
    return OccupancyGrid.from_array(
        cells.reshape(height, width), res, Pose2D(x=float(ox), y=float(oy), theta=theta)
    )


def _stability(grid: Any, config: Any) -> dict[str, Any]:
    """How many nodes of the grid reappear when the same map is seen in turned frames."""
    import numpy as np

    from merging.topology import graph_from_grid
    from schemas import normalize_angle

    base, _ = graph_from_grid(grid, config)
    kinds = {"corner", "t_junction", "x_junction", "dead_end", "opening", "door"}
    base = [n for n in base if n.kind in kinds]
    tol = math.radians(STABILITY_EXIT_DEG)
    found = exits_ok = total = 0
    for k, angle in enumerate(STABILITY_ANGLES_DEG):
        turned_grid = _regrid(grid, math.radians(angle), (0.37 * k, -0.21 * k))
        turned, _ = graph_from_grid(turned_grid, config)
        turned = [n for n in turned if n.kind in kinds]
        xy = np.array([[n.x, n.y] for n in turned]).reshape(-1, 2)
        for node in base:
            total += 1
            d = np.hypot(xy[:, 0] - node.x, xy[:, 1] - node.y)
            same = [
                i for i in np.flatnonzero(d <= STABILITY_RADIUS_M) if turned[i].kind == node.kind
            ]
            if not same:
                continue
            found += 1
            other = turned[min(same, key=lambda i: d[i])]
            exits_ok += len(other.exits) == len(node.exits) and all(
                any(abs(normalize_angle(a - b)) <= tol for b in other.exits) for a in node.exits
            )
    return {
        "nodes": len(base),
        "angles_deg": list(STABILITY_ANGLES_DEG),
        "matched": found / total if total else None,
        "matched_with_exits": exits_ok / total if total else None,
    }


def _plan_pairs(seg: Any, pairs: int, rng: Any) -> dict[str, Any]:
    """Grid versus topological planning on ``pairs`` start/goal pairs of one map."""
    import numpy as np
    from scipy import ndimage as ndi
    from scipy.sparse.csgraph import dijkstra

    from merging.topology import PathPlanner, TopologyError

    planner = PathPlanner(seg)
    t0 = time.perf_counter()
    planner.crossing_costs()
    precompute_ms = (time.perf_counter() - t0) * 1000.0
    labels, count = ndi.label(planner.space, structure=np.ones((3, 3), dtype=bool))
    if count == 0:
        raise TopologyError("the map has no configuration space to plan in")
    largest = int(np.argmax(np.bincount(labels.ravel())[1:])) + 1
    pool = np.flatnonzero((labels == largest).ravel() & (seg.labels.ravel() > 0))
    starts = math.ceil(pairs / GOALS_PER_START)
    grid_cost, topo_cost, refine_cost, optimal, planned = [], [], [], [], []
    failures = 0
    for _ in range(starts):
        start = int(rng.choice(pool))
        dist = dijkstra(planner.graph, directed=False, indices=int(planner.index[start]))
        ordered = np.sort(dist[np.isfinite(dist)])
        for picked in rng.choice(pool, size=GOALS_PER_START):
            goal = int(picked)
            d_opt = float(dist[planner.index[goal]])
            if goal == start or not math.isfinite(d_opt):
                continue
            try:
                regions, expansions = planner.region_plan(start, goal)
                length, settled, _ = planner.refine(start, goal, regions)
            except TopologyError:
                failures += 1
                continue
            grid_cost.append(int(np.searchsorted(ordered, d_opt + 1e-9, side="right")))
            topo_cost.append(expansions)
            refine_cost.append(settled)
            optimal.append(d_opt * planner.res)
            planned.append(length * planner.res)
    opt = np.asarray(optimal)
    got = np.asarray(planned)
    rel = (got - opt) / np.maximum(opt, 1e-9)
    mean_grid = float(np.mean(grid_cost))
    mean_topo = float(np.mean(topo_cost))
    return {
        "pairs": len(opt),
        "failed_pairs": failures,
        "mean_optimal_length_m": float(opt.mean()),
        "grid_expansions_mean": mean_grid,
        "topological_expansions_mean": mean_topo,
        "refinement_expansions_mean": float(np.mean(refine_cost)),
        "cost_ratio": mean_grid / mean_topo,
        "cost_ratio_with_refinement": mean_grid / (mean_topo + float(np.mean(refine_cost))),
        # Thrun and Bücken's (1996) figure: the mean increase over the mean optimal length
        "path_loss_pct": float(100.0 * (got - opt).mean() / opt.mean()),
        "path_loss_pct_mean_of_pairs": float(100.0 * rel.mean()),
        "loss_free_fraction": float(np.mean(rel < 1e-6)),
        "max_loss_m": float((got - opt).max()),
        "crossing_precompute_ms": precompute_ms,
        "topological_nodes": len(planner.line_points),
        "grid_cells": int(planner.cells.size),
    }


def _score_maps(
    directory: Path,
    pairs: int,
    seed: int,
    methods: tuple[str, ...],
    config: Any,
    progress: Any,
) -> list[dict[str, Any]]:
    import numpy as np

    from merging.topology import segment_regions
    from schemas.floorplan import floorplan_pixels, read_floorplan
    from topomerge.bench.metrics.rooms import ground_truth_rooms, room_scores

    found = _map_pairs(directory)
    if not found:
        raise typer.BadParameter(f"{directory} has no NAME.png with a NAME_gt_segmentation.png")
    rows = []
    task = progress.add_task("floor plans", total=len(found))
    for index, (name, png, truth_png) in enumerate(found):
        grid = read_floorplan(png)
        # the ground truth image is in picture order; grid row 0 is the picture's bottom row
        truth = ground_truth_rooms(floorplan_pixels(truth_png.read_bytes())[::-1])
        if truth.shape != (grid.height, grid.width):
            raise typer.BadParameter(f"{truth_png.name} is not the size of {png.name}")
        megapixels = grid.width * grid.height / 1e6
        row: dict[str, Any] = {"map": name, "width": grid.width, "height": grid.height}
        for method in methods:
            times, cpu = [], []
            for _ in range(TIMING_REPEATS):
                t0, c0 = time.perf_counter(), time.process_time()
                seg = segment_regions(grid, config, method=method)  # type: ignore[arg-type]
                times.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
            ms = min(times) * 1000.0
            median_ms = statistics.median(times) * 1000.0
            cpu_ms = statistics.median(cpu) * 1000.0
            scores = room_scores(seg.labels, truth)
            prefix = "" if method == methods[0] else f"{method}_"
            row.update(
                {
                    f"{prefix}ms": ms,
                    f"{prefix}ms_per_megapixel": ms / megapixels,
                    f"{prefix}median_ms_per_megapixel": median_ms / megapixels,
                    f"{prefix}cpu_ms_per_megapixel": cpu_ms / megapixels,
                    f"{prefix}regions": scores.regions,
                    f"{prefix}recall": scores.recall,
                    f"{prefix}precision": scores.precision,
                    f"{prefix}recall_by_area": scores.recall_by_area,
                    f"{prefix}precision_by_area": scores.precision_by_area,
                    f"{prefix}room_recalls": _per_id(seg.labels, truth, rooms=True),
                    f"{prefix}region_precisions": _per_id(seg.labels, truth, rooms=False),
                }
            )
            if method == methods[0]:
                row["rooms"] = scores.rooms
                row["method"] = method
                rng = np.random.default_rng([seed, index])
                row["planning"] = _plan_pairs(seg, pairs, rng)
                row["frame_stability"] = _stability(grid, config)
        rows.append(row)
        progress.advance(task)
    return rows


def _per_id(found: Any, truth: Any, *, rooms: bool) -> list[float]:
    """Recall of every room (or precision of every region), for pooling over maps."""
    import numpy as np
    from scipy.sparse import coo_matrix

    f = found.ravel().astype(np.int64)
    t = truth.ravel().astype(np.int64)
    both = (f > 0) & (t > 0)
    shape = (int(f.max()) + 1, int(t.max()) + 1)
    overlap = coo_matrix((np.ones(int(both.sum())), (f[both], t[both])), shape=shape).tocsr()
    if rooms:
        area = np.bincount(t, minlength=shape[1])[1:]
        best = np.asarray(overlap.max(axis=0).todense()).ravel()[1:]
    else:
        area = np.bincount(f, minlength=shape[0])[1:]
        best = np.asarray(overlap.max(axis=1).todense()).ravel()[1:]
    keep = area > 0
    return [float(v) for v in best[keep] / area[keep]]


def _score_junctions(worlds: tuple[str, ...], config: Any, progress: Any) -> dict[str, Any]:
    import numpy as np

    from merging.topology import graph_from_grid
    from robots.world_json import load_world

    per_world: list[dict[str, Any]] = []
    confusion: dict[str, dict[str, int]] = {}
    task = progress.add_task("worlds", total=len(worlds))
    for name in worlds:
        world = load_world(name)
        grid = world.true_occupancy(0.05)
        t0 = time.perf_counter()
        nodes, links = graph_from_grid(grid, config)
        ms = (time.perf_counter() - t0) * 1000.0
        found = [n for n in nodes if n.kind in FOUND_JUNCTION_KINDS]
        xy = np.array([[n.x, n.y] for n in found]).reshape(-1, 2)
        truth = [lm for lm in world.landmarks if lm.kind in JUNCTION_KINDS]
        right = 0
        errors = []
        used = set()
        for lm in truth:
            d = np.hypot(xy[:, 0] - lm.x, xy[:, 1] - lm.y) if len(xy) else np.array([])
            got = "missed"
            if d.size and d.min() <= MATCH_RADIUS_M:
                k = int(np.argmin(d))
                got = found[k].kind
                used.add(k)
                errors.append(float(d[k]))
            right += got == lm.kind
            confusion.setdefault(lm.kind, {}).setdefault(got, 0)
            confusion[lm.kind][got] += 1
        truth_xy = np.array([[lm.x, lm.y] for lm in truth]).reshape(-1, 2)
        extra = 0
        for n in found:
            if n.kind == "unknown":
                continue
            d = np.hypot(truth_xy[:, 0] - n.x, truth_xy[:, 1] - n.y)
            extra += bool(d.size == 0 or d.min() > MATCH_RADIUS_M)
        per_world.append(
            {
                "world": name,
                "landmarks": len(truth),
                "right": right,
                "accuracy": right / len(truth) if truth else None,
                "mean_position_error_m": float(np.mean(errors)) if errors else None,
                "extra_junction_nodes": extra,
                "nodes": len(nodes),
                "links": len(links),
                "ms": ms,
            }
        )
        progress.advance(task)
    total = sum(int(w["landmarks"]) for w in per_world)
    right = sum(int(w["right"]) for w in per_world)
    return {
        "match_radius_m": MATCH_RADIUS_M,
        "worlds": per_world,
        "landmarks": total,
        "right": right,
        "accuracy": right / total if total else None,
        "confusion": confusion,
    }


def run_benchmark(
    maps: Path,
    *,
    pairs: int = 1000,
    seed: int = 2026,
    worlds: tuple[str, ...] | None = None,
    methods: tuple[str, ...] = ("thrun", "bahrman"),
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run all three measurements and return the JSON document.

    Parameters
    ----------
    maps : Path
        Folder with ``NAME.png`` and ``NAME_gt_segmentation.png`` files.
    pairs : int
        Start/goal pairs per map (rounded up to a multiple of 25).
    seed : int
        Seed of the start/goal sampling.
    worlds : tuple of str, optional
        Shipped worlds for junction accuracy (all of ``robots.world_json.SHIPPED_WORLDS``).
    methods : tuple of str
        Segmentation methods; the first is the one scored against the targets.
    overrides : dict, optional
        TopologyConfig fields to change from their defaults (one set for every map).
    """
    from merging.topology import TopologyConfig

    config = TopologyConfig(**(overrides or {}))
    from rich.progress import Progress

    from robots.world_json import SHIPPED_WORLDS

    worlds = SHIPPED_WORLDS if worlds is None else worlds
    load_start = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    with Progress(transient=True) as progress:
        rows = _score_maps(maps, pairs, seed, methods, config, progress)
        junctions = _score_junctions(worlds, config, progress)
    recalls = [v for r in rows for v in r["room_recalls"]]
    precisions = [v for r in rows for v in r["region_precisions"]]
    planning = [r["planning"] for r in rows]
    result: dict[str, Any] = {
        "benchmark": "topology",
        "command": f"topomerge bench topology --maps {maps} --pairs {pairs} --seed {seed}"
        + "".join(f" --set {k}={v}" for k, v in (overrides or {}).items()),
        "machine": _machine(),
        "method": methods[0],
        "config": dataclasses.asdict(config),
        "overrides": overrides or {},
        "maps": rows,
        # pooled over every ground-truth room / found region of every map
        "mean_recall": statistics.fmean(recalls),
        "mean_precision": statistics.fmean(precisions),
        # the mean of the per-map means
        "mean_recall_of_maps": statistics.fmean(r["recall"] for r in rows),
        "mean_precision_of_maps": statistics.fmean(r["precision"] for r in rows),
        "ms_per_megapixel_median": statistics.median(r["ms_per_megapixel"] for r in rows),
        "ms_per_megapixel_max": max(r["ms_per_megapixel"] for r in rows),
        "median_run_ms_per_megapixel_median": statistics.median(
            r["median_ms_per_megapixel"] for r in rows
        ),
        # process time: what the pipeline costs when it does not share the CPU
        "cpu_ms_per_megapixel_median": statistics.median(r["cpu_ms_per_megapixel"] for r in rows),
        # the machine's 1-minute load when the run started and ended (2 cores here)
        "load_average_at_start": load_start,
        "load_average_at_end": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "junction_accuracy": junctions["accuracy"],
        "junctions": junctions,
        # means over maps of the per-map figures
        "planning_cost_ratio": statistics.fmean(p["cost_ratio"] for p in planning),
        "planning_cost_ratio_with_refinement": statistics.fmean(
            p["cost_ratio_with_refinement"] for p in planning
        ),
        "planning_path_loss_pct": statistics.fmean(p["path_loss_pct"] for p in planning),
        "planning_pairs_min": min(p["pairs"] for p in planning),
        # graph_from_grid nodes (junctions, doors) that reappear, same kind within
        # STABILITY_RADIUS_M, when each floor plan is seen in rotated and shifted frames
        "frame_stability_matched": _weighted(rows, "matched"),
        "frame_stability_matched_with_exits": _weighted(rows, "matched_with_exits"),
    }
    for other in methods[1:]:
        result[f"{other}_mean_recall"] = statistics.fmean(
            v for r in rows for v in r[f"{other}_room_recalls"]
        )
        result[f"{other}_mean_precision"] = statistics.fmean(
            v for r in rows for v in r[f"{other}_region_precisions"]
        )
        result[f"{other}_ms_per_megapixel_median"] = statistics.median(
            r[f"{other}_ms_per_megapixel"] for r in rows
        )
    result["targets"] = {
        "mean_recall": [TARGET_RECALL, result["mean_recall"] >= TARGET_RECALL],
        "mean_precision": [TARGET_PRECISION, result["mean_precision"] >= TARGET_PRECISION],
        "ms_per_megapixel_median": [
            TARGET_MS_PER_MP,
            result["ms_per_megapixel_median"] <= TARGET_MS_PER_MP,
        ],
        "junction_accuracy": [
            TARGET_JUNCTIONS,
            (result["junction_accuracy"] or 0.0) >= TARGET_JUNCTIONS,
        ],
        "planning_cost_ratio": [
            TARGET_COST_RATIO,
            result["planning_cost_ratio"] >= TARGET_COST_RATIO,
        ],
        "planning_path_loss_pct": [
            TARGET_LOSS_PCT,
            result["planning_path_loss_pct"] <= TARGET_LOSS_PCT,
        ],
    }
    return result


def _weighted(rows: list[dict[str, Any]], key: str) -> float | None:
    """A frame-stability fraction over all maps, weighted by each map's node count."""
    pairs = [
        (r["frame_stability"][key], r["frame_stability"]["nodes"])
        for r in rows
        if r["frame_stability"][key] is not None
    ]
    total = sum(n for _, n in pairs)
    return sum(v * n for v, n in pairs) / total if total else None


def _print_table(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"Grid topology ({result['method']})")
    for column in (
        "map",
        "px",
        "regions",
        "rooms",
        "recall",
        "precision",
        "ms/MP",
        "cost x",
        "loss %",
    ):
        table.add_column(column, justify="left" if column == "map" else "right")
    for row in result["maps"]:
        p = row["planning"]
        table.add_row(
            row["map"],
            f"{row['width']}x{row['height']}",
            str(row["regions"]),
            str(row["rooms"]),
            f"{100 * row['recall']:.1f}",
            f"{100 * row['precision']:.1f}",
            f"{row['ms_per_megapixel']:.0f}",
            f"{p['cost_ratio']:.0f}",
            f"{p['path_loss_pct']:.2f}",
        )
    table.add_row(
        "all",
        "",
        "",
        "",
        f"{100 * result['mean_recall']:.1f}",
        f"{100 * result['mean_precision']:.1f}",
        f"{result['ms_per_megapixel_median']:.0f} (median)",
        f"{result['planning_cost_ratio']:.0f}",
        f"{result['planning_path_loss_pct']:.2f}",
        style="bold",
    )
    console = Console()
    console.print(table)
    junctions = Table(title=f"Junction types (match radius {MATCH_RADIUS_M} m)")
    for column in ("world", "landmarks", "right", "accuracy", "extra nodes"):
        junctions.add_column(column, justify="left" if column == "world" else "right")
    for w in result["junctions"]["worlds"]:
        acc = "-" if w["accuracy"] is None else f"{100 * w['accuracy']:.1f}"
        junctions.add_row(
            w["world"], str(w["landmarks"]), str(w["right"]), acc, str(w["extra_junction_nodes"])
        )
    acc = result["junction_accuracy"]
    junctions.add_row(
        "all",
        str(result["junctions"]["landmarks"]),
        str(result["junctions"]["right"]),
        "-" if acc is None else f"{100 * acc:.1f}",
        "",
        style="bold",
    )
    console.print(junctions)
    misses = [k for k, (_, ok) in result["targets"].items() if not ok]
    console.print("targets met" if not misses else f"targets NOT met: {', '.join(misses)}")


def _parse_overrides(items: list[str]) -> dict[str, Any]:
    """``name=value`` pairs to TopologyConfig overrides, typed like the defaults."""
    from dataclasses import fields

    from merging.topology import TopologyConfig

    defaults = TopologyConfig()
    known = {f.name for f in fields(TopologyConfig)}
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or name not in known:
            raise typer.BadParameter(
                f"--set {item!r}: expected NAME=VALUE with NAME one of {sorted(known)}"
            )
        current = getattr(defaults, name)
        try:
            if isinstance(current, bool):
                out[name] = text.strip().lower() in ("1", "true", "yes", "on")
            else:
                out[name] = type(current)(text)
        except ValueError as exc:
            raise typer.BadParameter(f"--set {item!r}: {exc}") from exc
    return out


def command(
    maps: Annotated[
        Path, typer.Option("--maps", help="Folder of NAME.png + NAME_gt_segmentation.png.")
    ],
    json_out: Annotated[Path, typer.Option("--json", help="Write the result here.")],
    pairs: Annotated[int, typer.Option(help="Start/goal pairs per map for planning.")] = 1000,
    seed: Annotated[int, typer.Option(help="Seed of the start/goal sampling.")] = 2026,
    worlds: Annotated[
        str | None,
        typer.Option(help="Comma-separated shipped worlds for junction accuracy (default all)."),
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set", help="Change a TopologyConfig field for every map, e.g. narrowness_ratio=0.8."
        ),
    ] = None,
    bahrman: Annotated[
        bool, typer.Option(help="Also score Bahrman et al.'s door-hypothesis segmentation.")
    ] = True,
) -> None:
    """Rooms, runtime, junction types and planning cost of the grid-to-topology pipeline.

    Example:
    [bold]topomerge bench topology --maps ../shared/data/floorplans --json out/topology.json[/bold]
    """
    if pairs < 1:
        raise typer.BadParameter("--pairs must be at least 1")
    if not maps.is_dir():
        raise typer.BadParameter(f"--maps {maps} is not a folder")
    names = tuple(w.strip() for w in worlds.split(",") if w.strip()) if worlds else None
    methods = ("thrun", "bahrman") if bahrman else ("thrun",)
    overrides = _parse_overrides(set_ or [])
    result = run_benchmark(
        maps, pairs=pairs, seed=seed, worlds=names, methods=methods, overrides=overrides
    )
    json_out.parent.mkdir(parents=True, exist_ok=True)
    json_out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    _print_table(result)
    typer.echo(f"wrote {json_out}")
