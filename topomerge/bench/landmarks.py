"""``topomerge bench landmarks``: landmark detection, odometry correction and grid quality.

Simulated sonar robots explore the shipped worlds; each one's :class:`robots.mapper.RobotMapper`
builds its map on line. Detections are scored against the world's true landmarks the way
Dedeoglu et al. 1999 (Tables 1-2) scores them, odometry against the true trajectory, and the local
grids against the world's true occupancy with the ConForM report's measures.

Definitions (also in BENCHMARKS.md):

- A detectable true landmark is *passed* when the robot's true position enters its pass
  zone: for junctions and dead ends, within 1.5 m of it; for doors, abeam of it (within
  0.5 m along the wall) on the corridor side, no farther from the wall than the corridor
  width plus 0.3 m. Each entry into the zone after having been at least 0.5 m outside it
  is a new *pass*; every pass is one *feature*. A robot that starts inside a zone has not
  passed that landmark, and a pass that begins in the last 5 s of a run is not counted
  (the robot is not past it yet).
- A detection is *correct* when the detection, placed in the world by the robot's true
  pose at the moment it was decided, is of the landmark's kind, within 1 m of it, and
  decided between 5 s before entering and 20 s after leaving the zone of a pass that no
  other detection has claimed. Every other detection is a *false alarm* (wrong kind, too
  far from any landmark of its kind, a second detection within one pass), except those
  within 1 m of an undetectable landmark of their kind (closed doors), which are not
  scored.
- correct_rate = correct / features; missed_rate = 1 - correct_rate; false_alarm_rate =
  false alarms / scored detections (Dedeoglu et al.'s (1999) definitions).
- duplicate_node_rate: nodes of the final map whose first detection matches (same kind,
  within 1 m) a true landmark that an older node already matches, over all nodes.
- odometry_error_pct_raw / _corrected: distance between the true position and the raw
  dead-reckoned / the mapper's corrected position at the end of the run, as a percentage
  of the distance travelled (mean over runs); ``_worst_during_run``: the largest corrected
  error at any moment after the first 20 m, as a share of the distance driven so far.
- sim_speedup: simulated seconds over wall seconds for simulation plus mapping (the
  one-off precomputation of the grid's cone stencils excluded, reported apart);
  sim_speedup_cpu the same over process CPU seconds (less sensitive to a busy machine).
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from numpy.typing import NDArray

__all__ = [
    "DEFAULT_WORLDS",
    "RunScore",
    "command",
    "grid_quality",
    "pass_occurrences",
    "run_benchmark",
    "score_detections",
]

DEFAULT_WORLDS = ("hospital", "office_loop", "maze", "corridor_grid")
MATCH_RADIUS = 1.0
JUNCTION_PASS = 1.5
DOOR_ALONG = 0.5
BEFORE = 5.0
AFTER = 20.0
REARM_DISTANCE = 0.5
SONAR = "pioneer16"


@dataclass
class Occurrence:
    """One pass of the robot by a true landmark."""

    landmark: int
    t_in: float
    t_out: float
    claimed: bool = False


@dataclass
class RunScore:
    """Scores of one run."""

    world: str
    start: str
    seed: int
    simulated_seconds: float
    wall_seconds: float
    cpu_seconds: float
    distance: float
    features: int = 0
    correct: int = 0
    false_alarms: int = 0
    detections: int = 0
    unscored: int = 0
    nodes: int = 0
    duplicate_nodes: int = 0
    wrong_revisits: int = 0
    revisits: int = 0
    raw_error: float = math.nan
    corrected_error: float = math.nan
    worst_error: float = math.nan
    worst_ratio: float = math.nan
    per_kind: dict[str, dict[str, int]] = field(default_factory=dict)
    grid: dict[str, dict[str, float]] = field(default_factory=dict)
    position_errors: list[float] = field(default_factory=list)


def _zone_distance(
    lm_xy: NDArray[np.float64],
    kind: str,
    exits: tuple[float, ...],
    traj: NDArray[np.float64],
    width: float,
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Whether each true trajectory point (k, 2) is in a landmark's pass zone, and a
    distance (metres) that must exceed ``REARM`` before the next entry counts as a new pass."""
    d = traj - lm_xy[None, :]
    if kind != "door":
        dist = np.hypot(d[:, 0], d[:, 1])
        return dist <= JUNCTION_PASS, dist - JUNCTION_PASS
    into = exits[0] if exits else 0.0  # world_builder: the first exit leads into the room
    e_in = np.array([math.cos(into), math.sin(into)])
    e_along = np.array([-e_in[1], e_in[0]])
    along = d @ e_along
    depth = -(d @ e_in)  # > 0 on the corridor side
    inside = (np.abs(along) <= DOOR_ALONG) & (depth > 0.0) & (depth <= width + 0.3)
    outside = np.maximum(np.abs(along) - DOOR_ALONG, np.abs(depth - 0.5 * width) - width)
    return inside, outside


