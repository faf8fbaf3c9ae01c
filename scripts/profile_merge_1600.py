"""Profile ``merge_maps`` on the 1600 x 1600 grid-only pairs of ``bench merge-grids``.

The pairs are the ones ``topomerge.bench.merge_grids._time_1600`` times: the first
floor-plan cuts of a full run with the given seed, each embedded in a 1600 x 1600
mostly-unknown canvas. Each pair is merged ``--repeat`` times; the step times come from
perf_counter wrappers around the pipeline's functions, and ``--cprofile`` adds a
cProfile of one merge. ``--dump`` writes what the merge decided (poses, components,
reasons, the grid registration's result, a digest of the overlay grid) so that two
versions of the code can be compared.

``--time-1600 ROUNDS`` only calls ``_time_1600`` itself (the benchmark's
``ms_per_pair_1600`` and ``grid_registration_ms_1600``, medians of ``--count`` pairs).

Usage::

    python scripts/profile_merge_1600.py --seed 11 [--count 3] [--repeat 3] \
        [--cprofile] [--dump out.json]
    python scripts/profile_merge_1600.py --seed 11 --time-1600 3
"""

from __future__ import annotations

import argparse
import cProfile
import hashlib
import io
import json
import pstats
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np
from step_timer import STEPS, timed  # scripts/step_timer.py

import merging
import merging.merge as merge_module
from merging import merge_maps
from merging.grid_registration import GridRegistrationConfig, match_grids
from topomerge.bench.grid_pairs import GridPair, floorplan_pairs
from topomerge.bench.merge_grids import DATA, _time_1600, _worlds, pairs_1600


def _instrument() -> None:
    timed(merge_module, "with_derived_topology", "derive topology")
    timed(merge_module, "map_features", "map features")
    timed(merge_module, "prepare_grid", "prepare grid")
    timed(merge_module, "match_prepared", "match prepared")
    timed(merge_module, "match_pair", "match pair (landmarks)")
    timed(merge_module, "combine_match", "combine match")
    timed(merge_module, "anchor_robots", "anchor")
    timed(merge_module, "fuse_grids_with_layers", "grid overlay")
    timed(merge_module, "_fuse_by_group", "fuse graphs")


def _cuts(seed: int) -> list[GridPair]:
    """The floor-plan pairs of a full ``bench merge-grids`` run of this seed."""
    rng = np.random.default_rng(seed)
    worlds, _ = _worlds(DATA, False, rng)
    return floorplan_pairs(worlds, 8, rng)


def _pairs(seed: int, count: int) -> list[GridPair]:
    return pairs_1600(_cuts(seed), count)


def _describe(result: Any, cache: dict[Any, Any]) -> dict[str, Any]:
    grid = result.grid
    out: dict[str, Any] = {
        "poses": {r: [p.x, p.y, p.theta] for r, p in sorted(result.poses.items())},
        "robots": [r.model_dump(mode="json") for r in result.merged.robots],
        "components": [c.model_dump(mode="json") for c in result.merged.components],
        "nodes": len(result.merged.nodes),
        "links": len(result.merged.links),
        "node_digest": hashlib.sha256(
            json.dumps([n.model_dump(mode="json") for n in result.merged.nodes]).encode()
        ).hexdigest(),
        "link_digest": hashlib.sha256(
            json.dumps([n.model_dump(mode="json") for n in result.merged.links]).encode()
        ).hexdigest(),
        "reasons": {f"{a}-{b}": m.reason for (a, b), m in result.matches.items()},
        "grid": None
        if grid is None
        else {
            "width": grid.width,
            "height": grid.height,
            "resolution": grid.resolution,
            "origin": [grid.origin.x, grid.origin.y, grid.origin.theta],
            "digest": hashlib.sha256(grid.data.encode()).hexdigest(),
        },
    }
    entry = cache.get(("a", "b"))
    if entry is not None and entry.grid is not None:
        g = entry.grid
        out["grid_match"] = {
            k: (list(v) if isinstance(v, tuple) else v)
            for k, v in vars(g).items()
            if isinstance(v, (int, float, str, bool, tuple, type(None)))
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--count", type=int, default=3)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--cprofile", action="store_true")
    parser.add_argument("--dump", type=Path)
    parser.add_argument("--lines", type=int, default=40)
    parser.add_argument("--profile-pair", type=int, default=0)
    parser.add_argument(
        "--time-1600",
        type=int,
        default=0,
        metavar="ROUNDS",
        help="only call the benchmark's own _time_1600 this many times and print its figures",
    )
    args = parser.parse_args()
    if args.time_1600:
        cuts = _cuts(args.seed)
        for _ in range(args.time_1600):
            merge_ms, grid_ms, _peer = _time_1600(cuts, GridRegistrationConfig(), False, args.count)
            print(f"ms_per_pair_1600 {merge_ms} ms, match_grids {grid_ms} ms")
        return
    print(f"merging from {Path(merging.__file__).parent}")
    pairs = _pairs(args.seed, args.count)
    _instrument()
    config = GridRegistrationConfig()
    times: list[float] = []
    grid_times: list[float] = []
    dumps = []
    for i, pair in enumerate(pairs):
        for _ in range(args.repeat):
            cache: dict[Any, Any] = {}
            maps = pair.robot_maps()
            t0 = time.perf_counter()
            result = merge_maps(maps, cache=cache, grid_config=config)
            times.append((time.perf_counter() - t0) * 1000.0)
            t0 = time.perf_counter()
            match_grids(pair.grid_a, pair.grid_b, config)
            grid_times.append((time.perf_counter() - t0) * 1000.0)
        dumps.append(_describe(result, cache))
        print(f"pair {i} ({pair.kind}, overlap {pair.overlap:.2f}): {times[-1]:.0f} ms")
    print(
        f"merge_maps median {statistics.median(times):.1f} ms over {len(times)} "
        f"(min {min(times):.1f})"
    )
    print(f"match_grids median {statistics.median(grid_times):.1f} ms (min {min(grid_times):.1f})")
    for label, values in STEPS.items():
        print(f"  {label:28s} {1000 * sum(values) / len(times):8.1f} ms per merge")
    if args.cprofile:
        maps = pairs[args.profile_pair].robot_maps()
        profiler = cProfile.Profile()
        profiler.enable()
        merge_maps(maps, cache={}, grid_config=config)
        profiler.disable()
        stream = io.StringIO()
        pstats.Stats(profiler, stream=stream).sort_stats("cumulative").print_stats(args.lines)
        print(stream.getvalue())
        stream = io.StringIO()
        pstats.Stats(profiler, stream=stream).sort_stats("tottime").print_stats(args.lines)
        print(stream.getvalue())
    if args.dump:
        args.dump.write_text(json.dumps(dumps, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
