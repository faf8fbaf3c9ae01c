"""``topomerge bench merge-grids``: grid-only robots merged on real floor plans and laser grids."""

from __future__ import annotations

import json
import math
import platform
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from topomerge.bench.scoring import (
    ROTATION_TOLERANCE_DEG,
    TRANSLATION_TOLERANCE_M,
    median,
    rate,
    within_tolerance,
)

__all__ = ["command", "run_benchmark"]

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
FLOORPLANS = (
    "lab_ipa",
    "lab_intel",
    "Freiburg52_scan",
    "Freiburg79_scan",
    "office_a",
    "office_b",
    "lab_a_scan",
    "NLB",
)
OVERLAP_BANDS = ((0.15, 0.3), (0.3, 0.5), (0.5, 0.8))
SIDE_1600 = 1600
PEER_METHOD = (
    "OpenCV AKAZE + ratio test both ways + RANSAC estimateAffinePartial2D; "
    "accepted when inliers / (8 + 0.3 matches) >= 1.0"
)
PEER_MISSING = "OpenCV is not installed: pip install '.[peer]' to run the m-explore-style baseline"


@dataclass
class _Outcome:
    source: str
    kind: str
    overlap: float
    accepted: bool
    correct: bool
    translation_error: float | None
    rotation_error: float | None
    ms: float
    evidence: float | None = None
    rival: float | None = None
    agree_share: float | None = None
    free_share: float | None = None
    patches: float | None = None
    significance: float | None = None
    uniqueness: float | None = None
    reason: str = ""
    refusal: str = ""
    grid_correct: bool | None = None


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _error(est: Any, truth: Any, centre: tuple[float, float]) -> tuple[float, float]:
    """Translation error at the overlap centre (m) and rotation error (degrees)."""
    from schemas.geometry import transform_points

    c = np.asarray([centre], dtype=np.float64)
    gap = transform_points(est, c) - transform_points(truth, c)
    return (
        float(math.hypot(gap[0, 0], gap[0, 1])),
        abs(math.degrees(math.remainder(est[2] - truth[2], 2 * math.pi))),
    )


def _merge(pair: Any, grid_config: Any) -> tuple[bool, Any, float, Any, str, str]:
    """Both grids through the product path: ``merge_maps`` with grid-only robot maps."""
    from merging import merge_maps
    from schemas.geometry import compose, invert

    maps = pair.robot_maps()
    cache: dict[Any, Any] = {}
    start = time.perf_counter()
    result = merge_maps(maps, cache=cache, grid_config=grid_config)
    ms = (time.perf_counter() - start) * 1000.0
    robots = {r.robot_id: r for r in result.merged.robots}
    together = robots["a"].component == robots["b"].component
    pose = None
    if together:
        pa, pb = result.poses["a"], result.poses["b"]
        pose = compose(invert((pa.x, pa.y, pa.theta)), (pb.x, pb.y, pb.theta))
    entry = cache.get(("a", "b"))
    grid = entry.grid if entry is not None else None
    match = result.matches[("a", "b")]
    code = match.refusal.value if match.refusal is not None else ""
    return together, pose, ms, grid, match.reason, code


def _peer_available() -> bool:
    try:
        import cv2  # noqa: F401
    except ImportError:
        return False
    return True