def pass_occurrences(
    landmarks: list[Any],
    times: NDArray[np.float64],
    traj: NDArray[np.float64],
    width: float,
    *,
    settle: float = 5.0,
) -> list[Occurrence]:
    """Every pass of the true trajectory by a detectable true landmark.

    A pass that begins at the start of the run (the robot starts inside the zone) or in
    its last ``settle`` seconds (the robot cannot have gone past yet) is not counted.

    Parameters
    ----------
    landmarks : list of GroundTruthLandmark
    times : ndarray of shape (k,)
        Seconds.
    traj : ndarray of shape (k, 2)
        True positions, world frame.
    width : float
        The world's corridor width, metres.
    settle : float
        Seconds at the end of the run in which no new pass counts.
    """
    out: list[Occurrence] = []
    end = float(times[-1]) if times.size else 0.0
    for index, lm in enumerate(landmarks):
        if not lm.detectable:
            continue
        xy = np.array([lm.x, lm.y])
        inside, outside = _zone_distance(xy, lm.kind, tuple(lm.exits), traj, width)
        if not inside.any():
            continue
        far = outside > REARM_DISTANCE
        state_in = False
        armed = not inside[0]
        t_in = 0.0
        for k in range(times.size):
            if inside[k] and not state_in and armed:
                state_in, armed, t_in = True, False, float(times[k])
            elif not inside[k] and state_in:
                state_in = False
                out.append(Occurrence(index, t_in, float(times[k])))
            if far[k]:
                armed = True
        if state_in:
            out.append(Occurrence(index, t_in, end))
    return [o for o in out if o.t_in <= end - settle]


def score_detections(
    landmarks: list[Any],
    occurrences: list[Occurrence],
    detections: list[Any],
    errors: list[float] | None = None,
) -> tuple[int, int, int, dict[str, dict[str, int]]]:
    """Match detection records to passes (see the module docstring).

    Parameters
    ----------
    landmarks : list of GroundTruthLandmark
    occurrences : list of Occurrence
        From :func:`pass_occurrences`; marked as claimed as they are matched.
    detections : list of DetectionRecord
    errors : list of float, optional
        Filled with the distance of every correct detection from its landmark, metres.

    Returns
    -------
    correct, false_alarms, unscored, per_kind
        ``per_kind[kind]`` counts ``features``, ``correct``, ``false_alarms``.
    """
    if errors is None:
        errors = []
    per_kind: dict[str, dict[str, int]] = {}

    def bump(kind: str, key: str) -> None:
        per_kind.setdefault(kind, {"features": 0, "correct": 0, "false_alarms": 0})[key] += 1

    for occ in occurrences:
        bump(landmarks[occ.landmark].kind, "features")
    by_landmark: dict[int, list[Occurrence]] = {}
    for occ in occurrences:
        by_landmark.setdefault(occ.landmark, []).append(occ)
    correct = false_alarms = unscored = 0
    for det in detections:
        if det.true_xy is None:
            continue
        x, y = det.true_xy
        near = [
            (math.hypot(lm.x - x, lm.y - y), i)
            for i, lm in enumerate(landmarks)
            if lm.kind == det.kind and math.hypot(lm.x - x, lm.y - y) <= MATCH_RADIUS
        ]
        near.sort()
        matched = False
        for dist, i in near:
            for occ in by_landmark.get(i, []):
                if not occ.claimed and occ.t_in - BEFORE <= det.t <= occ.t_out + AFTER:
                    occ.claimed = True
                    matched = True
                    errors.append(dist)
                    break
            if matched:
                break
        if matched:
            correct += 1
            bump(det.kind, "correct")
        elif near and all(not landmarks[i].detectable for _, i in near):
            unscored += 1
        else:
            false_alarms += 1
            bump(det.kind, "false_alarms")
    return correct, false_alarms, unscored, per_kind


