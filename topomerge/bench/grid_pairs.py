"""Grid pairs with ground truth for ``bench merge-grids``: cuts, log windows, disjoint pairs."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from merging.rigid_fit import fit_rigid_2d
from schemas import OccupancyGrid, RobotMap
from schemas.geometry import Pose, compose, invert, rotation_matrix, transform_points

__all__ = [
    "GridPair",
    "disjoint_pairs",
    "floorplan_pairs",
    "intel_pairs",
    "seen_world",
    "synthetic_world",
]

RES = 0.05  # metres per cell of every generated grid (the floor plans' resolution)


@dataclass
class GridPair:
    """Two grids and, for overlapping pairs, the true pose of B's frame in A's.

    ``truth`` is the rigid transform that best maps B's map onto A's over their overlap
    (with bent views it differs from the views' nominal poses); ``centre_b`` is the
    centre of the overlap in B's frame, where errors are measured.
    """

    source: str
    kind: str
    grid_a: OccupancyGrid
    grid_b: OccupancyGrid
    truth: Pose | None
    centre_b: tuple[float, float] | None
    overlap: float

    def robot_maps(self) -> list[RobotMap]:
        """The two grids as grid-only robot maps "a" and "b", as a ROS robot would post them."""
        return [
            RobotMap(
                robot_id=robot_id,
                seq=1,
                heading_reference="odometry",
                grid=grid,
                topology_source="grid",
            )
            for robot_id, grid in (("a", self.grid_a), ("b", self.grid_b))
        ]


def seen_world(cells: NDArray[np.int8], reach: int = 2) -> NDArray[np.int8]:
    """A floor plan as a sensor sees it: free space, the wall faces next to it, unknown beyond."""
    free = cells == 0
    walls = (cells > 50) & ndimage.binary_dilation(free, iterations=reach)
    out = np.full(cells.shape, -1, dtype=np.int8)
    out[free] = 0
    out[walls] = 100
    return out


def synthetic_world(
    rng: np.random.Generator, size: tuple[float, float] = (32.0, 22.0)
) -> NDArray[np.int8]:
    """An irregular office floor as a floor plan (0 free, 100 wall; rows are y).

    Rooms come from random binary space partitioning (splits at random places, so no two
    rooms are alike), each wall gets a door, and a few pillars break what symmetry is
    left. Used when ``../shared/data`` is absent (tests, fresh clones).
    """
    w, h = (round(v / RES) for v in size)
    margin = 40
    cells = np.full((h + 2 * margin, w + 2 * margin), 100, dtype=np.int8)
    cells[margin : margin + h, margin : margin + w] = 0

    def split(r0: int, r1: int, c0: int, c1: int, depth: int) -> None:
        tall, wide = r1 - r0, c1 - c0
        if depth > 5 or max(tall, wide) < 140:
            return
        if wide >= tall:
            c = int(rng.integers(c0 + wide // 4, c1 - wide // 4))
            cells[r0:r1, c : c + 3] = 100
            d = int(rng.integers(r0 + 5, max(r0 + 6, r1 - 25)))
            cells[d : d + 18, c : c + 3] = 0
            split(r0, r1, c0, c, depth + 1)
            split(r0, r1, c + 3, c1, depth + 1)
        else:
            r = int(rng.integers(r0 + tall // 4, r1 - tall // 4))
            cells[r : r + 3, c0:c1] = 100
            d = int(rng.integers(c0 + 5, max(c0 + 6, c1 - 25)))
            cells[r : r + 3, d : d + 18] = 0
            split(r0, r, c0, c1, depth + 1)
            split(r + 3, r1, c0, c1, depth + 1)

    split(margin, margin + h, margin, margin + w, 0)
    for _ in range(12):
        r = int(rng.integers(margin + 10, margin + h - 20))
        c = int(rng.integers(margin + 10, margin + w - 20))
        size_r, size_c = int(rng.integers(4, 12)), int(rng.integers(4, 12))
        cells[r : r + size_r, c : c + size_c] = 100
    return cells


def _smooth_noise(
    shape: tuple[int, int], rng: np.random.Generator, scale: float
) -> NDArray[np.float64]:
    noise = ndimage.gaussian_filter(rng.standard_normal(shape), scale)
    return np.asarray(noise / max(float(noise.std()), 1e-9), dtype=np.float64)


def _bend(
    points: NDArray[np.float64], centre: NDArray[np.float64], rate: float
) -> NDArray[np.float64]:
    """Curl a map about ``centre``: its heading drifts by ``rate`` radians per metre along x.

    Each point turns about the centre by ``rate * (x - cx) / 2``, so a straight wall
    through the centre becomes an arc whose heading changes by ``rate`` per metre (its
    lateral offset at distance x is ``rate x^2 / 2``), as odometry drift bends a map.
    """
    d = points - centre
    ang = 0.5 * rate * d[:, 0]
    c, s = np.cos(ang), np.sin(ang)
    return np.column_stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]]) + centre


@dataclass
class _View:
    grid: OccupancyGrid
    frame: Pose  # pose of the view's map frame in the world (before bending)
    centre: NDArray[np.float64]  # bend centre in the map frame
    rate: float


def _render_view(
    world: NDArray[np.int8],
    rect: tuple[int, int, int, int],
    rng: np.random.Generator,
    *,
    bend_deg_per_m: float,
    missed: float = 0.15,
    speckle: float = 0.003,
) -> _View:
    """Cut a rectangle of a seen world into its own frame: any rotation, bent, noisy."""
    r0, r1, c0, c1 = rect
    h, w = r1 - r0, c1 - c0
    known = np.zeros(world.shape, dtype=bool)
    known[r0:r1, c0:c1] = True
    # unknown borders: the explored area ends raggedly, up to ~1.5 m inside the cut
    inner = ndimage.distance_transform_edt(known[r0:r1, c0:c1], sampling=RES)
    ragged = inner > 0.75 * (1.0 + _smooth_noise((h, w), rng, 12.0)).clip(0.0, 2.0)
    part = np.full(world.shape, -1, dtype=np.int8)
    block = world[r0:r1, c0:c1].copy()
    block[~ragged] = -1
    part[r0:r1, c0:c1] = block
    theta = float(rng.uniform(-math.pi, math.pi))
    side = math.ceil(math.hypot(h, w)) + 4
    size = side * RES
    centre_world = np.array([(c0 + w / 2) * RES, (r0 + h / 2) * RES])
    corner = centre_world - rotation_matrix(theta) @ np.array([size / 2, size / 2])
    frame: Pose = (float(corner[0]), float(corner[1]), theta)
    rate = math.radians(bend_deg_per_m) * float(rng.choice([-1.0, 1.0]))
    centre = np.array([size / 2, size / 2])
    jj, ii = np.meshgrid(np.arange(side), np.arange(side))
    local = np.column_stack([(jj.ravel() + 0.5) * RES, (ii.ravel() + 0.5) * RES])
    world_pts = transform_points(frame, _bend(local, centre, rate))
    col = np.floor(world_pts[:, 0] / RES).astype(np.int64)
    row = np.floor(world_pts[:, 1] / RES).astype(np.int64)
    inside = (row >= 0) & (row < world.shape[0]) & (col >= 0) & (col < world.shape[1])
    values = np.full(local.shape[0], -1, dtype=np.int8)
    values[inside] = part[row[inside], col[inside]]
    cells = values.reshape(side, side)
    walls = cells == 100
    cells[walls & (rng.random(cells.shape) < missed)] = -1
    cells[(cells == 0) & (rng.random(cells.shape) < speckle)] = 100
    return _View(OccupancyGrid.from_array(cells, RES), frame, centre, rate)


def _unbend_to_map(view: _View, world_pts: NDArray[np.float64]) -> NDArray[np.float64]:
    """Map-frame coordinates of world points in a bent view (first-order inverse of the bend)."""
    p = transform_points(invert(view.frame), world_pts)
    return _bend(p, view.centre, -view.rate)


def _truth(
    a: _View,
    b: _View,
    world_known: NDArray[np.bool_],
    rect_a: tuple[int, int, int, int],
    rect_b: tuple[int, int, int, int],
) -> tuple[Pose, tuple[float, float]] | None:
    """Best rigid fit of B's map onto A's over the shared cut, and its centre in B."""
    r0, r1 = max(rect_a[0], rect_b[0]), min(rect_a[1], rect_b[1])
    c0, c1 = max(rect_a[2], rect_b[2]), min(rect_a[3], rect_b[3])
    if r1 <= r0 or c1 <= c0:
        return None
    rows, cols = np.nonzero(world_known[r0:r1, c0:c1])
    if rows.size < 10:
        return None
    step = max(1, rows.size // 2000)
    pts = np.column_stack([(cols[::step] + c0 + 0.5) * RES, (rows[::step] + r0 + 0.5) * RES])
    in_a = _unbend_to_map(a, pts)
    in_b = _unbend_to_map(b, pts)
    pose = fit_rigid_2d(in_b, in_a)
    centre = in_b.mean(axis=0)
    return pose, (float(centre[0]), float(centre[1]))


def _overlap(
    known: NDArray[np.bool_], ra: tuple[int, int, int, int], rb: tuple[int, int, int, int]
) -> float:
    def area(r0: int, r1: int, c0: int, c1: int) -> int:
        return int(known[r0:r1, c0:c1].sum()) if r1 > r0 and c1 > c0 else 0

    shared = area(max(ra[0], rb[0]), min(ra[1], rb[1]), max(ra[2], rb[2]), min(ra[3], rb[3]))
    smaller = min(area(*ra), area(*rb))
    return shared / smaller if smaller else 0.0


def _random_rect(
    shape: tuple[int, int],
    rng: np.random.Generator,
    share: tuple[float, float],
    limits: tuple[int, int, int, int] | None = None,
) -> tuple[int, int, int, int]:
    lr0, lr1, lc0, lc1 = limits if limits is not None else (0, shape[0], 0, shape[1])
    hh, ww = lr1 - lr0, lc1 - lc0
    h = int(hh * rng.uniform(*share))
    w = int(ww * rng.uniform(*share))
    r0 = lr0 + int(rng.integers(0, max(1, hh - h)))
    c0 = lc0 + int(rng.integers(0, max(1, ww - w)))
    return (r0, r0 + h, c0, c0 + w)


def _bbox(known: NDArray[np.bool_]) -> tuple[int, int, int, int]:
    rows = np.flatnonzero(known.any(axis=1))
    cols = np.flatnonzero(known.any(axis=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def floorplan_pairs(
    worlds: dict[str, tuple[NDArray[np.int8], NDArray[np.int8] | None]],
    pairs_per_map: int,
    rng: np.random.Generator,
) -> list[GridPair]:
    """Two partial views of each floor plan, overlapping 15-80 % of the smaller one.

    ``worlds`` maps a name to the plan's cells (0 free, 100 wall, -1 unknown; rows are y)
    and its ``_furnitures`` variant (or None). Each view is cut, bent by 0.1-0.3 degrees
    per metre, given ragged unknown borders, missed walls and speckle, and turned into its
    own frame by a random rotation; when the plan has a furnished variant each view is
    cut from it with probability one half (clutter seen by one robot only, or both).
    """
    out: list[GridPair] = []
    for name, (plan, furnished) in worlds.items():
        seen = seen_world(plan)
        seen_f = seen_world(furnished) if furnished is not None else None
        known = seen >= 0
        box = _bbox(known)
        made = 0
        tries = 0
        while made < pairs_per_map and tries < 400 * pairs_per_map:
            tries += 1
            target = float(rng.uniform(0.15, 0.8))
            ra = _random_rect(seen.shape, rng, (0.4, 0.75), box)
            rb = _random_rect(seen.shape, rng, (0.4, 0.75), box)
            ov = _overlap(known, ra, rb)
            if abs(ov - target) > 0.05 or not 0.15 <= ov <= 0.8:
                continue
            bend = float(rng.uniform(0.1, 0.3))
            wa = seen_f if seen_f is not None and rng.random() < 0.5 else seen
            wb = seen_f if seen_f is not None and rng.random() < 0.5 else seen
            va = _render_view(wa, ra, rng, bend_deg_per_m=bend)
            vb = _render_view(wb, rb, rng, bend_deg_per_m=bend)
            truth = _truth(va, vb, known, ra, rb)
            if truth is None:
                continue
            out.append(GridPair("floorplan", name, va.grid, vb.grid, truth[0], truth[1], ov))
            made += 1
    return out


def disjoint_pairs(
    worlds: dict[str, tuple[NDArray[np.int8], NDArray[np.int8] | None]],
    count: int,
    rng: np.random.Generator,
) -> list[GridPair]:
    """Pairs that share no area: different buildings, halves split by a wall band, mirrors.

    - ``different_buildings``: a cut of one plan and a cut of another;
    - ``split_halves``: the plan split at a random column, a 2 m band removed, one cut on
      each side (the same building's style, walls and corridor widths);
    - ``mirrored``: a cut of the left half and the mirror image of a cut of the right
      half (a mirror-symmetric wing: the same style of walls, no rigid motion between
      them). A point-symmetric wing (the right half turned by 180 degrees) is a rigid
      copy, so it is the ``split_halves`` case.
    """
    names = list(worlds)
    kinds = ["different_buildings", "split_halves", "mirrored"]
    out: list[GridPair] = []
    seen = {n: seen_world(worlds[n][0]) for n in names}
    for i in range(count):
        kind = kinds[i % len(kinds)] if len(names) > 1 else kinds[1 + i % 2]
        name = names[int(rng.integers(len(names)))]
        plan = seen[name]
        box = _bbox(plan >= 0)
        bend = float(rng.uniform(0.1, 0.3))
        if kind == "different_buildings":
            other = names[(names.index(name) + 1 + int(rng.integers(len(names) - 1))) % len(names)]
            ra = _random_rect(plan.shape, rng, (0.4, 0.75), box)
            ob = _bbox(seen[other] >= 0)
            rb = _random_rect(seen[other].shape, rng, (0.4, 0.75), ob)
            va = _render_view(plan, ra, rng, bend_deg_per_m=bend)
            vb = _render_view(seen[other], rb, rng, bend_deg_per_m=bend)
            label = f"{name}|{other}"
        elif kind == "split_halves":
            split = int(
                rng.integers(box[2] + (box[3] - box[2]) // 3, box[3] - (box[3] - box[2]) // 3)
            )
            band = int(1.0 / RES)
            left = (box[0], box[1], box[2], split - band)
            right = (box[0], box[1], split + band, box[3])
            ra = _random_rect(plan.shape, rng, (0.6, 1.0), left)
            rb = _random_rect(plan.shape, rng, (0.6, 1.0), right)
            va = _render_view(plan, ra, rng, bend_deg_per_m=bend)
            vb = _render_view(plan, rb, rng, bend_deg_per_m=bend)
            label = name
        else:
            # B is a mirror image of a part of the building that A does not see: a wing
            # mirrored about a stairwell (the same walls, no rigid motion between them)
            split = (box[2] + box[3]) // 2
            band = int(1.0 / RES)
            ra = _random_rect(plan.shape, rng, (0.6, 1.0), (box[0], box[1], box[2], split - band))
            source = _random_rect(
                plan.shape, rng, (0.6, 1.0), (box[0], box[1], split + band, box[3])
            )
            w = plan.shape[1]
            rb = (source[0], source[1], w - source[3], w - source[2])
            va = _render_view(plan, ra, rng, bend_deg_per_m=bend)
            vb = _render_view(np.ascontiguousarray(plan[:, ::-1]), rb, rng, bend_deg_per_m=bend)
            label = name
        out.append(GridPair("disjoint", f"{kind}:{label}", va.grid, vb.grid, None, None, 0.0))
    return out


def _window_grid(
    scans: list[Any], origin: Pose, turn: float, max_range: float = 12.0
) -> tuple[OccupancyGrid, Pose]:
    """A log-odds grid of laser scans in the frame of ``origin`` turned by ``turn``.

    Returns the grid (its origin pose set so the map frame is the turned window frame)
    and the pose of that map frame in the log's (corrected) frame.
    """
    frame = compose(origin, (0.0, 0.0, -turn))  # map frame = window frame turned by turn
    to_map = invert(frame)
    hits: list[NDArray[np.float64]] = []
    misses: list[NDArray[np.float64]] = []
    beams = scans[0].ranges.shape[0]
    angles = -math.pi / 2 + math.pi * np.arange(beams) / beams
    for s in scans:
        pose = compose(to_map, (s.x, s.y, s.theta))
        r = s.ranges
        ok = r < max_range
        a = angles + pose[2]
        ends = np.column_stack([pose[0] + r * np.cos(a), pose[1] + r * np.sin(a)])
        hits.append(ends[ok])
        reach = np.minimum(r, max_range)
        steps = np.arange(0.0, max_range, RES)
        for k in range(0, beams, 2):
            t = steps[steps < reach[k] - 2 * RES]
            misses.append(
                np.column_stack([pose[0] + t * math.cos(a[k]), pose[1] + t * math.sin(a[k])])
            )
    hit = np.concatenate(hits)
    miss = np.concatenate(misses)
    lo = np.floor(np.minimum(hit.min(axis=0), miss.min(axis=0)) / RES) - 2
    hi = np.ceil(np.maximum(hit.max(axis=0), miss.max(axis=0)) / RES) + 2
    shape = (int(hi[1] - lo[1]), int(hi[0] - lo[0]))

    def count(points: NDArray[np.float64]) -> NDArray[np.float64]:
        idx = (np.floor(points / RES) - lo).astype(np.int64)
        flat = idx[:, 1] * shape[1] + idx[:, 0]
        return np.bincount(flat, minlength=shape[0] * shape[1]).reshape(shape).astype(np.float64)

    h, m = count(hit), count(miss)
    logodds = 0.9 * h - 0.2 * m
    cells = np.full(shape, -1, dtype=np.int8)
    cells[(m > 0) & (logodds < -0.3)] = 0
    cells[(h > 0) & (logodds > 0.4)] = 100
    from schemas import Pose2D

    grid = OccupancyGrid.from_array(cells, RES, Pose2D(x=float(lo[0] * RES), y=float(lo[1] * RES)))
    return grid, frame


def intel_pairs(log_path: Path, count: int, rng: np.random.Generator) -> list[GridPair]:
    """Pairs of grids from two time windows of the Intel lab log's laser scans.

    Each window's grid is built from the scans' corrected poses relative to the window's
    first pose and then turned by a random rotation, so its frame is its own; the truth
    is the relative pose of the two turned frames. Windows of 60-160 scans that share no
    scan; pairs whose known areas overlap by at least 15 % of the smaller are kept. Both
    windows' poses come from one corrected trajectory, so their walls agree more closely
    than two robots' own maps would (each with its own pose and sensor noise).
    """
    from robots.replay import read_carmen_log

    scans = read_carmen_log(log_path).lasers
    out: list[GridPair] = []
    tries = 0
    while len(out) < count and tries < 50 * count:
        tries += 1
        la, lb = int(rng.integers(60, 160)), int(rng.integers(60, 160))
        sa = int(rng.integers(0, len(scans) - la))
        sb = int(rng.integers(0, len(scans) - lb))
        if sa < sb + lb and sb < sa + la:
            continue  # the windows share scans: two robots never share a measurement
        wa, wb = scans[sa : sa + la], scans[sb : sb + lb]
        pa: Pose = (wa[0].x, wa[0].y, wa[0].theta)
        pb: Pose = (wb[0].x, wb[0].y, wb[0].theta)
        ga, fa = _window_grid(wa, pa, float(rng.uniform(-math.pi, math.pi)))
        gb, fb = _window_grid(wb, pb, float(rng.uniform(-math.pi, math.pi)))
        truth = compose(invert(fa), fb)
        ov, centre = _grid_overlap(ga, gb, truth)
        if ov < 0.15 or centre is None:
            continue
        out.append(GridPair("intel", f"{sa}+{la}|{sb}+{lb}", ga, gb, truth, centre, ov))
    return out


def _grid_overlap(
    a: OccupancyGrid, b: OccupancyGrid, truth: Pose
) -> tuple[float, tuple[float, float] | None]:
    """Share of B's known cells (of the smaller grid's count) landing in A's known area."""
    cb = b.to_array()
    rows, cols = np.nonzero(cb >= 0)
    step = max(1, rows.size // 20000)
    rows, cols = rows[::step], cols[::step]
    ob: Pose = (b.origin.x, b.origin.y, b.origin.theta)
    pts_b = transform_points(ob, np.column_stack([(cols + 0.5) * RES, (rows + 0.5) * RES]))
    oa: Pose = (a.origin.x, a.origin.y, a.origin.theta)
    in_a = transform_points(invert(oa), transform_points(truth, pts_b))
    c = np.floor(in_a[:, 0] / a.resolution).astype(np.int64)
    r = np.floor(in_a[:, 1] / a.resolution).astype(np.int64)
    ca = a.to_array()
    inside = (r >= 0) & (r < ca.shape[0]) & (c >= 0) & (c < ca.shape[1])
    hit = np.zeros(rows.size, dtype=bool)
    hit[inside] = ca[r[inside], c[inside]] >= 0
    known_a = int((ca >= 0).sum())
    known_b = int((cb >= 0).sum())
    shared = hit.mean() * known_b
    if not hit.any():
        return 0.0, None
    centre = pts_b[hit].mean(axis=0)
    return float(shared / max(1, min(known_a, known_b))), (float(centre[0]), float(centre[1]))