def _peer(pair: Any) -> tuple[bool, Any, float]:
    """m-explore's merger re-created: AKAZE, ratio test both ways, RANSAC partial affine.

    Accepted when ``inliers / (8 + 0.3 matches) >= 1.0`` (its default confidence).
    """
    import cv2 as _cv2

    from merging.rigid_fit import fit_rigid_2d
    from schemas.geometry import transform_points

    cv2: Any = _cv2  # OpenCV's stubs vary between releases

    def image(grid: Any) -> Any:
        cells = grid.to_array()
        img = np.full(cells.shape, 127, dtype=np.uint8)
        img[(cells >= 0) & (cells < 35)] = 255
        img[cells > 65] = 0
        return img

    start = time.perf_counter()
    akaze = cv2.AKAZE_create()
    ka, da = akaze.detectAndCompute(image(pair.grid_a), None)
    kb, db = akaze.detectAndCompute(image(pair.grid_b), None)
    if da is None or db is None or len(ka) < 3 or len(kb) < 3:
        return False, None, (time.perf_counter() - start) * 1000.0
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)

    def ratio(d1: Any, d2: Any) -> dict[int, int]:
        out = {}
        for m in matcher.knnMatch(d1, d2, k=2):
            if len(m) == 2 and m[0].distance < 0.8 * m[1].distance:
                out[m[0].queryIdx] = m[0].trainIdx
        return out

    ab, ba = ratio(db, da), ratio(da, db)
    good = [(q, t) for q, t in ab.items() if ba.get(t) == q]
    if len(good) < 3:
        return False, None, (time.perf_counter() - start) * 1000.0
    pts_b = np.asarray([kb[q].pt for q, _ in good], dtype=np.float32)
    pts_a = np.asarray([ka[t].pt for _, t in good], dtype=np.float32)
    matrix, inliers = cv2.estimateAffinePartial2D(pts_b, pts_a, method=cv2.RANSAC)
    ms = (time.perf_counter() - start) * 1000.0
    if matrix is None:
        return False, None, ms
    n_in = int(inliers.sum())
    accepted = n_in / (8 + 0.3 * len(good)) >= 1.0

    def to_map(grid: Any, px: Any) -> Any:
        local = (np.asarray(px, dtype=np.float64) + 0.5) * grid.resolution
        return transform_points((grid.origin.x, grid.origin.y, grid.origin.theta), local)

    probe = np.array([[0.0, 0.0], [200.0, 0.0], [0.0, 200.0], [200.0, 200.0]])
    moved = probe @ matrix[:, :2].T + matrix[:, 2]
    pose = fit_rigid_2d(to_map(pair.grid_b, probe), to_map(pair.grid_a, moved))
    return accepted, pose, ms


def _summary(
    rows: list[_Outcome], disjoint: list[_Outcome], ms_1600: float | None
) -> dict[str, Any]:
    correct = [r for r in rows if r.correct]
    by_overlap = {}
    for lo, hi in OVERLAP_BANDS:
        band = [r for r in rows if r.source == "floorplan" and lo <= r.overlap < hi + 1e-9]
        by_overlap[f"{lo:.2f}-{hi:.2f}"] = {
            "pairs": len(band),
            "success_rate": rate(sum(r.correct for r in band), len(band)),
        }
    by_source = {}
    for source in ("floorplan", "intel"):
        sub = [r for r in rows if r.source == source]
        by_source[source] = {
            "pairs": len(sub),
            "success_rate": rate(sum(r.correct for r in sub), len(sub)),
            "wrong_merges": sum(r.accepted and not r.correct for r in sub),
            "median_translation_error_m": median(r.translation_error for r in sub if r.correct),
            "median_rotation_error_deg": median(r.rotation_error for r in sub if r.correct),
        }
    return {
        "pairs": len(rows),
        "success_rate": rate(len(correct), len(rows)),
        "wrong_merges": sum(r.accepted and not r.correct for r in rows),
        "disjoint_pairs": len(disjoint),
        "false_merges": sum(r.accepted for r in disjoint),
        "median_translation_error_m": median(r.translation_error for r in correct),
        "median_rotation_error_deg": median(r.rotation_error for r in correct),
        "ms_per_pair_median": median(r.ms for r in rows + disjoint),
        "ms_per_pair_1600": None if ms_1600 is None else round(ms_1600, 1),
        "by_source": by_source,
        "success_by_overlap": by_overlap,
    }