def visible_cells(
    world: Any,
    trajectory: NDArray[np.float64],
    truth_grid: Any,
    max_range: float,
    *,
    every: int = 5,
    rays: int = 180,
) -> NDArray[np.bool_]:
    """Cells within ``max_range`` in line of sight of the true trajectory, (H, W) bool.

    Rays are cast from every ``every``-th trajectory point in ``rays`` directions with the
    world's ray caster; every cell a ray crosses before its first wall, and that wall's
    cell, could have been sensed. Grids are scored on these cells only.
    """
    res = truth_grid.resolution
    ox, oy = truth_grid.origin.x, truth_grid.origin.y
    h, w = truth_grid.height, truth_grid.width
    vis = np.zeros((h, w), dtype=bool)
    pts = trajectory[::every, :2]
    angles = np.linspace(-math.pi, math.pi, rays, endpoint=False)
    origins = np.repeat(pts, rays, axis=0)
    directions = np.tile(angles, pts.shape[0])
    reach, _ = world.raycast(origins, directions, max_range)
    reach = np.where(np.isfinite(reach), reach + 0.5 * res, max_range)
    steps = np.arange(0.0, max_range + res, 0.5 * res)
    for k in range(0, origins.shape[0], 2000):
        o, a, r = origins[k : k + 2000], directions[k : k + 2000], reach[k : k + 2000]
        x = o[:, 0, None] + np.cos(a)[:, None] * steps[None, :]
        y = o[:, 1, None] + np.sin(a)[:, None] * steps[None, :]
        i = np.floor((y - oy) / res).astype(np.int64)
        j = np.floor((x - ox) / res).astype(np.int64)
        ok = (steps[None, :] <= r[:, None]) & (i >= 0) & (i < h) & (j >= 0) & (j < w)
        vis[i[ok], j[ok]] = True
    return vis


GRID_VARIANTS: dict[str, tuple[bool, bool]] = {
    "plain": (False, False),
    "specular_rejection": (True, False),
    "pose_buckets": (False, True),
    "specular_and_buckets": (True, True),
}
"""Grid variants scored by :func:`grid_quality`: (specular rejection, pose buckets)."""


