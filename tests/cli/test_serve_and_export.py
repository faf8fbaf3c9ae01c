"""`topomerge serve` settings and `topomerge export` against a running service."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from schemas import MergedMap
from schemas.ros_map import read_ros_map
from service.errors import ServiceError
from topomerge.cli.export_cmd import export_space
from topomerge.cli.main import app
from topomerge.cli.serve_cmd import build_settings


def test_serve_takes_a_path_or_a_url_for_db(tmp_path: Path) -> None:
    settings, _ = build_settings(db=str(tmp_path / "m.db"), port=9000)
    assert settings.database_url is None
    assert settings.resolved_database_url() == f"sqlite:///{tmp_path / 'm.db'}"
    assert settings.port == 9000
    url = "postgresql+psycopg://postgres@127.0.0.1:5432/test"
    settings, _ = build_settings(db=url)
    assert settings.resolved_database_url() == url


def test_serve_without_tokens_binds_only_to_loopback(
    monkeypatch: pytest.MonkeyPatch, tokens: dict[str, str]
) -> None:
    for name in ("ADMIN_TOKENS", "ROBOT_TOKENS", "READ_TOKENS"):
        monkeypatch.delenv(f"TOPOMERGE_{name}", raising=False)
    settings, warnings = build_settings(host="0.0.0.0")
    assert settings.host == "127.0.0.1"
    assert "no tokens" in warnings[0]
    settings, warnings = build_settings(host="::1")
    assert (settings.host, warnings) == ("::1", [])
    monkeypatch.setenv("TOPOMERGE_ADMIN_TOKENS", tokens["admin"])
    settings, warnings = build_settings(host="0.0.0.0")
    assert (settings.host, warnings) == ("0.0.0.0", [])


def test_export_writes_every_file(
    serve_in_thread: Callable[..., str], make_map: Any, wait_merged: Any, tmp_path: Path
) -> None:
    base = serve_in_thread()
    version = httpx.post(f"{base}/v1/spaces/lab/robots/r1/maps", json=make_map()).json()
    with httpx.Client(base_url=base) as client:
        wait_merged(client, "lab", version["merged_version"])
    out = tmp_path / "export"
    result = CliRunner().invoke(
        app, ["export", "--server", base, "--space", "lab", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        "grid.png",
        "map.pgm",
        "map.yaml",
        "merged.graphml",
        "merged.json",
        "overlay.png",
    ]
    merged = MergedMap.model_validate_json((out / "merged.json").read_bytes())
    assert merged.version >= version["merged_version"]
    grid = read_ros_map(out / "map.yaml")
    assert grid.width == 40
    assert np.asarray(Image.open(out / "grid.png")).shape == (20, 40)
    assert "merged.graphml" in result.output


def test_export_skips_grid_files_without_a_grid(
    serve_in_thread: Callable[..., str], make_map: Any, wait_merged: Any, tmp_path: Path
) -> None:
    base = serve_in_thread()
    answer = httpx.post(f"{base}/v1/spaces/lab/robots/r1/maps", json=make_map(grid=False))
    with httpx.Client(base_url=base) as client:
        wait_merged(client, "lab", answer.json()["merged_version"])
    written = export_space(base, "lab", tmp_path)
    notes = {name: note for name, _, note in written}
    assert notes["grid.png"].startswith("skipped")
    assert notes["map.yaml + map.pgm"].startswith("skipped")
    assert (tmp_path / "overlay.png").exists()


def test_export_of_an_unknown_space_or_server_is_a_service_error(
    serve_in_thread: Callable[..., str], tmp_path: Path
) -> None:
    base = serve_in_thread()
    with pytest.raises(ServiceError, match="404"):
        export_space(base, "nowhere", tmp_path)
    with pytest.raises(ServiceError, match="cannot reach"):
        export_space("http://127.0.0.1:9", "lab", tmp_path, timeout=2.0)
    result = CliRunner().invoke(app, ["export", "--help"])
    assert "Example" in result.output
