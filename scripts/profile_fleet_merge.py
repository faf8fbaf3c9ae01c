"""Profile a merge after one post in a big space: where the time goes, step by step.

The fleet is ``bench fleet``'s big space (topomerge.bench.service.fleet.generate_fleet,
12 landmarks and a 120-cell grid per robot, rng 1). The cold merge fills a MatchCache
(pickled under /tmp so that the next run skips it); then robots post their next
snapshot one at a time and each merge after one post is timed step by step (wrappers
around the pipeline's functions) and, with ``--cprofile``, profiled.

Usage::

    python scripts/profile_fleet_merge.py --robots 100 --posts 5 [--full] [--cprofile]

``--full`` merges without the incremental state (every step for the whole fleet), the
way merges ran before it.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pickle
import pstats
import statistics
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from step_timer import STEPS, timed  # scripts/step_timer.py

import merging.anchoring as anchoring_module
import merging.merge as merge_module
from merging import merge_maps
from schemas import RobotMap
from topomerge.bench.service.fleet import generate_fleet, with_seq


def _instrument() -> None:
    timed(merge_module, "_pairwise", "pair matching")
    timed(merge_module, "anchor_robots", "anchoring (total)")
    timed(anchoring_module, "_anchor_group", "  groups solved")
    timed(anchoring_module, "_chain", "  spanning tree + chaining")
    timed(anchoring_module, "_refine", "  joint refinement")
    timed(anchoring_module, "_confirm_chained", "  chained-pose confirmation")
    timed(anchoring_module, "edge_residuals", "  edge residuals")
    timed(merge_module, "fuse_graphs", "graph fusion")
    timed(merge_module, "fuse_grids", "grid overlay")
    timed(merge_module, "fuse_grids_with_layers", "grid overlay")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=100)
    parser.add_argument("--posts", type=int, default=5)
    parser.add_argument("--full", action="store_true", help="no incremental state")
    parser.add_argument("--cprofile", action="store_true")
    parser.add_argument(
        "--change",
        choices=("counters", "landmarks", "grid"),
        default="counters",
        help="what a post changes: bench fleet's next snapshot (counters and path), "
        "that with every landmark moved by up to 3 cm, or that with the grid shifted too",
    )
    args = parser.parse_args()

    templates = generate_fleet(args.robots, nodes=12, grid_side=120, variants=3, rng=1)

    def robot_map(r: int, variant: int, seq: int) -> RobotMap:
        return RobotMap.model_validate_json(with_seq(templates[r][variant], seq))

    rng = np.random.default_rng(5)

    def changed(robot_map: RobotMap) -> RobotMap:
        if args.change == "counters":
            return robot_map
        nodes = [
            n.model_copy(update={"x": n.x + rng.uniform(-0.03, 0.03), "y": n.y})
            for n in robot_map.nodes
        ]
        update: dict[str, Any] = {"nodes": nodes}
        if args.change == "grid" and robot_map.grid is not None:
            origin = robot_map.grid.origin
            shifted = origin.model_copy(update={"x": origin.x + 0.01})
            update["grid"] = robot_map.grid.model_copy(update={"origin": shifted})
        return robot_map.model_copy(update=update)

    maps = {m.robot_id: m for m in (robot_map(r, 0, 1) for r in range(args.robots))}
    warm = Path(f"/tmp/topomerge_profile_cache_{args.robots}.pickle")
    cache: dict[Any, Any]
    cold = not warm.exists()
    cache = {} if cold else pickle.loads(warm.read_bytes())
    t0 = time.perf_counter()
    result = merge_maps(list(maps.values()), cache=cache)
    print(
        f"{args.robots} robots; first merge ({'cold' if cold else 'warm'} cache): "
        f"{time.perf_counter() - t0:.2f} s, {len(cache)} pairs, "
        f"{len(result.merged.components)} components, "
        f"{len(result.merged.components[0].robot_ids)} robots in component 0"
    )
    warm.write_bytes(pickle.dumps(cache, protocol=pickle.HIGHEST_PROTOCOL))
    state = getattr(result, "state", None)

    _instrument()
    totals: list[float] = []
    per_merge: dict[str, list[float]] = {}
    calls: dict[str, list[int]] = defaultdict(list)
    profile = cProfile.Profile() if args.cprofile else None
    ids = sorted(maps)
    for k in range(args.posts):
        r = (7 * k + 3) % args.robots
        maps[ids[r]] = changed(robot_map(r, 1 + k % 2, 2 + k))
        kwargs: dict[str, Any] = {}
        if state is not None and not args.full:
            kwargs["state"] = state  # the engine's incremental state, where it has one
        STEPS.clear()
        t0 = time.perf_counter()
        if profile is not None:
            profile.enable()
        result = merge_maps(list(maps.values()), previous=result.merged, cache=cache, **kwargs)
        t1 = time.perf_counter()
        merged_json = result.merged.model_dump_json().encode()
        grid_json = result.grid.model_dump_json().encode() if result.grid else b""
        t2 = time.perf_counter()
        if profile is not None:
            profile.disable()
        state = getattr(result, "state", None)
        STEPS["serialisation (merged + grid JSON)"].append(t2 - t1)
        for label in {*per_merge, *STEPS}:
            values = STEPS.get(label, [])
            if label not in per_merge:
                per_merge[label] = [0.0] * k  # a step the earlier merges did not run
            per_merge[label].append(sum(values))
            calls[label].append(len(values))
        totals.append(t1 - t0)
        print(
            f"post {k}: robot {ids[r]}: merge {1000 * (t1 - t0):.0f} ms, "
            f"JSON {1000 * (t2 - t1):.0f} ms ({len(merged_json) + len(grid_json)} bytes)"
        )
    print(
        f"\n{args.robots} robots, {args.posts} merges after one post "
        f"({'full' if args.full or state is None else 'incremental'}, change: {args.change}):"
    )
    print(
        f"  merge median {1000 * statistics.median(totals):.0f} ms, max {1000 * max(totals):.0f} ms"
    )
    for label, values in per_merge.items():
        print(
            f"  {label:38s} median {1000 * statistics.median(values):8.1f} ms, "
            f"max {1000 * max(values):8.1f} ms per merge; calls {calls[label]}"
        )
    if profile is not None:
        out = io.StringIO()
        pstats.Stats(profile, stream=out).sort_stats("cumulative").print_stats(40)
        print(out.getvalue())


if __name__ == "__main__":
    main()