def grid_quality(
    world: Any,
    poses: NDArray[np.float64],
    ranges: NDArray[np.float64],
    spec: Any,
    *,
    resolution: float = 0.1,
    rng: int = 0,
) -> dict[str, dict[str, float]]:
    """The ConForM report's measures for grids built from the same frames, with and without fixes.

    The grids are built with the robot's true poses (the ConForM report §5 turned odometry error
    off, so that the measures compare sensor models, not drift) and compared with the
    world's true occupancy on the cells visible from the true trajectory within the
    sonar's range (:func:`visible_cells`). Specular rejection is acceptability and
    agreeability (the ConForM report §4.1.1) plus the grid's trait verification (§4.1.2); pose
    buckets are the redundancy filter and per-cell buckets (§4.2).
    """
    from robots.local_grid import LocalGrid
    from robots.specular import specular_keep_mask
    from topomerge.bench.metrics.map_quality import (
        correlation,
        map_score,
        mean_squared_error,
        path_errors,
        probability_from_cells,
    )

    truth_grid = world.true_occupancy(resolution)
    truth_cells = truth_grid.to_array()
    truth = truth_cells >= 50
    mask = visible_cells(world, poses, truth_grid, float(spec.max_range)) & (truth_cells >= 0)
    out: dict[str, dict[str, float]] = {}
    for name, (specular, buckets) in GRID_VARIANTS.items():
        grid = LocalGrid(resolution, pose_buckets=buckets, trait_verification=specular)
        for k in range(0, poses.shape[0], 10):
            z = ranges[k : k + 10]
            keep = specular_keep_mask(z, spec) if specular else None
            grid.integrate(poses[k : k + 10], z, spec, keep)
        og = grid.to_occupancy_grid(margin=0)
        p = np.full(truth.shape, np.nan)
        if og is not None:
            cells = probability_from_cells(og.to_array())
            # both grids are axis-aligned in the world frame with the same resolution
            di = round((og.origin.y - truth_grid.origin.y) / resolution)
            dj = round((og.origin.x - truth_grid.origin.x) / resolution)
            h, w = cells.shape
            r0, c0 = max(0, di), max(0, dj)
            r1, c1 = min(truth.shape[0], di + h), min(truth.shape[1], dj + w)
            if r1 > r0 and c1 > c0:
                p[r0:r1, c0:c1] = cells[r0 - di : r1 - di, c0 - dj : c1 - dj]
        paths = path_errors(p, truth, rng=rng, mask=mask, sources=6, targets=8)
        out[name] = {
            "map_score": map_score(p, truth, mask=mask),
            "map_score_occupied": map_score(p, truth, mask=mask, occupied_only=True),
            "mean_squared_error": mean_squared_error(p, truth, mask=mask),
            "correlation": correlation(p, truth, mask=mask),
            "false_positive_rate": paths.false_positive_rate,
            "false_negative_rate": paths.false_negative_rate,
            "known_fraction": float(np.mean(~np.isnan(p[mask]))) if mask.any() else math.nan,
        }
    return out


HARD_SONAR = {
    "cone_degrees": 40.0,
    "range_noise": 0.03,
    "dropout_probability": 0.05,
    "critical_angle_degrees": 25.0,
    "multipath_probability": 0.5,
}
"""The ``--hard`` sonar: wider cones, more noise and dropouts, more specular reflection."""


def _sonar_setup(sonar: str, hard: bool) -> tuple[Any, Any]:
    """The simulator's sonar config and ring for a preset, optionally the hard variant."""
    from robots.sensors import SonarConfig, sonar_preset

    if not hard:
        return SonarConfig(), sonar_preset(sonar)
    h = HARD_SONAR
    config = SonarConfig(
        range_noise=h["range_noise"],
        dropout_probability=h["dropout_probability"],
        critical_angle=math.radians(h["critical_angle_degrees"]),
        multipath_probability=h["multipath_probability"],
    )
    return config, sonar_preset(sonar, cone_width=math.radians(h["cone_degrees"]))


