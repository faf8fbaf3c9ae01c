"""bench fleet's small-space parts alone, for comparing two versions of the code.

Runs ``topomerge.bench.fleet.run_fleet`` with the big space cut to two robots and one
post, so only ``spaces_50x10``, the contention ratios and the fault run are measured;
prints them as one JSON line. Run it with each version's interpreter in turn (each
version in its own worktree and venv), alternating, since the machine's load drifts::

    /path/to/old/.venv/bin/python scripts/ab_fleet_small_spaces.py \\
        postgresql+psycopg://postgres@127.0.0.1:5432/test
"""

from __future__ import annotations

import json
import sys

from topomerge.bench.fleet import run_fleet


def main(argv: list[str]) -> int:
    """Run the parts against the PostgreSQL URL ``argv[1]``; print their figures."""
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    out = run_fleet(argv[1], big_robots=2, big_posts=1)
    print(json.dumps({k: v for k, v in out.items() if k != "robots_100"}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
