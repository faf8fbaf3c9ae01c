"""`topomerge demo` from the command line: the embedded service, three robots, the files."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from schemas import MergedMap
from topomerge.cli.main import app


def test_demo_cli_on_the_embedded_service_with_three_robots(tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = CliRunner().invoke(
        app, ["demo", "--robots", "3", "--minutes", "0.5", "--seed", "2", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert "embedded service at http://127.0.0.1:" in result.output
    for name in ("west_map.png", "east_map.png", "west_end_map.png", "merged.json"):
        assert (out / name).is_file(), name
    merged = MergedMap.model_validate_json((out / "merged.json").read_bytes())
    assert len(merged.robots) == 3
