import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from robots.raycast import raycast_segments
from robots.replay import (
    CARMEN_NO_RETURN,
    CarmenLog,
    LaserRecord,
    OdomRecord,
    laser_spec,
    write_carmen_log,
)
from schemas.geometry import compose, relative
from topomerge.bench.replay import DEFAULT_LOG, _map_window, run_benchmark

# a ring corridor around a block, with a door and a side room: driven round twice
WALLS = [
    (0, 0, 12, 0), (12, 0, 12, 8), (12, 8, 0, 8), (0, 8, 0, 0),
    (2, 2, 5.5, 2), (6.5, 2, 10, 2), (10, 2, 10, 6), (10, 6, 2, 6), (2, 6, 2, 2),
]  # fmt: skip


def _loop(laps: int) -> np.ndarray:
    poses, pose = [], np.array([1.0, 1.0, 0.0])
    for _ in range(laps):
        for length in (10.0, 6.0, 10.0, 6.0):
            for _ in range(int(length / 0.25)):
                pose = np.array(compose(pose, [0.25, 0.0, 0.0]))
                poses.append(pose.copy())
            for _ in range(4):
                pose = np.array(compose(pose, [0.0, 0.0, math.pi / 8]))
                poses.append(pose.copy())
    return np.array(poses)


def _synthetic_log(rng: np.random.Generator) -> CarmenLog:
    true = _loop(2)
    spec = laser_spec(180, 80.0)
    odom = [true[0].copy()]
    for a, b in itertools.pairwise(true):
        step = np.array(relative(a, b))
        step[0] *= 1.02
        step[2] += math.radians(0.5) + math.radians(0.3) * rng.standard_normal()
        odom.append(np.array(compose(odom[-1], step)))
    log = CarmenLog()
    for k, (p, o) in enumerate(zip(true, odom, strict=True)):
        t = 0.5 * k
        ranges, _ = raycast_segments(
            WALLS, np.tile(p[:2], (spec.count, 1)), p[2] + spec.angles, 50.0
        )
        ranges = np.where(np.isfinite(ranges), ranges, CARMEN_NO_RETURN)
        log.odometry.append(OdomRecord(o[0], o[1], o[2], 0.5, 0.0, 0.0, t - 0.01))
        # as in intel.gfs.log: the FLASER pose fields all hold the corrected pose
        log.lasers.append(LaserRecord(ranges, p[0], p[1], p[2], p[0], p[1], p[2], t))
    return log


def test_benchmark_runs_on_a_generated_carmen_log(tmp_path: Path) -> None:
    path = tmp_path / "loop.log"
    write_carmen_log(_synthetic_log(np.random.default_rng(11)), path)
    result = run_benchmark([path], (2,), workers=1)
    for key in (
        "runs",
        "overlapping_runs",
        "success_rate",
        "wrong_merges",
        "false_merges",
        "median_translation_error_m",
        "median_rotation_error_deg",
        "odometry_error_pct_raw",
        "odometry_error_pct_corrected",
        "landmarks_per_100m",
        "replay_speedup",
    ):
        assert key in result
    assert result["runs"] == 1
    # each window drives the loop once: they saw the same corridors
    assert result["overlapping_runs"] == 1
    assert result["odometry_error_pct_corrected"] < result["odometry_error_pct_raw"]
    assert result["landmarks_per_100m"] > 0
    assert result["replay_speedup"] > 0
    # a merge, if the service made one, is scored against the log's corrected poses
    row = result["rows"][0]
    assert row["merged"] == (row["translation_error_m"] is not None)


def test_window_mapping_scores_raw_against_corrected_odometry(tmp_path: Path) -> None:
    path = tmp_path / "loop.log"
    write_carmen_log(_synthetic_log(np.random.default_rng(5)), path)
    w = _map_window({"log": str(path), "robot_id": "w0", "start": None, "end": None})
    assert w.scans > 100
    assert w.distance_m > 60
    assert w.final_error_m_raw > 1.0
    assert w.final_error_m_corrected < 0.5 * w.final_error_m_raw
    assert w.robot_map.grid is not None
    assert w.nodes > 0


@pytest.mark.skipif(not DEFAULT_LOG.exists(), reason="../shared/data/logs/intel.gfs.log absent")
def test_intel_log_window_is_corrected_by_scan_matching() -> None:
    from robots.replay import read_carmen_log

    log = read_carmen_log(DEFAULT_LOG)
    t0 = min(s.timestamp for s in log.lasers)
    w = _map_window({"log": str(DEFAULT_LOG), "robot_id": "w0", "start": t0, "end": t0 + 400})
    assert w.matched_scans >= 0.9 * (w.scans - 1)
    assert w.odometry_error_pct_corrected is not None
    assert w.odometry_error_pct_raw is not None
    assert w.odometry_error_pct_corrected < w.odometry_error_pct_raw
    assert w.nodes > 0
