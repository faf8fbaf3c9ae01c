"""Regenerate the shipped worlds in robots/worlds/*.json from their plans (deterministic).

Usage: .venv/bin/python scripts/build_worlds.py [--check]

``--check`` rebuilds every world and fails if a shipped file differs (no writes).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from robots.world import World
from robots.world_builder import BuildingPlan, RoomSpec, build_world, rooms_along
from robots.world_json import generate_world

__all__ = ["PLANS", "corridor_grid_plan", "hospital_plan", "maze_plan", "office_loop_plan"]

WORLDS_DIR = Path(__file__).resolve().parents[1] / "robots" / "worlds"
PI = math.pi


def _clear(width: float, *centres: float) -> list[tuple[float, float]]:
    """Keep door centres out of the junction squares at these corridor coordinates."""
    reach = 0.5 * width + 0.45 + 0.35  # half a corridor, half a door, a margin
    return [(c - reach, c + reach) for c in centres]


def hospital_plan() -> BuildingPlan:
    """Dedeoglu et al. (1999) §4.1: west and east wings joined by a central block whose corridor
    loops around an elevator core (Fort Sam hospital). Sizes are ours: the paper gives none."""
    w = 2.4  # hospital corridors are wide
    h = w / 2
    nodes = {
        "WE": (-32.0, 0.0), "WM": (-20.0, 0.0), "WN": (-20.0, 8.0), "WJ": (-8.0, 0.0),
        "LNW": (-8.0, 6.0), "NJ": (0.0, 6.0), "LNE": (8.0, 6.0), "EJ": (8.0, 0.0),
        "LSE": (8.0, -6.0), "SJ": (0.0, -6.0), "LSW": (-8.0, -6.0),
        "EM": (20.0, 0.0), "ES": (20.0, -8.0), "EE": (32.0, 0.0),
        "NE": (0.0, 12.0), "SE": (0.0, -11.0),
    }  # fmt: skip
    corridors = [
        ("WE", "WM"), ("WM", "WJ"), ("WM", "WN"),
        ("WJ", "LNW"), ("LNW", "NJ"), ("NJ", "LNE"), ("LNE", "EJ"),
        ("EJ", "LSE"), ("LSE", "SJ"), ("SJ", "LSW"), ("LSW", "WJ"),
        ("EJ", "EM"), ("EM", "EE"), ("EM", "ES"), ("NJ", "NE"), ("SJ", "SE"),
    ]  # fmt: skip
    pattern = (True, True, False)
    rooms: list[RoomSpec] = []
    # west wing, both sides, the north stub WN left free
    west = _clear(w, -32.0, -20.0, -8.0)
    east = _clear(w, 8.0, 20.0, 32.0)
    rooms += rooms_along(
        "wn", h, -33.2, -9.2, 4.5, 4.0, "n", pattern, skip=[(-21.2, -18.8)], keep_clear=west
    )
    rooms += rooms_along("ws", -h, -33.2, -9.2, 4.5, 4.0, "s", (True, False, True), keep_clear=west)
    # east wing, the south stub ES left free
    rooms += rooms_along("en", h, 9.2, 33.2, 4.5, 4.0, "n", (False, True, True), keep_clear=east)
    rooms += rooms_along(
        "es", -h, 9.2, 33.2, 4.5, 4.0, "s", pattern, skip=[(18.8, 21.2)], keep_clear=east
    )
    # the elevator core inside the loop: lifts behind closed doors, two open rooms
    loop = _clear(w, -8.0, 0.0, 8.0)
    rooms += rooms_along(
        "core_n", 4.8, -6.8, 6.8, 3.6, 3.4, "s", (False, False, True, False), keep_clear=loop
    )
    rooms += rooms_along(
        "core_s", -4.8, -6.8, 6.8, 3.6, 3.4, "n", (True, False, False, True), keep_clear=loop
    )
    # rooms flanking the north (entrance) and south stubs
    north = _clear(w, 6.0, 12.0)
    south = _clear(w, -6.0, -11.0)
    rooms += rooms_along("nw", -h, 7.2, 13.2, 4.5, 3.0, "w", (True, False), keep_clear=north)
    rooms += rooms_along("ne", h, 7.2, 13.2, 4.5, 3.0, "e", (False, True), keep_clear=north)
    rooms += rooms_along("sw", -h, -12.2, -7.2, 4.5, 2.5, "w", (True,), keep_clear=south)
    rooms += rooms_along("se", h, -12.2, -7.2, 4.5, 2.5, "e", (False, True), keep_clear=south)
    starts = {
        # Dedeoglu et al. 1999 §4.1: Vespucci began in the west wing; Milka in the east wing heading
        # west
        "west": (-14.0, 0.0, PI),
        "east": (26.0, 0.0, PI),
        "west_end": (-30.0, 0.0, 0.0),
        "west_stub": (-20.0, 6.0, -PI / 2),
        "east_stub": (20.0, -6.0, PI / 2),
        "north": (0.0, 10.5, -PI / 2),
        "south": (0.0, -9.5, PI / 2),
        "loop_north": (-4.0, 6.0, 0.0),
        "loop_south": (4.0, -6.0, PI),
    }
    return BuildingPlan(
        "hospital",
        "Two wings joined by a central block with a corridor loop around an elevator core "
        "(Dedeoglu et al. 1999 §4.1, the Fort Sam hospital two-robot experiment); "
        "2.4 m corridors.",
        w, nodes, corridors, rooms, starts,
    )  # fmt: skip


def office_loop_plan() -> BuildingPlan:
    """Dedeoglu et al. (1999) §3: a rectangular corridor loop with side corridors and rooms (like
    USC's Salvatori Computer Science Center), plus a cross corridor making two loops."""
    w = 2.0
    nodes = {
        "A": (0.0, 0.0), "B": (18.0, 0.0), "C": (40.0, 0.0), "D": (40.0, 12.0),
        "E": (40.0, 24.0), "F": (18.0, 24.0), "G": (0.0, 24.0), "K": (0.0, 12.0),
        "B2": (18.0, -7.0), "D2": (48.0, 12.0), "K2": (-8.0, 12.0),
    }  # fmt: skip
    corridors = [
        ("A", "B"), ("B", "C"), ("C", "D"), ("D", "E"), ("E", "F"), ("F", "G"),
        ("G", "K"), ("K", "A"), ("B", "F"), ("B", "B2"), ("D", "D2"), ("K", "K2"),
    ]  # fmt: skip
    p1 = (True, True, False, True)
    p2 = (True, False, True)
    rooms: list[RoomSpec] = []
    # outside the loop
    along_x = _clear(w, 0.0, 18.0, 40.0)  # corridors running east-west
    along_y = _clear(w, 0.0, 12.0, 24.0)  # corridors running north-south
    rooms += rooms_along(
        "s", -1.0, -1.0, 41.0, 5.0, 4.0, "s", p1, skip=[(17.0, 19.0)], keep_clear=along_x
    )
    rooms += rooms_along("n", 25.0, -1.0, 41.0, 5.0, 4.0, "n", p2, keep_clear=along_x)
    rooms += rooms_along(
        "w", -1.0, -1.0, 25.0, 5.0, 4.0, "w", p2, skip=[(11.0, 13.0)], keep_clear=along_y
    )
    rooms += rooms_along(
        "e", 41.0, -1.0, 25.0, 5.0, 4.0, "e", p1, skip=[(11.0, 13.0)], keep_clear=along_y
    )
    # inside the two loops: a ring of rooms around a solid core in each block
    for tag, x0, x1 in (("l", 1.0, 17.0), ("r", 19.0, 39.0)):
        rooms += rooms_along(f"{tag}s", 1.0, x0, x1, 5.0, 4.0, "n", p2, keep_clear=along_x)
        rooms += rooms_along(f"{tag}n", 23.0, x0, x1, 5.0, 4.0, "s", p1, keep_clear=along_x)
        rooms += rooms_along(f"{tag}w", x0, 6.0, 18.0, 5.0, 4.0, "e", p1, keep_clear=along_y)
        rooms += rooms_along(f"{tag}e", x1, 6.0, 18.0, 5.0, 4.0, "w", p2, keep_clear=along_y)
    starts = {
        "south_west": (6.0, 0.0, 0.0),
        "north_east": (34.0, 24.0, PI),
        "cross": (18.0, 12.0, PI / 2),
        "west_stub": (-6.0, 12.0, 0.0),
        "east": (40.0, 6.0, PI / 2),
        "north": (9.0, 24.0, 0.0),
    }
    return BuildingPlan(
        "office_loop",
        "A 40 x 24 m rectangular corridor loop split by a cross corridor, three side "
        "corridors ending in dead ends, and rooms with open and closed doors "
        "(Dedeoglu et al. 1999 §3).",
        w, nodes, corridors, rooms, starts,
    )  # fmt: skip


def maze_plan(seed: int = 3) -> BuildingPlan:
    """A NIST-arena-like maze (the CRS report §III.B): 10 x 8 cells of 3 m, 1.6 m passages,
    a depth-first perfect maze with a few walls knocked out to make loops."""
    rng = np.random.default_rng(seed)
    cols, rows, cell = 10, 8, 3.0
    visited = np.zeros((rows, cols), dtype=bool)
    passages: set[tuple[tuple[int, int], tuple[int, int]]] = set()
    stack = [(0, 0)]
    visited[0, 0] = True
    while stack:
        r, c = stack[-1]
        options = [
            (r + dr, c + dc)
            for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))
            if 0 <= r + dr < rows and 0 <= c + dc < cols and not visited[r + dr, c + dc]
        ]
        if not options:
            stack.pop()
            continue
        nxt = options[int(rng.integers(len(options)))]
        visited[nxt] = True
        passages.add((min((r, c), nxt), max((r, c), nxt)))
        stack.append(nxt)
    # knock out extra walls for loops (an arena is not a perfect maze)
    extra = 0
    while extra < 8:
        r, c = int(rng.integers(rows)), int(rng.integers(cols))
        dr, dc = ((0, 1), (1, 0))[int(rng.integers(2))]
        if r + dr >= rows or c + dc >= cols:
            continue
        pair = ((r, c), (r + dr, c + dc))
        if pair not in passages:
            passages.add(pair)
            extra += 1

    def name(rc: tuple[int, int]) -> str:
        return f"r{rc[0]}c{rc[1]}"

    nodes = {
        name((r, c)): (cell * c + cell / 2, cell * r + cell / 2)
        for r in range(rows)
        for c in range(cols)
    }
    corridors = [(name(a), name(b)) for a, b in sorted(passages)]

    def heading_from(rc: tuple[int, int]) -> float:
        for a, b in sorted(passages):
            if rc in (a, b):
                other = b if a == rc else a
                return math.atan2(other[0] - rc[0], other[1] - rc[1])
        raise AssertionError("every maze cell has a passage")

    starts = {}
    for label, rc in (
        ("south_west", (0, 0)),
        ("south_east", (0, cols - 1)),
        ("north_west", (rows - 1, 0)),
        ("north_east", (rows - 1, cols - 1)),
        ("centre", (rows // 2, cols // 2)),
    ):
        x, y = nodes[name(rc)]
        starts[label] = (x, y, heading_from(rc))
    return BuildingPlan(
        "maze",
        "A NIST-arena-like maze (the CRS report §III.B): 30 x 24 m, 3 m cells, 1.6 m passages, "
        "loops; many corners, T-junctions and dead ends, no rooms.",
        1.6, nodes, corridors, (), starts,
    )  # fmt: skip


def corridor_grid_plan() -> BuildingPlan:
    """Perceptual aliasing: a 5 x 4 lattice of identical 2 m corridors 12 m apart."""
    xs = [0.0, 12.0, 24.0, 36.0, 48.0]
    ys = [0.0, 12.0, 24.0, 36.0]
    nodes = {f"x{i}y{j}": (x, y) for i, x in enumerate(xs) for j, y in enumerate(ys)}
    corridors = [(f"x{i}y{j}", f"x{i + 1}y{j}") for i in range(len(xs) - 1) for j in range(len(ys))]
    corridors += [
        (f"x{i}y{j}", f"x{i}y{j + 1}") for i in range(len(xs)) for j in range(len(ys) - 1)
    ]
    starts = {
        "south": (6.0, 0.0, 0.0),
        "north": (42.0, 36.0, PI),
        "middle": (24.0, 6.0, PI / 2),
        "west": (0.0, 30.0, -PI / 2),
        "east": (36.0, 18.0, PI / 2),
    }
    return BuildingPlan(
        "corridor_grid",
        "A regular 48 x 36 m grid of identical 2 m corridors 12 m apart: X-junctions "
        "inside, T-junctions on the edges, corners at the ends; the perceptual-aliasing case.",
        2.0, nodes, corridors, (), starts,
    )  # fmt: skip


PLANS = {
    "hospital": hospital_plan,
    "office_loop": office_loop_plan,
    "maze": maze_plan,
    "corridor_grid": corridor_grid_plan,
}


def build_all() -> dict[str, World]:
    """Every shipped world, freshly built."""
    return {key: build_world(make()) for key, make in PLANS.items()}


def main(argv: list[str] | None = None) -> int:
    """Write (or with --check, compare) every shipped world file."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare, do not write")
    args = parser.parse_args(argv)
    stale = []
    for key, world in build_all().items():
        path = WORLDS_DIR / f"{key}.json"
        text = generate_world(world)
        if args.check:
            if not path.is_file() or path.read_text(encoding="utf-8") != text:
                stale.append(key)
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
        print(f"{path}: {world}")
    if stale:
        print(f"out of date: {', '.join(stale)} (run scripts/build_worlds.py)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
