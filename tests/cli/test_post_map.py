"""`topomerge post-map`: a map_server map posted as a grid-only map, the seq bumped per post."""

from __future__ import annotations

from pathlib import Path

import httpx
import numpy as np
from typer.testing import CliRunner

from schemas import OccupancyGrid, Pose2D, RobotMap
from schemas.ros_map import write_ros_map
from topomerge.cli.errors import handled_errors
from topomerge.cli.main import app
from topomerge.cli.post_map_cmd import MapFileError


def _grid() -> OccupancyGrid:
    cells = np.full((30, 50), -1, dtype=np.int8)
    cells[5:25, 5:45] = 0
    cells[5, 5:45] = cells[24, 5:45] = 100
    cells[5:25, 5] = cells[5:25, 44] = 100
    return OccupancyGrid.from_array(cells, 0.1, Pose2D(x=-2.0, y=-1.0, theta=0.0))


def _stored(url: str, space: str, robot: str) -> RobotMap:
    response = httpx.get(f"{url}/v1/spaces/{space}/robots/{robot}/map")
    assert response.status_code == 200, response.text
    return RobotMap.model_validate_json(response.content)


def test_post_map_posts_the_grid_and_bumps_seq_on_every_post(
    service_url: str, tmp_path: Path
) -> None:
    write_ros_map(_grid(), tmp_path / "floor.yaml")
    args = ["post-map", str(tmp_path / "floor.yaml"), "--server", service_url]
    args += ["--space", "ros", "--robot", "r1"]
    first = CliRunner().invoke(app, args)
    assert first.exit_code == 0, first.output
    assert "as 'r1' seq 0" in first.output
    stored = _stored(service_url, "ros", "r1")
    assert (stored.seq, stored.topology_source, stored.nodes) == (0, "grid", [])
    assert stored.grid is not None
    np.testing.assert_array_equal(stored.grid.to_array(), _grid().to_array())
    assert stored.grid.origin.x == -2.0
    second = CliRunner().invoke(app, args)
    assert second.exit_code == 0, second.output
    assert _stored(service_url, "ros", "r1").seq == 1


def test_post_map_reads_a_scale_mode_yaml_written_by_hand(service_url: str, tmp_path: Path) -> None:
    write_ros_map(_grid(), tmp_path / "scaled.yaml", mode="scale")
    text = (tmp_path / "scaled.yaml").read_text()
    (tmp_path / "sub").mkdir()
    (tmp_path / "scaled.png").rename(tmp_path / "sub" / "scaled.png")
    (tmp_path / "scaled.yaml").write_text(
        text.replace("image: scaled.png", "image: sub/scaled.png")
    )
    result = CliRunner().invoke(
        app,
        ["post-map", str(tmp_path / "scaled.yaml"), "--server", service_url, "--robot", "r2"],
    )
    assert result.exit_code == 0, result.output
    stored = _stored(service_url, "default", "r2")
    assert stored.grid is not None
    np.testing.assert_array_equal(stored.grid.to_array(), _grid().to_array())


def test_post_map_with_a_missing_image_is_a_one_line_error(
    service_url: str, tmp_path: Path
) -> None:
    (tmp_path / "map.yaml").write_text("image: nowhere.pgm\nresolution: 0.05\n")
    result = CliRunner().invoke(
        app, ["post-map", str(tmp_path / "map.yaml"), "--server", service_url, "--robot", "r3"]
    )
    assert result.exit_code != 0
    assert isinstance(result.exception, MapFileError)
    assert isinstance(result.exception, handled_errors())
    assert "nowhere.pgm" in str(result.exception)
    assert httpx.get(f"{service_url}/v1/spaces/default/robots/r3/map").status_code == 404
