"""Local rigid fits against one rigid transform per pair, on maps bent by drift.

Usage: .venv/bin/python scripts/bend_tolerance_calibration.py [SEED ...] [--drift X ...]
       [--length L ...]   (defaults: seeds 1 2, drift 1 3, lengths 5 10 20)

The pairs are those of ``topomerge bench merge-synthetic`` (150 trials per seed, each an
overlapping and a disjoint pair), cut with the benchmark's noise model but with its
heading drift (and, up to twice, its link-length error) multiplied by ``--drift``. For
each drift it prints:

- the residuals of the true correspondences under the rigid least-squares fit of all of
  them (by distance from their centroid) and under the local fits of
  ``merging.local_fit`` with each length, each match left out of its own fit (by
  distance to its nearest other match): whether a map is locally more rigid than
  globally;
- every pair matched with ``bend_length`` 0 (one rigid transform, the default) and with
  each length: correct merges, wrong merges, false merges on the disjoint pairs, anchor
  recall (true anchors of the best transform over the shared landmarks, for pairs whose
  best transform is right), and the median time per pair.

Run it on tuning seeds only (docs/merging.md, "Maps that bend").
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from dataclasses import replace

import numpy as np

from merging.config import MergeConfig
from merging.features import map_features
from merging.local_fit import local_rigid_transforms
from merging.pairwise import match_pair
from merging.rigid_fit import fit_rigid_2d
from schemas.geometry import transform_points
from topomerge.bench.merge_synthetic import synthetic_pairs
from topomerge.bench.scoring import pose_error, within_tolerance
from topomerge.bench.synthetic_buildings import (
    NoiseModel,
    RobotView,
    oracle_alignment,
    true_correspondences,
)

TRIALS = 150


def _xy(view: RobotView) -> np.ndarray:
    return np.array([[n.x, n.y] for n in view.robot_map.nodes])


def _residual_table(pairs: list[tuple[RobotView, RobotView, bool]], lengths: list[float]) -> None:
    rows: dict[str, list[tuple[float, float]]] = defaultdict(list)
    for va, vb, overlap in pairs:
        corr = true_correspondences(va, vb) if overlap else []
        if len(corr) < 6:
            continue
        a = _xy(va)[[i for i, _ in corr]]
        b = _xy(vb)[[j for _, j in corr]]
        r = np.linalg.norm(transform_points(fit_rigid_2d(b, a), b) - a, axis=1)
        rows["rigid"] += list(zip(np.linalg.norm(b - b.mean(axis=0), axis=1), r, strict=True))
        for length in lengths:
            own = np.arange(len(b))
            local = local_rigid_transforms(b, b, a, np.ones(len(b)), length, 0.02, own)
            d2 = np.sum((b[:, None] - b[None]) ** 2, axis=2)
            np.fill_diagonal(d2, np.inf)
            rl = np.linalg.norm(local.apply(b) - a, axis=1)
            rows[f"L={length:g}"] += list(zip(np.sqrt(d2.min(axis=1)), rl, strict=True))
    print("  residuals of true correspondences, m (median / 90th pct; rigid by distance from")
    print("  the centroid, local fits by distance to the nearest other match):")
    for name, values in rows.items():
        v = np.array(values)
        parts = [f"all {np.median(v[:, 1]):.2f}/{np.percentile(v[:, 1], 90):.2f}"]
        for lo, hi in ((0, 5), (5, 10), (10, 20), (20, 40)):
            m = (v[:, 0] >= lo) & (v[:, 0] < hi)
            if m.sum() > 5:
                r = v[m, 1]
                parts.append(f"{lo}-{hi} m {np.median(r):.2f}/{np.percentile(r, 90):.2f}")
        print(f"    {name:8s} " + "  ".join(parts))


def _decisions(pairs: list[tuple[RobotView, RobotView, bool]], lengths: list[float]) -> None:
    base = MergeConfig()
    configs = {
        f"L={length:g}" if length else "rigid": replace(
            base, verification=replace(base.verification, bend_length=length)
        )
        for length in [0.0, *lengths]
    }
    print("  decisions (correct / wrong of overlapping, false of disjoint, anchor recall):")
    for name, config in configs.items():
        correct = wrong = false = overlapping = disjoint = 0
        recall: list[float] = []
        ms: list[float] = []
        for va, vo, overlap in pairs:
            fa, fb = map_features(va.robot_map), map_features(vo.robot_map)
            t0 = time.perf_counter()
            m = match_pair(fa, fb, config)
            ms.append(1000.0 * (time.perf_counter() - t0))
            if not overlap:
                disjoint += 1
                false += m.accepted
                continue
            overlapping += 1
            oracle = oracle_alignment(va, vo)
            best = m.best
            if best is None or oracle is None:
                continue
            right = within_tolerance(*pose_error(best.pose, oracle))
            true = sum(
                1
                for i, j in zip(best.a.tolist(), best.b.tolist(), strict=True)
                if va.truth[i] is not None and va.truth[i] == vo.truth[j]
            )
            if right:
                recall.append(true / len(true_correspondences(va, vo)))
            ok = m.accepted and right and true > best.count / 2
            correct += ok
            wrong += m.accepted and not ok
        print(
            f"    {name:8s} correct {correct}/{overlapping}, wrong {wrong}, false "
            f"{false}/{disjoint}; recall at the right pose mean {np.mean(recall):.3f}, "
            f"p10 {np.percentile(recall, 10):.3f} ({len(recall)} pairs); "
            f"{np.median(ms):.1f} ms per pair"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("seeds", nargs="*", type=int, default=[1, 2])
    parser.add_argument("--drift", nargs="*", type=float, default=[1.0, 3.0])
    parser.add_argument("--length", nargs="*", type=float, default=[5.0, 10.0, 20.0])
    args = parser.parse_args()
    default = NoiseModel()
    for drift in args.drift:
        noise = replace(
            default,
            heading_drift=default.heading_drift * drift,
            length_error=default.length_error * min(drift, 2.0),
        )
        pairs = [
            (va, vo, overlap)
            for seed in args.seeds
            for _, _, va, vo, overlap in synthetic_pairs(seed, TRIALS, noise)
        ]
        print(f"heading drift x{drift:g} ({len(pairs)} pairs, seeds {args.seeds}):")
        _residual_table(pairs, args.length)
        _decisions(pairs, args.length)


if __name__ == "__main__":
    main()
