"""`topomerge demo`: files, a valid merged map, honest status, the anchoring report."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from rich.console import Console

from schemas import MergedMap
from schemas.ros_map import read_ros_map
from topomerge.demo import DemoConfig, DemoError, run_demo

FILES = (
    "west_map.png",
    "east_map.png",
    "overlay.png",
    "floorplan.png",
    "merged.json",
    "map.yaml",
    "map.pgm",
    "summary.json",
)


def test_demo_writes_every_file_and_merged_json_is_a_merged_map(posted_demo: Any) -> None:
    out = posted_demo.out
    for name in FILES:
        assert (out / name).stat().st_size > 0, name
    merged = MergedMap.model_validate_json((out / "merged.json").read_bytes())
    assert sorted(r.robot_id for r in merged.robots) == ["east", "west"]
    assert merged.version == posted_demo.result.merged.version
    for name in FILES:
        if name.endswith(".png"):
            with Image.open(out / name) as image:
                assert min(image.size) > 50, name
    grid = read_ros_map(out / "map.yaml")
    assert grid.width > 10
    assert grid.height > 10
    summary = json.loads((out / "summary.json").read_text())
    assert [r["robot_id"] for r in summary["robots"]] == ["west", "east"]
    assert summary["simulated_s"] == pytest.approx(60.0)


def test_a_run_too_short_to_meet_says_not_merged(posted_demo: Any) -> None:
    """In one minute the robots cannot have seen a common place: no merge may be claimed."""
    west, east = posted_demo.result.robots
    paths = [r.sim.true_trajectory[:, 1:3] for r in (west, east)]
    gap = np.min(np.linalg.norm(paths[0][:, None, :] - paths[1][None, :, :], axis=2))
    # two sonar ranges (4 m each, the CRS report) apart: no landmark can be in both maps
    assert gap > 8.0, f"precondition: the robots came within {gap:.1f} m of each other"
    assert not posted_demo.result.all_anchored
    assert "not merged:" in posted_demo.printed
    assert posted_demo.result.events == []
    rows = posted_demo.result.summary["robots"]
    assert sum(row["anchored"] != "no" for row in rows) == 1  # only the root is in 'merged'
    assert all(row["pose_error_m"] is None for row in rows)


@pytest.mark.slow
def test_the_robots_get_anchored_and_the_report_shows_the_evidence(
    service_url: str, tmp_path: Path
) -> None:
    console = Console(record=True, width=120, force_terminal=False)
    config = DemoConfig(minutes=6.0, server=service_url, space="e2e-long", out=tmp_path, seed=1)
    result = run_demo(config, console)
    printed = console.export_text()
    assert result.all_anchored, printed
    assert result.events, printed
    assert len(result.events[0].landmarks) >= 3
    assert "anchoring landmarks" in printed
    assert "estimated" in printed
    assert "true" in printed
    # every anchoring must be right: off by the robots' own map drift (about a metre
    # here), not by whole corridors as a false match would be
    for event in result.events:
        assert event.error.translation < 3.0, printed
        assert event.error.rotation < math.radians(10.0), printed
    assert "merged:" in printed


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"robots": 1}, "--robots must be between 2 and 10"),
        ({"robots": 11}, "--robots must be between 2 and 10"),
        ({"minutes": 0.0}, "--minutes must be > 0"),
        ({"server": "localhost:8000"}, "--server must be an http:// or https:// URL"),
        ({"space": "Not A Slug"}, "must be a lower-case slug"),
    ],
)
def test_bad_options_are_refused_with_the_reason(options: dict[str, object], message: str) -> None:
    with pytest.raises(DemoError, match=message):
        DemoConfig(**options)  # type: ignore[arg-type]


def test_an_unknown_world_is_a_one_line_error(tmp_path: Path) -> None:
    with pytest.raises(DemoError, match="unknown world 'atlantis'"):
        run_demo(DemoConfig(world="atlantis", out=tmp_path), Console(quiet=True))


def test_an_unreachable_server_is_a_one_line_error(tmp_path: Path) -> None:
    config = DemoConfig(server="http://127.0.0.1:9", minutes=0.2, out=tmp_path)
    with pytest.raises(DemoError, match=re.escape("no service answers at http://127.0.0.1:9")):
        run_demo(config, Console(quiet=True))