def _quantiles(values: list[float]) -> dict[str, float | int | None]:
    finite = sorted(v for v in values if math.isfinite(v))
    if not finite:
        return {"n": 0, "min": None, "median": None, "p95": None, "max": None}
    return {
        "n": len(finite),
        "min": round(finite[0], 2),
        "median": round(statistics.median(finite), 2),
        "p95": round(finite[min(len(finite) - 1, int(0.95 * len(finite)))], 2),
        "max": round(finite[-1], 2),
    }


def _calibration(rows: list[_Outcome], disjoint: list[_Outcome], config: Any) -> dict[str, Any]:
    """Grid evidence on disjoint pairs and on true pairs (at the registration's best pose)."""
    from dataclasses import replace

    from merging.grid_registration import grid_decision

    bar, margin = config.min_evidence, config.min_margin
    no_bar = replace(config, min_evidence=-math.inf)

    def through_other_rules(r: _Outcome) -> bool:
        if r.evidence is None or r.rival is None or r.patches is None or r.free_share is None:
            return False
        refusal, _ = grid_decision(
            r.patches,
            r.free_share,
            r.evidence,
            r.rival,
            no_bar,
            significance=-math.inf if r.significance is None else r.significance,
            uniqueness=-math.inf if r.uniqueness is None else r.uniqueness,
        )
        return refusal is None

    def finite(values: list[float | None]) -> list[float]:
        return [v for v in values if v is not None and math.isfinite(v)]

    true_ev = [r.evidence for r in rows if r.evidence is not None and r.grid_correct]
    wrong_ev = [r.evidence for r in rows if r.evidence is not None and r.grid_correct is False]
    dis_ev = [r.evidence for r in disjoint if r.evidence is not None]
    rivals = [r.rival for r in rows if r.rival is not None and r.grid_correct]
    by_kind: dict[str, list[float]] = {}
    for r in disjoint:
        if r.evidence is not None:
            by_kind.setdefault(r.kind.split(":")[0], []).append(r.evidence)
    through = [r.evidence for r in disjoint if through_other_rules(r) and r.evidence is not None]
    suggested = (max(through) + margin) if through else None
    return {
        "rule": "min_evidence = max over the disjoint pairs that every other rule lets through "
        "+ min_margin (chosen on tuning seeds 11-14; the suggestion below is this run's)",
        "disjoint_through_other_rules": sorted((round(v, 2) for v in through), reverse=True),
        "min_evidence": bar,
        "min_margin": margin,
        "suggested_min_evidence_this_run": None if suggested is None else round(suggested, 2),
        "disjoint_evidence": _quantiles(dis_ev),
        "disjoint_evidence_by_kind": {k: _quantiles(v) for k, v in by_kind.items()},
        "true_pair_evidence_correct_pose": _quantiles(true_ev),
        "true_pair_evidence_wrong_pose": _quantiles(wrong_ev),
        "true_pair_rival_evidence": _quantiles(rivals),
        "true_pair_agree_share": _quantiles(
            [r.agree_share for r in rows if r.grid_correct and r.agree_share is not None]
        ),
        "true_pair_free_share": _quantiles(
            [r.free_share for r in rows if r.grid_correct and r.free_share is not None]
        ),
        "min_significance": config.min_significance,
        "disjoint_significance": _quantiles(finite([r.significance for r in disjoint])),
        "true_pair_significance_correct_pose": _quantiles(
            finite([r.significance for r in rows if r.grid_correct])
        ),
        "disjoint_significance_values": [
            round(v, 2) for v in finite([r.significance for r in disjoint])
        ],
        "disjoint_values": [round(v, 2) for v in dis_ev if math.isfinite(v)],
        "true_values": [round(v, 2) for v in true_ev if math.isfinite(v)],
    }