def _run_one(
    world_name: str,
    start: str,
    seed: int,
    seconds: float,
    *,
    compass: bool,
    with_grid_quality: bool,
    sonar: str = SONAR,
    hard: bool = False,
) -> RunScore:
    from robots.mapper import RobotMapper
    from robots.simulation import RobotConfig, SimulatedRobot
    from robots.world_json import load_world

    world = load_world(world_name)
    sonar_config, spec = _sonar_setup(sonar, hard)
    config = RobotConfig(sonar=sonar_config)
    if not compass:
        config = RobotConfig(sonar=sonar_config, compass=None)
    robot = SimulatedRobot(world, start, sonar=spec, config=config, rng=seed)
    mapper = RobotMapper(f"r{seed}")
    keep_frames = with_grid_quality
    poses: list[NDArray[np.float64]] = []
    ranges: list[NDArray[np.float64]] = []
    begin = time.perf_counter()
    cpu_begin = time.process_time()
    steps = 0
    for frame in robot.run(seconds):
        mapper.process(frame)
        steps += 1
        if keep_frames and frame.true_pose is not None:
            poses.append(frame.true_pose)
            ranges.append(frame.ranges)
    mapper.snapshot(0)
    wall = time.perf_counter() - begin
    cpu = time.process_time() - cpu_begin
    score = RunScore(
        world=world_name,
        start=start,
        seed=seed,
        simulated_seconds=steps * robot.config.dt,
        wall_seconds=wall,
        cpu_seconds=cpu,
        distance=robot.distance_travelled,
    )
    width = float(world.metadata.get("corridor_width", 2.0))
    traj = robot.true_trajectory
    landmarks = list(world.landmarks)
    occurrences = pass_occurrences(landmarks, traj[:, 0], traj[:, 1:3], width)
    detections = mapper.truth.detections
    correct, false_alarms, unscored, per_kind = score_detections(
        landmarks, occurrences, detections, score.position_errors
    )
    score.features = len(occurrences)
    score.correct = correct
    score.false_alarms = false_alarms
    score.unscored = unscored
    score.detections = correct + false_alarms
    score.per_kind = per_kind
    # duplicates: nodes whose first detection matches a true landmark an older node matches
    first = mapper.truth.node_true_positions()
    seen: set[int] = set()
    for node in mapper.topo.nodes:
        score.nodes += 1
        xy = first.get(node.id)
        if xy is None:
            continue
        best = None
        for i, lm in enumerate(landmarks):
            d = math.hypot(lm.x - xy[0], lm.y - xy[1])
            kind_ok = lm.kind == node.kind or (
                lm.kind in ("corner", "t_junction", "x_junction")
                and node.kind in ("corner", "t_junction", "x_junction")
            )
            if kind_ok and d <= MATCH_RADIUS and (best is None or d < best[0]):
                best = (d, i)
        if best is None:
            continue
        if best[1] in seen:
            score.duplicate_nodes += 1
        seen.add(best[1])
    for det in detections:
        if det.new or det.true_xy is None:
            continue
        score.revisits += 1
        origin = first.get(det.node_id)
        if (
            origin is not None
            and math.hypot(origin[0] - det.true_xy[0], origin[1] - det.true_xy[1]) > 1.5
        ):
            score.wrong_revisits += 1
    raw, corrected, _ = mapper.truth.position_errors()
    score.raw_error, score.corrected_error = raw, corrected
    score.worst_error, score.worst_ratio = mapper.truth.worst_error()
    if with_grid_quality and poses:
        score.grid = grid_quality(world, np.array(poses), np.array(ranges), robot.spec, rng=seed)
    return score


