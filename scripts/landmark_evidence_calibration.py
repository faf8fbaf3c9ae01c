"""How the landmark evidence is distributed on disjoint pairs, true matches and their rivals.

Usage: .venv/bin/python scripts/landmark_evidence_calibration.py [SEED ...] [--hypotheses N]
(default seeds 1 2, N = 24)

The pairs are those of ``topomerge bench merge-synthetic`` (150 trials per seed, each an
overlapping and a disjoint pair). Every pair is matched once with every decision rule
switched off (so that all facts are measured) and once with the defaults; its search is
also run with ``N`` hypotheses verified instead of the shipped 6, to sample the pair's
own wrong transforms. Prints the evidence distributions, the exponential tail of the
disjoint pairs' best evidence (a calibrated log-likelihood ratio would have a scale of at
most 1 nat), and what other ambiguity rules would decide against the ratio rule: a margin
in raw nats, a margin and a significance against the pair's own rivals (the grid path's
peaks-over-threshold tail, ``merging.grid_registration.evidence``), and a margin on
evidence divided by a design effect ``1 + rho (n - 1)`` (n matched landmarks). Run it on
tuning seeds only (docs/merging.md, "The decision").
"""

from __future__ import annotations

import argparse
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from merging.config import MergeConfig
from merging.features import map_features
from merging.grid_registration.config import GridRegistrationConfig
from merging.grid_registration.evidence import peak_tail, significance
from merging.pairwise import match_pair, verified_alignments
from topomerge.bench.merge_synthetic import synthetic_pairs
from topomerge.bench.scoring import pose_error, within_tolerance
from topomerge.bench.synthetic_buildings import oracle_alignment

TRIALS = 150


def _rows(
    seed: int, base: MergeConfig, everything: MergeConfig, wide: MergeConfig
) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for _, _, va, other, overlap in synthetic_pairs(seed, TRIALS):
        fa, fb = map_features(va.robot_map), map_features(other.robot_map)
        facts, decided = match_pair(fa, fb, everything), match_pair(fa, fb, base)
        correct = False
        oracle = oracle_alignment(va, other) if overlap else None
        if facts.best is not None and oracle is not None:
            correct = within_tolerance(*pose_error(facts.best.pose, oracle))
        if facts.best is None:
            continue
        # The same search with more hypotheses verified: the pair's own wrong transforms.
        rivals = verified_alignments(fa, fb, wide)[1:]
        strongest = max(rivals, key=lambda r: r.evidence, default=None)
        rival = facts.second_evidence
        rival_count = facts.best.count  # the period-shifted rival matches like the best
        if strongest is not None and strongest.evidence > rival:
            rival, rival_count = strongest.evidence, strongest.count
        rows.append(
            {
                "overlap": overlap,
                "correct": correct,
                "best": facts.best.evidence,
                "count": facts.best.count,
                "anchors": facts.best.anchor_count(base.decision.anchor_kind_weight),
                "rival": rival,
                "rival_count": rival_count,
                "rivals": [r.evidence for r in rivals],
                "similarity": facts.self_similarity,
                "acceptance": facts.acceptance,
                "refusal": None if decided.refusal is None else decided.refusal.value,
            }
        )
    return rows


Ambiguity = Callable[[dict[str, Any]], bool]


_SHIPPED = MergeConfig().decision  # the rules as the product applies them


def _passes_others(r: dict[str, Any]) -> bool:
    """The shipped rules but the ambiguity rule (spread taken from the real decision)."""
    return not (
        r["anchors"] < _SHIPPED.min_anchors
        or r["best"] < _SHIPPED.min_evidence
        or r["refusal"] == "anchors_in_one_corridor"
        or (r["acceptance"] is not None and r["acceptance"] < _SHIPPED.min_acceptance)
        or r["similarity"] >= _SHIPPED.self_similarity_ratio
    )


def _ratio(ratio: float, margin: float) -> Ambiguity:
    return lambda r: r["rival"] < ratio * r["best"] and r["best"] - r["rival"] >= margin


_SHIPPED_AMBIGUITY = _ratio(_SHIPPED.ambiguity_ratio, _SHIPPED.min_margin)