def _worlds(data: Path, quick: bool, rng: np.random.Generator) -> tuple[dict[str, Any], str]:
    from topomerge.bench.grid_pairs import synthetic_world

    plans = data / "floorplans"
    if plans.is_dir():
        from schemas.floorplan import read_floorplan

        worlds: dict[str, Any] = {}
        for name in FLOORPLANS[:3] if quick else FLOORPLANS:
            path = plans / f"{name}.png"
            if not path.exists():
                continue
            furnished = plans / f"{name}_furnitures.png"
            worlds[name] = (
                read_floorplan(path).to_array().copy(),
                read_floorplan(furnished).to_array().copy() if furnished.exists() else None,
            )
        if worlds:
            return worlds, str(plans)
    return (
        {f"synthetic_{i}": (synthetic_world(rng), None) for i in range(2 if quick else 4)},
        "self-made (../shared/data/floorplans absent)",
    )


def _embed(grid: Any, side: int) -> Any:
    """A grid placed in a ``side``-square mostly-unknown canvas (a large ROS map)."""
    from schemas import OccupancyGrid, Pose2D

    cells = grid.to_array()
    canvas = np.full((side, side), -1, dtype=np.int8)
    h, w = min(side, cells.shape[0]), min(side, cells.shape[1])
    r0, c0 = (side - h) // 3, (side - w) // 2
    canvas[r0 : r0 + h, c0 : c0 + w] = cells[:h, :w]
    origin = Pose2D(x=grid.origin.x - c0 * grid.resolution, y=grid.origin.y - r0 * grid.resolution)
    return OccupancyGrid.from_array(canvas, grid.resolution, origin)


def pairs_1600(pairs: list[Any], count: int) -> list[Any]:
    """The first ``count`` floor-plan cuts, each grid embedded in a 1600 x 1600 canvas.

    The pairs ``ms_per_pair_1600`` is timed on (no truth: only their time is measured).
    """
    from topomerge.bench.grid_pairs import GridPair

    chosen = [p for p in pairs if p.source == "floorplan"][:count]
    return [
        GridPair(
            p.source,
            p.kind,
            _embed(p.grid_a, SIDE_1600),
            _embed(p.grid_b, SIDE_1600),
            None,
            None,
            p.overlap,
        )
        for p in chosen
    ]


