"""How the landmark evidence is distributed on disjoint pairs, true matches and their rivals.

Usage: .venv/bin/python scripts/landmark_evidence_calibration.py [SEED ...]   (default 1 2)

The pairs are those of ``topomerge bench merge-synthetic`` (150 trials per seed, each an
overlapping and a disjoint pair). Every pair is matched once with every decision rule
switched off (so that all facts are measured) and once with the defaults. Prints the
evidence distributions, the exponential tail of the disjoint pairs' best evidence (a
calibrated log-likelihood ratio would have a scale of at most 1 nat), and what a
margin-only ambiguity rule would decide against the ratio rule. Run it on tuning seeds
only (docs/merging.md, "The decision").
"""

from __future__ import annotations

import sys
from collections import Counter
from dataclasses import replace
from typing import Any

import numpy as np

from merging.config import MergeConfig
from merging.features import map_features
from merging.pairwise import match_pair
from topomerge.bench.merge_synthetic import LAYOUTS, MIN_SHARED, _building
from topomerge.bench.scoring import pose_error, within_tolerance
from topomerge.bench.synthetic_buildings import cut_view, oracle_alignment, true_correspondences

TRIALS = 150


def _rows(seed: int, base: MergeConfig, everything: MergeConfig) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    rows: list[dict[str, Any]] = []
    trial = 0
    while trial < TRIALS:
        layout = LAYOUTS[trial % len(LAYOUTS)]
        compass = bool((trial // len(LAYOUTS)) % 2)
        building = _building(layout, rng)
        ba, bb = (int(x) for x in rng.integers(10, 45, size=2))
        va = cut_view(building, "a", int(rng.integers(building.size)), ba, rng, compass=compass)
        vb = cut_view(building, "b", int(rng.choice(sorted(va.visited))), bb, rng, compass=compass)
        rest = [n for n in range(building.size) if n not in va.visited]
        if len(true_correspondences(va, vb)) < MIN_SHARED or not rest:
            continue
        start = int(rng.choice(rest))
        vd = cut_view(building, "d", start, bb, rng, compass=compass, forbidden=va.visited)
        for other, overlap in ((vb, True), (vd, False)):
            if not overlap and (not vd.robot_map.nodes or true_correspondences(va, vd)):
                continue
            fa, fb = map_features(va.robot_map), map_features(other.robot_map)
            facts, decided = match_pair(fa, fb, everything), match_pair(fa, fb, base)
            correct = False
            oracle = oracle_alignment(va, other) if overlap else None
            if facts.best is not None and oracle is not None:
                correct = within_tolerance(*pose_error(facts.best.pose, oracle))
            if facts.best is None:
                continue
            rows.append(
                {
                    "overlap": overlap,
                    "correct": correct,
                    "best": facts.best.evidence,
                    "anchors": facts.best.anchor_count(base.decision.anchor_kind_weight),
                    "rival": facts.second_evidence,
                    "similarity": facts.self_similarity,
                    "acceptance": facts.acceptance,
                    "refusal": None if decided.refusal is None else decided.refusal.value,
                }
            )
        trial += 1
    return rows


def _decide(r: dict[str, Any], ratio: float, margin: float, bar: float) -> bool:
    """The default rules with another ambiguity rule (spread taken from the real decision)."""
    return not (
        r["anchors"] < 5
        or r["best"] < bar
        or r["refusal"] == "anchors_in_one_corridor"
        or r["rival"] >= ratio * r["best"]
        or r["best"] - r["rival"] < margin
        or (r["acceptance"] is not None and r["acceptance"] < 0.45)
        or r["similarity"] >= 0.5
    )


def main(seeds: list[int]) -> None:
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
    rows = [r for s in seeds for r in _rows(s, base, replace(base, decision=off))]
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

    def score(ratio: float, margin: float, bar: float) -> tuple[int, int, int]:
        chosen = [r for r in rows if _decide(r, ratio, margin, bar)]
        return (
            sum(r["correct"] for r in chosen),
            sum(r["overlap"] and not r["correct"] for r in chosen),
            sum(not r["overlap"] for r in chosen),
        )

    print("(correct, wrong, false) ratio 0.45 + margin 4:", score(0.45, 4.0, 16.0))
    for margin in (8.0, 12.0, 16.0, 20.0, 24.0):
        print(f"(correct, wrong, false) margin {margin:g} only:", score(1e9, margin, 16.0))


if __name__ == "__main__":
    main([int(s) for s in sys.argv[1:]] or [1, 2])
