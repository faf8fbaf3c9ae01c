"""Two simulated robots explore the hospital and post their maps to a running service.

The client side of `topomerge demo`, written out with plain httpx: POST each robot's
map, GET the robots' status, GET the merged map. Start a service first, then:

    topomerge serve --port 8000 --db /tmp/maps.db
    python scripts/demo_two_robots.py --server http://127.0.0.1:8000
"""

from __future__ import annotations

import argparse
import time

import httpx

from robots.mapper import RobotMapper
from robots.simulation import SimulatedRobot


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--server", default="http://127.0.0.1:8000")
    parser.add_argument("--space", default=f"script-{int(time.time())}")
    parser.add_argument("--minutes", type=float, default=8.0, help="simulated minutes")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()

    # one robot in each wing (Dedeoglu et al. 1999 §4.1); neither is told where the other is
    robots = {
        name: (SimulatedRobot("hospital", start=name, rng=args.seed + i), RobotMapper(name))
        for i, name in enumerate(("west", "east"))
    }
    with httpx.Client(base_url=f"{args.server}/v1/spaces/{args.space}", timeout=30.0) as api:
        seq = 0
        for step in range(1, round(args.minutes * 600) + 1):  # 10 steps per simulated second
            for sim, mapper in robots.values():
                mapper.process(sim.step())
            if step % 100 or not all(m.topo.nodes for _, m in robots.values()):
                continue  # every 10 simulated seconds, once both have a landmark:
            for name, (sim, mapper) in robots.items():  # POST a full snapshot of each map
                snapshot = mapper.snapshot(seq=seq, stamp=sim.t)
                answer = api.post(
                    f"/robots/{name}/maps",
                    content=snapshot.model_dump_json(),
                    headers={"Content-Type": "application/json"},
                )
                answer.raise_for_status()  # 202: stored; the merge follows in the background
            print(
                f"t = {step / 10:4.0f} s  posted seq {seq}, merged version >= "
                f"{answer.json()['merged_version']} will include it"
            )
            seq += 1

        for _ in range(300):  # GET the robots until the last snapshots are merged
            robots_now = api.get("/robots").json()["data"]
            if all(r["merged_seq"] == seq - 1 for r in robots_now):
                break
            time.sleep(0.1)
        for r in robots_now:
            where = f"frame pose in 'merged' {r['pose']}" if r["pose"] else "not placed"
            print(f"{r['robot_id']}: anchored={r['anchored']}, {where}\n    {r['reason']}")
        merged = api.get("/map").json()  # GET the merged map
        anchors = sum(node["anchor"] for node in merged["nodes"])
        print(
            f"merged version {merged['version']}: {len(merged['nodes'])} nodes, "
            f"{len(merged['links'])} links, {anchors} anchoring landmarks"
        )
        print(f"picture: {args.server}/v1/spaces/{args.space}/map/overlay.png")


if __name__ == "__main__":
    main()
