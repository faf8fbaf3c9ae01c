"""Calibrate the grid path's decision and compare two evidence models, on tuning seeds.

Usage: .venv/bin/python scripts/grid_evidence_calibration.py [--json out/grid_calibration.json]

The pairs are those of ``topomerge bench merge-grids``: seeds 11 and 12 give 4 cuts per
floor plan, 10 Intel-log pairs and 60 / 150 disjoint pairs; seeds 13 and 14 give 200
disjoint pairs each (610 disjoint pairs in all). Never run it on the benchmark's default
seed. Each pair is registered once per evidence model (``match_grids`` only, not the
landmark path) with every rule switched off, and the rules
(:func:`merging.grid_registration.grid_decision`) are then applied to the measured facts
under several settings:

- the fixed-rate multinomial H1 (the default) with the shipped rules, with the old
  single free-share veto at 8 %, and with the bar by the documented rule (the largest
  evidence of a disjoint pair that every other rule lets through, plus ``min_margin``);
- the over-dispersed Dirichlet-multinomial H1 (``h1_concentration``; mean and
  concentration estimated here from the true pairs by moments), its free-share veto at
  the model's own 99th percentile of a true pair's free share, with the bar by the same
  rule.

Prints the true pairs merged (correct / wrong) and the disjoint pairs merged for each, and
(correct, wrong, false) over a grid of evidence bars and significance bars (the
significance of the best transform against the pair's own chance peaks), with the share
of disjoint pairs above each significance against the calibrated ``exp(-s)``.
It takes 10-20 minutes on a 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import beta

from merging.grid_registration import (
    GridRefusal,
    GridRegistrationConfig,
    grid_decision,
    match_grids,
)
from merging.grid_registration.evidence import uniqueness
from topomerge.bench.grid_pairs import GridPair, disjoint_pairs, floorplan_pairs, intel_pairs
from topomerge.bench.merge_grids import DATA, _error, _worlds
from topomerge.bench.scoring import within_tolerance

# (seed, cuts per floor plan, Intel pairs, disjoint pairs)
SEEDS = ((11, 4, 10, 60), (12, 4, 10, 150), (13, 0, 0, 200), (14, 0, 0, 200))


def all_rules_off(config: GridRegistrationConfig) -> GridRegistrationConfig:
    """Every rule off but ``min_patches`` (which also shapes the background): all facts measured."""
    return replace(
        config,
        max_free_share=1.0,
        clean_free_share=1.0,
        min_evidence=-math.inf,
        min_significance=-math.inf,
        min_margin=-math.inf,
    )


def tuning_pairs(seed: int, per_map: int, intel: int, disjoint: int) -> list[tuple[GridPair, bool]]:
    """The benchmark's pairs of one tuning seed, each with whether it is disjoint."""
    rng = np.random.default_rng(seed)
    worlds, _ = _worlds(DATA, False, rng)
    true = floorplan_pairs(worlds, per_map, rng) if per_map else []
    log = DATA / "logs" / "intel.gfs.log"
    if intel and log.exists():
        true += intel_pairs(log, intel, rng)
    return [(p, False) for p in true] + [(p, True) for p in disjoint_pairs(worlds, disjoint, rng)]


def _measure(
    pairs: list[tuple[GridPair, bool]], config: GridRegistrationConfig
) -> list[dict[str, Any]]:
    rows = []
    for pair, is_disjoint in pairs:
        m = match_grids(pair.grid_a, pair.grid_b, config)
        correct = False
        if m.pose is not None and pair.truth is not None and pair.centre_b is not None:
            correct = within_tolerance(*_error(m.pose, pair.truth, pair.centre_b))
        rows.append(
            {
                "disjoint": is_disjoint,
                "kind": pair.kind,
                "source": pair.source,
                "measured": m.pose is not None,
                "evidence": m.evidence,
                "rival_evidence": m.rival_evidence,
                "margin": m.evidence - m.rival_evidence,
                "free_share": m.free_share,
                "agree_share": m.agree_share,
                "patches": m.patches,
                "significance": m.significance,
                "uniqueness": uniqueness(m.evidence - m.rival_evidence, m.tail),
                "correct_pose": correct,
            }
        )
    return rows


def _concentration(rows: list[dict[str, Any]]) -> tuple[float, float, float]:
    """Dirichlet mean (agree, free) and concentration of true pairs' outcome shares, by moments.

    ``Var(share) = m (1 - m) / (kappa + 1)`` plus the sampling variance of ``n`` effective
    patches, ``m (1 - m) / n``; kappa from the agreement share (the larger spread).
    """
    true = [r for r in rows if not r["disjoint"] and r["correct_pose"] and r["patches"] > 0]
    agree = np.array([r["agree_share"] for r in true])
    free = np.array([r["free_share"] for r in true])
    n = np.array([r["patches"] for r in true])
    m = float(agree.mean())
    excess = float(agree.var(ddof=1)) - float(np.mean(m * (1 - m) / n))
    kappa = m * (1 - m) / max(excess, 1e-9) - 1.0
    return m, float(free.mean()), kappa


def row_refusal(row: dict[str, Any], config: GridRegistrationConfig) -> GridRefusal | None:
    """What :func:`grid_decision` decides on one measured row's facts (None: accepted)."""
    return grid_decision(
        row["patches"],
        row["free_share"],
        row["evidence"],
        row["rival_evidence"],
        config,
        significance=row["significance"],
        uniqueness=row["uniqueness"],
    )[0]


def _merged(r: dict[str, Any], config: GridRegistrationConfig) -> bool:
    return bool(r["measured"]) and row_refusal(r, config) is None


