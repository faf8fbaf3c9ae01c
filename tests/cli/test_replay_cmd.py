"""`topomerge replay`: a CARMEN log as two robots and a ROS bag's namespaces posted to a real
service; a rerun posts nothing; unknown topics and malformed lines are named."""

from __future__ import annotations

from pathlib import Path

import httpx
import numpy as np
import pytest
from typer.testing import CliRunner

from robots.raycast import raycast_segments
from robots.replay import (
    CarmenLog,
    CarmenLogError,
    LaserRecord,
    OdomRecord,
    laser_spec,
    write_carmen_log,
)
from robots.rosbag_source import UnknownTopicError
from robots.rosbag_writer import RobotRecording, write_bag
from robots.types import SensorFrame
from schemas import RobotMap
from topomerge.cli.main import app

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "logs" / "intel.gfs.log"
ROOM = np.array([[0, 0, 12, 0], [12, 0, 12, 5], [12, 5, 0, 5], [0, 5, 0, 0]], dtype=np.float64)


def _ranges(x: float, y: float, angles: np.ndarray, reach: float) -> np.ndarray:
    ranges, _ = raycast_segments(ROOM, np.tile([x, y], (angles.shape[0], 1)), angles, reach)
    return np.where(np.isfinite(ranges), ranges, reach)


def _carmen(path: Path) -> Path:
    spec = laser_spec(180, 8.0)
    odometry, lasers = [], []
    for k in range(30):
        t, x = 0.5 * k, 1.0 + 0.3 * k
        odometry.append(OdomRecord(0.3 * k, 0.0, 0.0, 0.6, 0.0, 0.0, t, "h", t))
        ranges = np.round(_ranges(x, 2.5, spec.angles, 81.83), 3)
        lasers.append(LaserRecord(ranges, x, 2.5, 0.0, x, 2.5, 0.0, t, "h", t))
    write_carmen_log(CarmenLog(odometry=odometry, lasers=lasers), path)
    return path


def _robots(url: str, space: str) -> dict[str, int]:
    response = httpx.get(f"{url}/v1/spaces/{space}/robots")
    assert response.status_code == 200, response.text
    return {row["robot_id"]: row["seq"] for row in response.json()["data"]}


def test_replay_of_a_carmen_log_as_two_robots_and_a_rerun_posts_nothing(
    service_url: str, tmp_path: Path
) -> None:
    log = _carmen(tmp_path / "hall.log")
    args = ["replay", str(log), "--server", service_url, "--space", "hall", "--robots", "2"]
    args += ["--period", "3"]
    wide = {"COLUMNS": "200"}  # rich's table width
    result = CliRunner().invoke(app, args, env=wide)
    assert result.exit_code == 0, result.output
    assert "hall-1" in result.output
    assert "hall-2" in result.output
    seqs = _robots(service_url, "hall")
    assert set(seqs) == {"hall-1", "hall-2"}
    assert min(seqs.values()) >= 2
    stored = RobotMap.model_validate_json(
        httpx.get(f"{service_url}/v1/spaces/hall/robots/hall-2/map").content
    )
    assert stored.grid is not None
    assert stored.trajectory
    again = CliRunner().invoke(app, args, env=wide)
    assert again.exit_code == 0, again.output
    assert _robots(service_url, "hall") == seqs
    # the table: posted 0, skipped = every snapshot
    rows = [line for line in again.output.splitlines() if "hall-1" in line and "│" in line]
    cells = [c.strip() for c in rows[-1].split("│")]
    assert cells[5:7] == ["0", str(seqs["hall-1"])]


def test_replay_of_a_bag_posts_each_namespace_as_a_robot(service_url: str, tmp_path: Path) -> None:
    spec = laser_spec(120, 6.0)

    def frames(y: float) -> list[SensorFrame]:
        return [
            SensorFrame(
                t=0.5 * k,
                odom_pose=np.array([1.0 + 0.25 * k, y, 0.0]),
                ranges=_ranges(1.0 + 0.25 * k, y, spec.angles, 6.0),
                sonar=spec,
            )
            for k in range(16)
        ]

    bag = write_bag(
        tmp_path / "pair",
        {
            "robot1": RobotRecording(frames(1.5)),
            "robot2": RobotRecording(frames(3.5), odometry="tf"),
        },
        storage="sqlite3",
    )
    result = CliRunner().invoke(
        app, ["replay", str(bag), "--server", service_url, "--space", "bag"], terminal_width=160
    )
    assert result.exit_code == 0, result.output
    assert "ROS 2 bag pair: 2 robot(s)" in result.output
    assert set(_robots(service_url, "bag")) == {"robot1", "robot2"}
    named = CliRunner().invoke(
        app,
        [
            "replay",
            str(bag),
            "--server",
            service_url,
            "--space",
            "bag1",
            "--topics",
            "/robot1/scan,/robot1/odom",
        ],
    )
    assert named.exit_code == 0, named.output
    assert set(_robots(service_url, "bag1")) == {"robot1"}


def test_an_unknown_topic_lists_the_bags_topics(service_url: str, tmp_path: Path) -> None:
    spec = laser_spec(30, 6.0)
    frame = SensorFrame(t=0.0, odom_pose=np.zeros(3), ranges=np.full(30, 2.0), sonar=spec)
    bag = write_bag(tmp_path / "one.bag", {"": RobotRecording([frame])}, storage="ros1")
    result = CliRunner().invoke(
        app, ["replay", str(bag), "--server", service_url, "--topics", "/base_scan"]
    )
    assert result.exit_code != 0
    assert isinstance(result.exception, UnknownTopicError)
    assert "it has: /odom (nav_msgs/msg/Odometry), /scan (sensor_msgs/msg/LaserScan)" in str(
        result.exception
    )


def test_a_malformed_line_names_its_number(service_url: str, tmp_path: Path) -> None:
    log = _carmen(tmp_path / "bad.log")
    lines = log.read_text().splitlines()
    lines[6] = "FLASER 180 1.0 2.0"
    log.write_text("\n".join(lines) + "\n")
    result = CliRunner().invoke(app, ["replay", str(log), "--server", service_url])
    assert isinstance(result.exception, CarmenLogError)
    assert str(result.exception).startswith("line 7: FLASER with 180 beams needs 191 fields")


@pytest.mark.slow
@pytest.mark.skipif(not DATA.exists(), reason=f"real log not found at {DATA}")
def test_replay_of_the_intel_log_as_two_robots(service_url: str) -> None:
    result = CliRunner().invoke(
        app,
        [
            "replay",
            str(DATA),
            "--server",
            service_url,
            "--space",
            "intel",
            "--robots",
            "2",
            "--period",
            "120",
        ],
        terminal_width=160,
    )
    assert result.exit_code == 0, result.output
    seqs = _robots(service_url, "intel")
    assert set(seqs) == {"intel-1", "intel-2"}
    assert min(seqs.values()) >= 10  # 22 minutes per robot, a snapshot every 2