def run_benchmark(
    seed: int = 2026,
    pairs_per_map: int = 8,
    quick: bool = False,
    data: Path = DATA,
    disjoint: int = 210,
    intel: int = 30,
    grid_config: Any = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the benchmark and return its JSON-ready result (see the module docstring)."""
    from merging.grid_registration import GridRegistrationConfig
    from merging.grid_registration.evidence import uniqueness
    from topomerge.bench.grid_pairs import GridPair, disjoint_pairs, floorplan_pairs, intel_pairs

    config = grid_config or GridRegistrationConfig()
    rng = np.random.default_rng(seed)
    worlds, world_source = _worlds(data, quick, rng)
    if quick:
        pairs_per_map, disjoint, intel = min(pairs_per_map, 2), min(disjoint, 4), min(intel, 2)
    pairs: list[GridPair] = floorplan_pairs(worlds, pairs_per_map, rng)
    log = data / "logs" / "intel.gfs.log"
    intel_source = str(log) if log.exists() else "absent"
    if log.exists() and intel:
        pairs += intel_pairs(log, intel, rng)
    negatives = disjoint_pairs(worlds, disjoint, rng)
    peer_on = _peer_available()

    rows: list[_Outcome] = []
    neg_rows: list[_Outcome] = []
    peer_rows: list[_Outcome] = []
    peer_neg: list[_Outcome] = []
    everything = [(p, False) for p in pairs] + [(p, True) for p in negatives]
    iterator: Any = everything
    if progress:
        from rich.progress import track

        iterator = track(everything, description="merging grid pairs", transient=True)
    for pair, is_disjoint in iterator:
        together, pose, ms, grid, reason, code = _merge(pair, config)
        outcome = _score(pair, together, pose, ms)
        outcome.reason = reason
        # a pair whose accepted match the joint anchoring dropped has no code of its own
        outcome.refusal = code or ("" if together else "chain_inconsistent")
        if grid is not None:
            outcome.evidence = grid.evidence
            outcome.rival = grid.rival_evidence
            outcome.agree_share = grid.agree_share
            outcome.free_share = grid.free_share
            outcome.patches = grid.patches
            outcome.significance = grid.significance
            outcome.uniqueness = uniqueness(grid.evidence - grid.rival_evidence, grid.tail)
            if not is_disjoint and grid.pose is not None and pair.truth is not None:
                # calibration: was the registration's best pose the true one?
                outcome.grid_correct = within_tolerance(
                    *_error(grid.pose, pair.truth, pair.centre_b)
                )
        (neg_rows if is_disjoint else rows).append(outcome)
        if peer_on:
            accepted, ppose, pms = _peer(pair)
            (peer_neg if is_disjoint else peer_rows).append(_score(pair, accepted, ppose, pms))

    ms_1600, grid_1600, peer_1600 = _time_1600(pairs, config, peer_on, 1 if quick else 3)
    result: dict[str, Any] = {
        "benchmark": "merge-grids",
        "seed": seed,
        "quick": quick,
        "machine": {
            "cpu": _cpu(),
            "cpus": __import__("os").cpu_count(),
            "python": platform.python_version(),
        },
        "data": {"floorplans": world_source, "intel": intel_source},
        "tolerances": {
            "translation_m": TRANSLATION_TOLERANCE_M,
            "rotation_deg": ROTATION_TOLERANCE_DEG,
        },
        **_summary(rows, neg_rows, ms_1600),
        "grid_registration_ms_1600": grid_1600,
        "known_cells_1600": [
            [int(np.sum(g.to_array() >= 0)) for g in (p.grid_a, p.grid_b)]
            for p in pairs_1600(pairs, 1 if quick else 3)
        ],
        "disjoint_by_kind": _by_kind(neg_rows),
        "calibration": _calibration(rows, neg_rows, config),
        "refusals": _refusals(rows),
        "peer": (
            {
                **_summary(peer_rows, peer_neg, peer_1600),
                "method": PEER_METHOD,
            }
            if peer_on
            else {
                "available": False,
                "note": PEER_MISSING,
            }
        ),
    }
    return result


def _by_kind(rows: list[_Outcome]) -> dict[str, dict[str, int]]:
    out: dict[str, dict[str, int]] = {}
    for r in rows:
        k = r.kind.split(":")[0]
        entry = out.setdefault(k, {"pairs": 0, "false_merges": 0})
        entry["pairs"] += 1
        entry["false_merges"] += int(r.accepted)
    return out


def _refusals(rows: list[_Outcome]) -> dict[str, int]:
    """Refused pairs per refusal code (``schemas.RefusalCode``)."""
    out: dict[str, int] = {}
    for r in rows:
        if not r.accepted:
            out[r.refusal] = out.get(r.refusal, 0) + 1
    return dict(sorted(out.items(), key=lambda item: -item[1]))


def _score(pair: Any, accepted: bool, pose: Any, ms: float) -> _Outcome:
    t_err = r_err = None
    correct = False
    if accepted and pose is not None and pair.truth is not None:
        t_err, r_err = _error(pose, pair.truth, pair.centre_b)
        correct = within_tolerance(t_err, r_err)
    return _Outcome(pair.source, pair.kind, pair.overlap, accepted, correct, t_err, r_err, ms)


def _time_1600(
    pairs: list[Any], config: Any, peer_on: bool, count: int
) -> tuple[float | None, float | None, float | None]:
    """Median times of two 1600 x 1600 grids (floor-plan cuts in large unknown canvases).

    Returns the product path (``merge_maps``, which also derives a landmark graph from
    each grid), the grid registration alone (``match_grids``) and the peer, milliseconds.
    """
    from merging.grid_registration import match_grids

    times, grid_times, peer_times = [], [], []
    for big in pairs_1600(pairs, count):
        times.append(_merge(big, config)[2])
        start = time.perf_counter()
        match_grids(big.grid_a, big.grid_b, config)
        grid_times.append((time.perf_counter() - start) * 1000.0)
        if peer_on:
            peer_times.append(_peer(big)[2])

    def med(values: list[float]) -> float | None:
        return round(statistics.median(values), 1) if values else None

    return med(times), med(grid_times), med(peer_times)


def _print_table(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(
        title=f"merge-grids (seed {result['seed']}{', quick' if result['quick'] else ''})"
    )
    for col in (
        "method",
        "source",
        "pairs",
        "success",
        "wrong",
        "disjoint",
        "false",
        "t err m",
        "r err deg",
        "ms/pair",
        "ms 1600",
    ):
        table.add_column(col, justify="left" if col in ("method", "source") else "right")

    def pct(v: Any) -> str:
        return "-" if v is None else f"{100 * v:.1f} %"

    def num(v: Any, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    for method, s in (("grid path", result), ("peer", result["peer"])):
        if "pairs" not in s:
            table.add_row(method, "-", "-", "-", "-", "-", "-", "-", "-", "-", "-")
            continue
        for source, sub in s["by_source"].items():
            table.add_row(
                method,
                source,
                str(sub["pairs"]),
                pct(sub["success_rate"]),
                str(sub["wrong_merges"]),
                "",
                "",
                num(sub["median_translation_error_m"], ".3f"),
                num(sub["median_rotation_error_deg"], ".2f"),
                "",
                "",
            )
        table.add_row(
            method,
            "all",
            str(s["pairs"]),
            pct(s["success_rate"]),
            str(s["wrong_merges"]),
            str(s["disjoint_pairs"]),
            str(s["false_merges"]),
            num(s["median_translation_error_m"], ".3f"),
            num(s["median_rotation_error_deg"], ".2f"),
            num(s["ms_per_pair_median"], ".0f"),
            num(s["ms_per_pair_1600"], ".0f"),
        )
    console = Console(width=max(Console().width, 120))
    console.print(table)
    bands = ", ".join(
        f"{k}: {pct(v['success_rate'])} of {v['pairs']}"
        for k, v in result["success_by_overlap"].items()
    )
    console.print(f"floor-plan success by overlap: {bands}")
    cal = result["calibration"]
    console.print(
        f"grid evidence, disjoint pairs: {cal['disjoint_evidence']}; true pairs: "
        f"{cal['true_pair_evidence_correct_pose']}; bar {cal['min_evidence']} nats"
    )
    if not result["peer"].get("pairs"):
        console.print(result["peer"].get("note", ""), markup=False)


def command(
    json_out: Annotated[Path, typer.Option("--json", help="Write the result here.")],
    seed: Annotated[int, typer.Option(help="Seed of every random choice.")] = 2026,
    pairs_per_map: Annotated[
        int, typer.Option("--pairs-per-map", help="Overlapping cuts per floor plan.")
    ] = 8,
    intel: Annotated[int, typer.Option(help="Pairs of Intel-log windows.")] = 30,
    disjoint: Annotated[
        int, typer.Option(help="Disjoint pairs (at least 200 for the full run).")
    ] = 210,
    quick: Annotated[
        bool, typer.Option("--quick", help="A few pairs of each kind (minutes -> seconds).")
    ] = False,
    data: Annotated[
        Path, typer.Option(help="Folder with floorplans/ and logs/ (self-made grids when absent).")
    ] = DATA,
) -> None:
    """Merge grid-only robots (floor-plan cuts, Intel-log windows, disjoint pairs) and score them.

    Example: [bold]topomerge bench merge-grids --json out/bench_merge_grids.json[/bold]
    """
    result = run_benchmark(
        seed=seed,
        pairs_per_map=pairs_per_map,
        quick=quick,
        data=data,
        disjoint=disjoint,
        intel=intel,
    )
    json_out.parent.mkdir(parents=True, exist_ok=True)
    json_out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    _print_table(result)
    typer.echo(f"wrote {json_out}")
