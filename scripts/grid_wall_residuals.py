"""How closely walls coincide at the grid path's best pose: true pairs against disjoint ones.

Usage: .venv/bin/python scripts/grid_wall_residuals.py [--json out/grid_wall_residuals.json]

A measurement of an evidence source the grid path does not use (docs/merging.md, "Fine
wall residuals, measured and left off"). The evidence counts wall cells that land within
the 0.2 m wall tolerance of the other map's walls; it does not ask how close they land.
The correlative matcher's likelihood (Olson 2009, "Real-time correlative scan matching")
scores that distance too. This script registers the pairs of the tuning seeds 11-14 of
``topomerge bench merge-grids`` (those of ``scripts/grid_evidence_calibration.py``, every
rule off), and at each best pose samples the fine level's distance field (bilinear; the
fine level is 0.05 m for these grids) at the other map's fine-level wall cells that land
in its known area, both directions, keeping those within the wall tolerance (0.2 m on
the fine level, not the coarse level's ``near`` test of the evidence). It prints, per
group of pairs, the 10th / 50th / 90th percentiles over pairs of the median residual and
of the share within 5 cm, and how well that share separates the true floor-plan cuts the
shipped rules refuse as weak or too little overlap (:func:`grid_decision` on the measured
facts) from the disjoint pairs with at least 10 nats (the ones that matter): the
area under the ROC curve and the counts above a few thresholds.

Never run it on the benchmark's default seed. It takes about 6 minutes on a 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

sys.path.insert(0, str(Path(__file__).resolve().parent))

from grid_evidence_calibration import SEEDS, all_rules_off, row_refusal, tuning_pairs

from merging.grid_registration import (
    GridRefusal,
    GridRegistrationConfig,
    match_prepared,
)
from merging.grid_registration.evidence import uniqueness
from merging.grid_registration.levels import GridLevel, PreparedGrid, prepare_grid
from merging.grid_registration.translation import inside_known, level_pose
from schemas.geometry import Pose, invert, transform_points
from topomerge.bench.merge_grids import _error
from topomerge.bench.scoring import within_tolerance

THRESHOLDS = (0.55, 0.6, 0.65, 0.7, 0.75)


def _distances(src: GridLevel, dst: GridLevel, transform: Pose) -> NDArray[np.float64]:
    """Distances (m) to ``dst``'s nearest wall at ``src``'s moved walls in its known cells.

    ``transform`` takes ``src``'s level frame into ``dst``'s; the result has one entry
    per wall point of ``src`` that lands in a known cell of ``dst``.
    """
    if src.walls.shape[0] == 0:
        return np.zeros(0)
    moved = transform_points(transform, src.walls)
    at = moved[inside_known(dst, moved)] / dst.resolution
    coords = np.vstack([at[:, 1], at[:, 0]])
    return np.asarray(ndimage.map_coordinates(dst.distance, coords, order=1, mode="nearest"))


def residuals(
    a: PreparedGrid, b: PreparedGrid, pose: Pose, tolerance: float
) -> NDArray[np.float64]:
    """Fine-level residuals of both maps' walls within ``tolerance`` of the other's.

    Parameters
    ----------
    a, b : PreparedGrid
    pose : (x, y, theta)
        B's map frame in A's (metres, radians).
    tolerance : float
        Metres; walls farther from the other map's walls are not agreeing and are dropped.

    Returns
    -------
    ndarray of shape (n,)
        Distances to the other map's nearest wall, metres (B's walls in A, then A's in B).
    """
    local = level_pose(a.fine, b.fine, pose)
    d = np.concatenate(
        [_distances(b.fine, a.fine, local), _distances(a.fine, b.fine, invert(local))]
    )
    return d[d <= tolerance]


def _measure(config: GridRegistrationConfig) -> list[dict[str, Any]]:
    """Register every tuning pair (rules off) and measure the residuals at its best pose."""
    rows = []
    everything = [pair for seed in SEEDS for pair in tuning_pairs(*seed)]
    for k, (pair, is_disjoint) in enumerate(everything):
        if k % 100 == 0:
            print(f"{k} of {len(everything)} pairs", file=sys.stderr, flush=True)
        pa, pb = prepare_grid(pair.grid_a, config), prepare_grid(pair.grid_b, config)
        if pa is None or pb is None:
            continue
        m = match_prepared(pa, pb, config)
        if m.pose is None:
            continue
        near = residuals(pa, pb, m.pose, config.wall_tolerance)
        if near.size == 0:
            continue
        correct = False
        if pair.truth is not None and pair.centre_b is not None:
            correct = within_tolerance(*_error(m.pose, pair.truth, pair.centre_b))
        rows.append(
            {
                "disjoint": is_disjoint,
                "kind": pair.kind,
                "source": pair.source,
                "correct_pose": correct,
                "evidence": m.evidence,
                "rival_evidence": m.rival_evidence,
                "free_share": m.free_share,
                "patches": m.patches,
                "significance": m.significance,
                "uniqueness": uniqueness(m.evidence - m.rival_evidence, m.tail),
                "median_residual_m": float(np.median(near)),
                "share_within_5cm": float(np.mean(near <= 0.05)),
            }
        )
    return rows


def _percentiles(values: list[float]) -> str:
    p10, p50, p90 = np.percentile(values, [10, 50, 90])
    return f"{p10:.3f} / {p50:.3f} / {p90:.3f}"


def _report(rows: list[dict[str, Any]], config: GridRegistrationConfig) -> dict[str, Any]:
    """Print the groups' percentiles and the separation; return them for the JSON."""
    true = [r for r in rows if not r["disjoint"] and r["correct_pose"]]
    disjoint = [r for r in rows if r["disjoint"]]
    groups = {
        "true floor-plan cuts, right pose": [r for r in true if r["source"] == "floorplan"],
        "true Intel-log windows, right pose": [r for r in true if r["source"] == "intel"],
        "disjoint, all": disjoint,
        "disjoint, evidence >= 10 nats": [r for r in disjoint if r["evidence"] >= 10.0],
    }
    out: dict[str, Any] = {"groups": {}}
    for name, group in groups.items():
        if not group:
            continue
        med = [r["median_residual_m"] for r in group]
        share = [r["share_within_5cm"] for r in group]
        print(
            f"{name} ({len(group)}): median residual {_percentiles(med)} m, "
            f"share within 5 cm {_percentiles(share)} (p10 / p50 / p90)"
        )
        out["groups"][name] = {"pairs": len(group), "median_residual_m": med, "within_5cm": share}
    refused = [
        r
        for r in groups["true floor-plan cuts, right pose"]
        if row_refusal(r, config) in (GridRefusal.WEAK, GridRefusal.NO_OVERLAP)
    ]
    strong = groups["disjoint, evidence >= 10 nats"]
    if refused and strong:
        x = np.array([r["share_within_5cm"] for r in refused])[:, None]
        y = np.array([r["share_within_5cm"] for r in strong])[None, :]
        auc = float(np.mean((x > y) + 0.5 * (x == y)))
        print(
            f"refused true floor-plan cuts ({len(refused)}) against disjoint >= 10 nats "
            f"({len(strong)}): AUC of the share within 5 cm {auc:.3f}"
        )
        out["auc_refused_true_vs_strong_disjoint"] = auc
        out["above_threshold"] = {}
        for t in THRESHOLDS:
            kept = int(np.sum(x >= t))
            false = int(np.sum(y >= t))
            print(
                f"  share >= {t:.2f}: {kept} of {len(refused)} true, "
                f"{false} of {len(strong)} disjoint"
            )
            out["above_threshold"][str(t)] = {"true": kept, "disjoint": false}
    return out


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    base = GridRegistrationConfig()
    rows = _measure(all_rules_off(base))
    out = _report(rows, base)
    out["rows"] = rows
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