def _rates(runs: list[RunScore]) -> dict[str, Any]:
    features = sum(r.features for r in runs)
    correct = sum(r.correct for r in runs)
    scored = sum(r.detections for r in runs)
    nodes = sum(r.nodes for r in runs)
    distance = sum(r.distance for r in runs)
    sim = sum(r.simulated_seconds for r in runs)
    wall = sum(r.wall_seconds for r in runs)
    cpu = sum(r.cpu_seconds for r in runs)
    raw = [r.raw_error / r.distance for r in runs if r.distance > 0]
    placement = [e for r in runs for e in r.position_errors]
    cor = [r.corrected_error / r.distance for r in runs if r.distance > 0]
    out: dict[str, Any] = {
        "runs": len(runs),
        "features": features,
        "correct": correct,
        "detections": scored,
        "false_alarms": sum(r.false_alarms for r in runs),
        "unscored_detections": sum(r.unscored for r in runs),
        "correct_rate": correct / features if features else math.nan,
        "missed_rate": 1.0 - correct / features if features else math.nan,
        "false_alarm_rate": sum(r.false_alarms for r in runs) / scored if scored else math.nan,
        "detection_error_m_median": float(np.median(placement)) if placement else math.nan,
        "detection_error_m_p95": float(np.percentile(placement, 95)) if placement else math.nan,
        "nodes": nodes,
        "duplicate_node_rate": sum(r.duplicate_nodes for r in runs) / nodes if nodes else 0.0,
        "revisits": sum(r.revisits for r in runs),
        "wrong_revisit_rate": (
            sum(r.wrong_revisits for r in runs) / max(1, sum(r.revisits for r in runs))
        ),
        "distance_m": distance,
        "odometry_error_pct_raw": 100.0 * float(np.mean(raw)) if raw else math.nan,
        "odometry_error_pct_corrected": 100.0 * float(np.mean(cor)) if cor else math.nan,
        "odometry_error_pct_corrected_max": 100.0 * float(np.max(cor)) if cor else math.nan,
        "odometry_error_pct_corrected_worst_during_run": 100.0
        * float(np.nanmax([r.worst_ratio for r in runs])),
        "odometry_error_m_corrected_worst_during_run": float(
            np.nanmax([r.worst_error for r in runs])
        ),
        "sim_speedup": sim / wall if wall > 0 else math.nan,
        "sim_speedup_cpu": sim / cpu if cpu > 0 else math.nan,
    }
    kinds: dict[str, dict[str, int]] = {}
    for r in runs:
        for kind, counts in r.per_kind.items():
            dst = kinds.setdefault(kind, {"features": 0, "correct": 0, "false_alarms": 0})
            for key, value in counts.items():
                dst[key] += value
    out["per_kind"] = kinds
    grids = [r.grid for r in runs if r.grid]
    if grids:
        quality: dict[str, dict[str, float]] = {}
        for variant in grids[0]:
            quality[variant] = {
                key: float(np.nanmean([g[variant][key] for g in grids]))
                for key in grids[0][variant]
            }
        out["grid_quality"] = quality
        better = sum(
            g["specular_and_buckets"]["map_score"] > g["plain"]["map_score"] for g in grids
        )
        out["remedies_better_map_score_runs"] = f"{better}/{len(grids)}"
    return out


def run_benchmark(
    worlds: list[str],
    minutes: float,
    seeds: int,
    *,
    compass: bool = True,
    grid_quality_runs: bool = True,
    sonar: str = SONAR,
    hard: bool = False,
    progress: Any = None,
) -> dict[str, Any]:
    """Run ``seeds`` robots per world (each from another start pose) and score them.

    Returns
    -------
    dict
        ``{"config": ..., "worlds": {name: rates}, "overall": rates, "runs": [...]}``.
    """
    from robots.local_grid import LocalGrid
    from robots.world_json import load_world

    _, spec = _sonar_setup(sonar, hard)
    begin = time.perf_counter()
    warm = LocalGrid(0.1)
    warm.integrate(np.zeros((1, 3)), np.full((1, spec.count), 1.0), spec)
    startup = time.perf_counter() - begin
    all_runs: list[RunScore] = []
    per_world: dict[str, Any] = {}
    for name in worlds:
        world = load_world(name)
        starts = sorted(world.start_poses) or ["-"]
        runs = []
        for k in range(seeds):
            start = starts[k % len(starts)]
            run = _run_one(
                name,
                start,
                seed=k,
                seconds=minutes * 60.0,
                compass=compass,
                with_grid_quality=grid_quality_runs,
                sonar=sonar,
                hard=hard,
            )
            runs.append(run)
            if progress is not None:
                progress()
        per_world[name] = _rates(runs)
        all_runs.extend(runs)
    return {
        "config": {
            "worlds": worlds,
            "minutes": minutes,
            "seeds": seeds,
            "sonar": sonar,
            "hard_sonar": HARD_SONAR if hard else None,
            "compass": compass,
            "stencil_startup_seconds": startup,
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "load_average_at_end": os.getloadavg(),
        },
        "worlds": per_world,
        "overall": _rates(all_runs),
        "runs": [
            {
                "world": r.world,
                "start": r.start,
                "seed": r.seed,
                "distance_m": r.distance,
                "features": r.features,
                "correct": r.correct,
                "false_alarms": r.false_alarms,
                "nodes": r.nodes,
                "duplicate_nodes": r.duplicate_nodes,
                "raw_error_m": r.raw_error,
                "corrected_error_m": r.corrected_error,
                "speedup": r.simulated_seconds / r.wall_seconds if r.wall_seconds else math.nan,
                "speedup_cpu": r.simulated_seconds / r.cpu_seconds if r.cpu_seconds else math.nan,
                "grid": r.grid,
            }
            for r in all_runs
        ],
    }


