"""bench merge-grids --quick on self-made grids: runs without ../shared/data, writes every key."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from topomerge.bench.merge_grids import run_benchmark
from topomerge.cli.main import app

KEYS = {
    "pairs",
    "success_rate",
    "wrong_merges",
    "disjoint_pairs",
    "false_merges",
    "median_translation_error_m",
    "median_rotation_error_deg",
    "ms_per_pair_median",
    "ms_per_pair_1600",
    "by_source",
    "success_by_overlap",
    "peer",
    "calibration",
}


def test_the_quick_benchmark_on_self_made_grids_reports_every_key(tmp_path: Path) -> None:
    result = run_benchmark(seed=5, quick=True, data=tmp_path, progress=False)
    assert set(result) >= KEYS
    assert set(result["by_source"]) == {"floorplan", "intel"}
    assert result["by_source"]["intel"]["pairs"] == 0  # no log here
    assert result["disjoint_pairs"] >= 1
    assert result["pairs"] >= 2
    assert "self-made" in result["data"]["floorplans"]
    assert result["calibration"]["disjoint_evidence"]["n"] >= 1
    if not result["peer"].get("pairs"):
        assert "OpenCV" in result["peer"]["note"]
    else:
        assert KEYS - {"peer", "calibration"} <= set(result["peer"])


def test_the_command_is_registered_and_writes_json(tmp_path: Path) -> None:
    out = tmp_path / "out.json"
    runner = CliRunner()
    done = runner.invoke(
        app,
        [
            "bench",
            "merge-grids",
            "--quick",
            "--json",
            str(out),
            "--data",
            str(tmp_path),
            "--seed",
            "6",
        ],
    )
    assert done.exit_code == 0, done.output
    assert out.exists()