def _decide(rows: list[dict[str, Any]], config: GridRegistrationConfig) -> dict[str, int]:
    true = [r for r in rows if not r["disjoint"]]
    return {
        "true_pairs": len(true),
        "correct": sum(_merged(r, config) and r["correct_pose"] for r in true),
        "wrong": sum(_merged(r, config) and not r["correct_pose"] for r in true),
        "disjoint_pairs": sum(r["disjoint"] for r in rows),
        "false": sum(_merged(r, config) for r in rows if r["disjoint"]),
    }


def _bar_by_rule(
    rows: list[dict[str, Any]], config: GridRegistrationConfig
) -> tuple[float, list[float]]:
    """Largest evidence of a disjoint pair every other rule lets through, plus min_margin."""
    no_bar = replace(config, min_evidence=-math.inf)
    through = sorted(
        (r["evidence"] for r in rows if r["disjoint"] and _merged(r, no_bar)), reverse=True
    )
    return (through[0] if through else 0.0) + config.min_margin, through[:5]


def _report(
    name: str, rows: list[dict[str, Any]], settings: dict[str, GridRegistrationConfig]
) -> dict[str, Any]:
    print(f"\n{name}")
    out: dict[str, Any] = {}
    for label, config in settings.items():
        bar, through = _bar_by_rule(rows, config)
        at_bar = replace(config, min_evidence=bar)
        out[label] = {
            "shipped_bar": _decide(rows, config),
            "bar_by_rule": round(bar, 1),
            "top_disjoint_evidence_through_other_rules": [round(v, 1) for v in through],
            "at_bar_by_rule": _decide(rows, at_bar),
        }
        print(f"  {label}: bar {config.min_evidence:.0f} -> {out[label]['shipped_bar']}")
        print(f"    bar by the rule {bar:.1f} (disjoint through the other rules: {through})")
        print(f"    at that bar -> {out[label]['at_bar_by_rule']}")
    return out


def _significance_sweep(
    rows: list[dict[str, Any]], config: GridRegistrationConfig
) -> list[dict[str, Any]]:
    """(correct, wrong, false) for the bar and the relief a significant transform gets.

    The bar is ``min_evidence``; a transform at least ``min_significance`` above its
    chance peaks needs only ``min_evidence_significant`` (:func:`grid_decision`, rule 3).
    ``min_significance = inf`` is the bar alone (the rule before the significance).
    """
    out = []
    print("\nbar / evidence when significant x significance -> (correct, wrong, false)")
    for bar, relief in ((20.0, 10.0), (20.0, 0.0), (20.0, 15.0), (15.0, 10.0)):
        line = []
        for sig in (math.inf, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0):
            d = _decide(
                rows,
                replace(
                    config, min_evidence=bar, min_evidence_significant=relief, min_significance=sig
                ),
            )
            out.append(
                {
                    "min_evidence": bar,
                    "min_evidence_significant": relief,
                    "min_significance": None if math.isinf(sig) else sig,
                    **d,
                }
            )
            line.append(f"S>={sig:g}: {d['correct']}/{d['wrong']}/{d['false']}")
        print(f"  bar {bar:g}, {relief:g} when significant: " + "  ".join(line))
    dis = np.array([r["significance"] for r in rows if r["disjoint"] and r["measured"]])
    dis = dis[np.isfinite(dis)]
    if dis.size:
        for s in (2.0, 3.0, 4.0, 5.0):
            print(
                f"  disjoint share with significance > {s:g}: {np.mean(dis > s):.4f} "
                f"of {dis.size} (calibrated: at most {math.exp(-s):.4f})"
            )
    return out


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument(
        "--multinomial-only",
        action="store_true",
        help="skip the second pass with the Dirichlet-multinomial model (half the time)",
    )
    args = parser.parse_args(argv)
    base = GridRegistrationConfig()
    everything = [pair for seed in SEEDS for pair in tuning_pairs(*seed)]
    print(f"{len(everything)} pairs from seeds {[s[0] for s in SEEDS]}", file=sys.stderr)
    fixed = _measure(everything, all_rules_off(base))
    q1, e1, kappa = _concentration(fixed)
    # the veto at the model's own 99th percentile of a true pair's free share (Beta marginal)
    veto = float(beta.ppf(0.99, kappa * e1, kappa * (1.0 - e1)))
    print(
        f"true pairs at the right pose: agree {q1:.3f}, free {e1:.3f}, kappa {kappa:.1f}, "
        f"free-share veto {veto:.3f}"
    )
    out: dict[str, Any] = {
        "seeds": [s[0] for s in SEEDS],
        "h1_mean_agree": q1,
        "h1_mean_free": e1,
        "h1_concentration": kappa,
        "h1_free_share_veto": veto,
        "multinomial": _report(
            "fixed-rate multinomial H1 (default)",
            fixed,
            {
                "shipped rules": base,
                "bar 20, no significance rule (before)": replace(
                    base, min_evidence=20.0, min_significance=math.inf
                ),
                "one free-share veto at 8 %, bar 20, no significance rule": replace(
                    base,
                    max_free_share=0.08,
                    clean_free_share=0.08,
                    min_evidence=20.0,
                    min_significance=math.inf,
                ),
            },
        ),
        "significance_sweep": _significance_sweep(fixed, base),
        "rows": fixed,
    }
    if not args.multinomial_only:
        over = _measure(
            everything,
            all_rules_off(replace(base, h1_concentration=kappa, p_agree_true=q1, p_free_true=e1)),
        )
        out["dirichlet_multinomial"] = _report(
            "Dirichlet-multinomial H1",
            over,
            {
                f"veto at its 99th percentile ({veto:.0%})": replace(
                    base,
                    h1_concentration=kappa,
                    max_free_share=veto,
                    clean_free_share=veto,
                ),
            },
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