def _print_table(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="Landmarks and local maps (topomerge bench landmarks)")
    for col in (
        "world",
        "feat",
        "corr%",
        "miss%",
        "FA%",
        "dup%",
        "odo raw%",
        "odo cor%",
        "x real",
        "map score plain/rem",
    ):
        table.add_column(col, justify="right" if col != "world" else "left")

    def row(name: str, r: dict[str, Any]) -> None:
        q = r.get("grid_quality", {})
        ms = (
            f"{q['plain']['map_score']:.2f}/{q['specular_and_buckets']['map_score']:.2f}"
            if q
            else "-"
        )
        table.add_row(
            name,
            str(r["features"]),
            f"{100 * r['correct_rate']:.1f}",
            f"{100 * r['missed_rate']:.1f}",
            f"{100 * r['false_alarm_rate']:.1f}",
            f"{100 * r['duplicate_node_rate']:.1f}",
            f"{r['odometry_error_pct_raw']:.1f}",
            f"{r['odometry_error_pct_corrected']:.2f}",
            f"{r['sim_speedup']:.0f} ({r['sim_speedup_cpu']:.0f} cpu)",
            ms,
        )

    for name, r in result["worlds"].items():
        row(name, r)
    row("overall", result["overall"])
    Console(width=120).print(table)


def command(
    json_out: Annotated[Path, typer.Option("--json", help="Write the result here.")],
    world: Annotated[
        list[str] | None,
        typer.Option("--world", help="A shipped world (repeat for several); all four by default."),
    ] = None,
    minutes: Annotated[float, typer.Option(help="Simulated minutes per robot.")] = 10.0,
    seeds: Annotated[int, typer.Option(help="Robots (seeds) per world.")] = 3,
    no_compass: Annotated[
        bool, typer.Option("--no-compass", help="Robots without a compass.")
    ] = False,
    no_grid_quality: Annotated[
        bool, typer.Option("--no-grid-quality", help="Skip the grid quality measures.")
    ] = False,
    sonar: Annotated[
        str, typer.Option(help="Sonar ring preset: pioneer16, pioneer_at, ring16, ring24.")
    ] = SONAR,
    hard: Annotated[
        bool,
        typer.Option(
            "--hard", help="Harder sonar: 40 deg cones, 3 cm noise, 5 % dropouts, 25 deg specular."
        ),
    ] = False,
) -> None:
    """Score landmark detection, odometry correction and local grids on simulated robots.

    Example: [bold]topomerge bench landmarks --json out/landmarks.json --minutes 10 --seeds 3[/bold]
    """
    from rich.progress import Progress

    worlds = list(world) if world else list(DEFAULT_WORLDS)
    if minutes <= 0 or seeds < 1:
        raise typer.BadParameter("--minutes must be > 0 and --seeds >= 1")
    with Progress() as bar:
        task = bar.add_task("robots", total=len(worlds) * seeds)
        result = run_benchmark(
            worlds,
            minutes,
            seeds,
            compass=not no_compass,
            grid_quality_runs=not no_grid_quality,
            sonar=sonar,
            hard=hard,
            progress=lambda: bar.advance(task),
        )
    json_out.parent.mkdir(parents=True, exist_ok=True)
    json_out.write_text(json.dumps(result, indent=2, default=float) + "\n", encoding="utf-8")
    _print_table(result)
    typer.echo(f"wrote {json_out}")
