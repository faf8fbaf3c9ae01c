"""What the tail of chance peaks costs the grid search, on the 1600 x 1600 benchmark pairs.

Usage: .venv/bin/python scripts/time_peak_tail.py [--seed 11] [--turns 5]

In one process, ``match_prepared`` runs on the first three floor-plan cuts of a
``bench merge-grids --pairs-per-map 6`` run of the seed (``merge_grids.pairs_1600``: each
grid embedded in a 1600 x 1600 canvas; prepared once) with the
default configuration (10 peaks per rotation counted for the tail) and with 3 peaks per
rotation (the search's own candidates, what it counted before the tail), alternated turn
by turn. Prints both medians and their ratio; run it on a tuning seed.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace

import numpy as np

from merging.grid_registration import GridRegistrationConfig, match_prepared, prepare_grid
from topomerge.bench.grid_pairs import floorplan_pairs
from topomerge.bench.merge_grids import DATA, _worlds, pairs_1600


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--turns", type=int, default=5)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    worlds, _ = _worlds(DATA, False, rng)
    with_tail = GridRegistrationConfig()
    search_only = replace(with_tail, tail_peaks_per_rotation=with_tail.peaks_per_rotation)
    prepared = []
    for pair in pairs_1600(floorplan_pairs(worlds, 6, rng), 3):
        a = prepare_grid(pair.grid_a, with_tail)
        b = prepare_grid(pair.grid_b, with_tail)
        if a is not None and b is not None:
            prepared.append((a, b))
    times: dict[str, list[float]] = {"search only": [], "with the tail": []}
    for _ in range(args.turns):
        for name, config in (("search only", search_only), ("with the tail", with_tail)):
            for a, b in prepared:
                start = time.perf_counter()
                match_prepared(a, b, config)
                times[name].append((time.perf_counter() - start) * 1000.0)
    for name, values in times.items():
        print(f"{name}: median {statistics.median(values):.1f} ms of {len(values)}")
    ratio = statistics.median(times["with the tail"]) / statistics.median(times["search only"])
    print(f"ratio {ratio:.3f}")


if __name__ == "__main__":
    main()
