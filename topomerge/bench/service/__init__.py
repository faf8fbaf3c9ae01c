"""``topomerge bench service``: the HTTP service under a fleet's load, on a real server.

N simulated robots post full map snapshots (about 60 landmarks and a 400 x 400 grid
each) at 1 Hz to a real ``topomerge serve`` process on loopback (SQLite by default),
while readers poll the merged map. Phases, with the robots posting throughout:

0. warm-up (not measured): every robot posts once and the run waits (up to 15 min) for
   the first merged version that includes them all: a cold merge, every pair searched
   and every pair of grids registered. Its time is reported as ``warmup_seconds``.
1. measured (``seconds``): readers poll at ``reader_hz`` each. POST and GET latency,
   and freshness: from a POST's answer to the first GET that serves a merged version
   including it (the run then keeps reading, up to 15 s, until the last one is served).
2. throughput (``saturation_seconds``): the readers poll back to back; ``get_rps``.
3. ceiling: a bare FastAPI endpoint (its own uvicorn process, no robots) serving the
   same merged-map bytes to the same readers, back to back (``baseline_rps``) and paced
   (``baseline_get_p50_ms``/``p99``: what this client measures at best on this machine).

The maps come from a generated building (:mod:`topomerge.bench.synthetic_buildings`),
each robot exploring a connected part of it from its own start pose; nothing here
imports the robots package.

Modules: ``fleet`` (the posted maps), ``processes`` (server processes), ``load`` (robots
and readers), ``prometheus`` (figures from /metrics), ``measure`` (one run), ``cli``
(the command).
"""

from topomerge.bench.service.cli import command
from topomerge.bench.service.fleet import generate_fleet
from topomerge.bench.service.measure import BenchResult, run_benchmark
from topomerge.bench.service.processes import baseline_app

__all__ = [
    "BenchResult",
    "baseline_app",
    "command",
    "generate_fleet",
    "run_benchmark",
]