def _tail_rule(margin: float, min_significance: float) -> Ambiguity:
    """A margin in units of the pair's own rivals' tail scale, and the best's significance
    against that tail; the ratio rule when fewer than 10 rivals were verified."""
    config = GridRegistrationConfig()

    def unambiguous(r: dict[str, Any]) -> bool:
        tail = peak_tail(r["rivals"], config)
        if tail is None:
            return bool(_SHIPPED_AMBIGUITY(r))
        lead = (r["best"] - r["rival"]) / tail.scale
        return lead >= margin and significance(r["best"], tail) >= min_significance

    return unambiguous


def _design_effect_rule(rho: float, margin: float) -> Ambiguity:
    """A margin on evidence over ``1 + rho (n - 1)``: n matched landmarks whose terms
    are equally correlated (the variance inflation of a sum of correlated terms)."""

    def calibrated(evidence: float, n: int) -> float:
        return evidence / (1.0 + rho * (max(n, 1) - 1))

    return lambda r: (
        calibrated(r["best"], r["count"]) - calibrated(r["rival"], r["rival_count"]) >= margin
    )


def main(seeds: list[int], hypotheses: int) -> None:
    base = MergeConfig()
    off = replace(
        base.decision,
        min_anchors=0,
        min_evidence=-1e9,
        min_anchor_spread=0.0,
        ambiguity_ratio=1e9,
        min_margin=-1e9,
        min_acceptance=-1.0,
        self_similarity_ratio=2.0,
    )
    wide = replace(base, verification=replace(base.verification, hypotheses_verified=hypotheses))
    rows = [r for s in seeds for r in _rows(s, base, replace(base, decision=off), wide)]
    disjoint = np.array([r["best"] for r in rows if not r["overlap"]])
    correct = [r for r in rows if r["correct"]]
    pct = (50, 95, 99, 100)
    print(
        f"pairs: {len(rows)}; disjoint best evidence p50/95/99/max:", np.percentile(disjoint, pct)
    )
    print("true matches, best:", np.percentile([r["best"] for r in correct], pct))
    print("true matches, rival:", np.percentile([r["rival"] for r in correct], pct))
    for u in (0.0, 10.0):
        tail = disjoint[disjoint > u] - u
        print(f"disjoint tail above {u:g} nats: scale {tail.mean():.1f} nats (calibrated: <= 1)")
    print("refusals by the defaults:", Counter(r["refusal"] for r in rows))
    config = GridRegistrationConfig()
    scales = [
        (r["correct"], t.scale)
        for r in rows
        if _passes_others(r) and (t := peak_tail(r["rivals"], config)) is not None
    ]
    print(
        f"rival tail scale (>= {config.tail_min_count} rivals), true / other matches:",
        np.percentile([s for c, s in scales if c], (10, 50, 90)),
        np.percentile([s for c, s in scales if not c], (10, 50, 90)),
    )

    def score(unambiguous: Ambiguity) -> tuple[int, int, int]:
        chosen = [r for r in rows if _passes_others(r) and unambiguous(r)]
        return (
            sum(r["correct"] for r in chosen),
            sum(r["overlap"] and not r["correct"] for r in chosen),
            sum(not r["overlap"] for r in chosen),
        )

    print("(correct, wrong, false) of the pairs passing every other rule:")
    print(
        f"  ratio {_SHIPPED.ambiguity_ratio:g} + margin {_SHIPPED.min_margin:g} (shipped):",
        score(_SHIPPED_AMBIGUITY),
    )
    for margin in (8.0, 12.0, 16.0, 20.0, 24.0):
        print(f"  margin {margin:g} nats only:", score(_ratio(math.inf, margin)))
    for margin in (1.0, 2.0, 3.0, 4.0, 6.0):
        print(f"  margin {margin:g} rival-tail scales:", score(_tail_rule(margin, -math.inf)))
    for s_min in (2.0, 3.0, 4.0, 6.0):
        print(f"  significance {s_min:g} against the rivals:", score(_tail_rule(0.0, s_min)))
    for rho in (0.05, 0.1, 0.2, 0.3, 0.5):
        print(
            f"  design effect rho {rho:g}, margin 2 / 3 / 4 / 6:",
            [score(_design_effect_rule(rho, m)) for m in (2.0, 3.0, 4.0, 6.0)],
        )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("seeds", type=int, nargs="*", default=[1, 2])
    parser.add_argument("--hypotheses", type=int, default=24)
    args = parser.parse_args()
    main(args.seeds, args.hypotheses)
