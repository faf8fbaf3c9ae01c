"""The read endpoints: robots, a robot's map, the merged map and its other forms."""

from __future__ import annotations

import io
import json
import zipfile
from typing import Any

import networkx as nx
import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from schemas import MergedMap, OccupancyGrid, RobotMap
from schemas.api import NavOccupancyGrid, RobotsPublic
from schemas.ros_map import parse_ros_map


def _post(client: TestClient, body: dict[str, Any], space: str = "lab") -> dict[str, Any]:
    answer = client.post(f"/v1/spaces/{space}/robots/{body['robot_id']}/maps", json=body)
    assert answer.status_code == 202, answer.text
    result: dict[str, Any] = answer.json()
    return result


@pytest.fixture
def merged_lab(client: TestClient, make_map: Any, wait_merged: Any) -> int:
    """Space 'lab' with robots r1 and r2 merged (the engine double adds a grid)."""
    _post(client, make_map("r1", seq=4))
    version = _post(client, make_map("r2", seq=9, offset=5.0))["merged_version"]
    wait_merged(client, "lab", version)
    return int(version)


def test_list_robots_gives_seq_and_merge_status(client: TestClient, merged_lab: int) -> None:
    answer = client.get("/v1/spaces/lab/robots")
    assert answer.status_code == 200
    robots = RobotsPublic.model_validate(answer.json())
    assert robots.count == 2
    assert robots.merged_version == merged_lab
    by_id = {r.robot_id: r for r in robots.data}
    assert by_id["r1"].seq == 4
    assert by_id["r2"].seq == 9
    assert by_id["r2"].merged_seq == 9
    assert by_id["r1"].nodes == 3
    assert by_id["r1"].has_grid
    # the engine double anchors only the first robot (component 0)
    assert by_id["r1"].anchored
    assert by_id["r1"].pose is not None
    assert not by_id["r2"].anchored
    assert by_id["r2"].pose is None
    assert by_id["r2"].component == 1


def test_list_robots_reports_poses_in_the_merged_frame(
    client: TestClient, make_map: Any, wait_merged: Any, anchored_engine: None
) -> None:
    _post(client, make_map("r1"))
    version = _post(client, make_map("r2"))["merged_version"]
    wait_merged(client, "lab", version)
    robots = {r["robot_id"]: r for r in client.get("/v1/spaces/lab/robots").json()["data"]}
    assert robots["r2"]["anchored"] is True
    assert robots["r2"]["pose"] == {"x": 10.0, "y": 0.0, "theta": 0.1}
    assert robots["r2"]["anchored_to"] == "r1"


def test_a_robot_listed_before_the_first_merge_says_so(client_factory: Any, make_map: Any) -> None:
    client = client_factory(merge_debounce_s=30.0, poll_interval_s=30.0)
    _post(client, make_map("r1"))
    robots = client.get("/v1/spaces/lab/robots").json()
    assert robots["merged_version"] is None
    assert robots["data"][0]["reason"] == "not merged yet"
    assert robots["data"][0]["reason_code"] is None
    pending = client.get("/v1/spaces/lab/map")
    assert pending.status_code == 404
    assert pending.json()["error"] == "merge_pending"


def test_get_robot_map_returns_the_stored_snapshot_with_an_etag(
    client: TestClient, make_map: Any
) -> None:
    body = make_map("r1", seq=2)
    _post(client, body)
    answer = client.get("/v1/spaces/lab/robots/r1/map")
    assert answer.status_code == 200
    stored = RobotMap.model_validate_json(answer.content)
    assert stored == RobotMap.model_validate(body, strict=False)
    again = client.get(
        "/v1/spaces/lab/robots/r1/map", headers={"If-None-Match": answer.headers["etag"]}
    )
    assert again.status_code == 304
    assert again.content == b""


def test_unknown_space_or_robot_is_a_404(client: TestClient, make_map: Any) -> None:
    _post(client, make_map("r1"))
    for path in (
        "/v1/spaces/nowhere/robots",
        "/v1/spaces/nowhere/robots/r1/map",
        "/v1/spaces/lab/robots/r9/map",
        "/v1/spaces/nowhere/map",
        "/v1/spaces/nowhere/map/grid",
        "/v1/spaces/nowhere/map/overlay.png",
        "/v1/spaces/nowhere/events",
        "/v1/nothing-here",
    ):
        answer = client.get(path)
        assert answer.status_code == 404, path
        assert answer.json()["error"] == "not_found", path
        assert answer.json()["message"], path


def test_merged_map_has_an_etag_and_if_none_match_gives_304(
    client: TestClient, merged_lab: int
) -> None:
    answer = client.get("/v1/spaces/lab/map")
    assert answer.status_code == 200
    merged = MergedMap.model_validate_json(answer.content)
    assert merged.version == merged_lab
    assert int(answer.headers["x-merged-version"]) == merged_lab
    etag = answer.headers["etag"]
    assert etag.startswith(f'"v{merged_lab}-')
    assert client.get("/v1/spaces/lab/map", headers={"If-None-Match": etag}).status_code == 304
    listed = f'"other", W/{etag}'
    assert client.get("/v1/spaces/lab/map", headers={"If-None-Match": listed}).status_code == 304
    stale = client.get("/v1/spaces/lab/map", headers={"If-None-Match": '"v0-old"'})
    assert stale.status_code == 200


def test_a_new_post_gives_a_new_merged_version_and_etag(
    client: TestClient, merged_lab: int, make_map: Any, wait_merged: Any
) -> None:
    before = client.get("/v1/spaces/lab/map")
    version = _post(client, make_map("r1", seq=5, nodes=4))["merged_version"]
    after = wait_merged(client, "lab", version)
    assert after.headers["etag"] != before.headers["etag"]
    again = client.get("/v1/spaces/lab/map", headers={"If-None-Match": before.headers["etag"]})
    assert again.status_code == 200


def test_merged_grid_is_nav_msgs_json(client: TestClient, merged_lab: int, make_map: Any) -> None:
    answer = client.get("/v1/spaces/lab/map/grid")
    assert answer.status_code == 200
    nav = NavOccupancyGrid.model_validate(answer.json())
    expected = OccupancyGrid.model_validate(make_map("r1")["grid"], strict=False)
    assert nav.header.frame_id == "merged"
    assert (nav.info.width, nav.info.height) == (expected.width, expected.height)
    assert nav.info.resolution == expected.resolution
    assert nav.info.origin.position.x == expected.origin.x
    assert nav.info.origin.orientation.w == 1.0
    assert nav.data == expected.to_array().ravel().tolist()
    etag = answer.headers["etag"]
    assert etag != client.get("/v1/spaces/lab/map").headers["etag"]
    assert client.get("/v1/spaces/lab/map/grid", headers={"If-None-Match": etag}).status_code == 304


def test_merged_grid_png_has_one_pixel_per_cell_top_row_last(
    client: TestClient, merged_lab: int, make_map: Any
) -> None:
    answer = client.get("/v1/spaces/lab/map/grid.png")
    assert answer.status_code == 200
    assert answer.headers["content-type"] == "image/png"
    image = np.asarray(Image.open(io.BytesIO(answer.content)))
    cells = OccupancyGrid.model_validate(make_map("r1")["grid"], strict=False).to_array()
    assert image.shape == cells.shape
    assert (image[::-1][cells == 100] == 0).all()
    assert (image[::-1][cells == 0] == 254).all()
    assert (image[::-1][cells == -1] == 205).all()


def test_overlay_png_draws_the_merged_map(client: TestClient, merged_lab: int) -> None:
    answer = client.get("/v1/spaces/lab/map/overlay.png")
    assert answer.status_code == 200
    image = Image.open(io.BytesIO(answer.content))
    assert image.format == "PNG"
    assert image.mode == "RGB"
    assert max(image.size) <= 1024


def test_ros_zip_loads_back_as_the_merged_grid(
    client: TestClient, merged_lab: int, make_map: Any
) -> None:
    answer = client.get("/v1/spaces/lab/map/ros.zip")
    assert answer.status_code == 200
    assert "attachment" in answer.headers["content-disposition"]
    with zipfile.ZipFile(io.BytesIO(answer.content)) as archive:
        assert sorted(archive.namelist()) == ["map.pgm", "map.yaml"]
        grid = parse_ros_map(archive.read("map.yaml").decode(), archive.read("map.pgm"))
    expected = OccupancyGrid.model_validate(make_map("r1")["grid"], strict=False)
    assert np.array_equal(grid.to_array(), expected.to_array())  # 0/100/-1 survive trinary
    assert grid.origin == expected.origin


def test_graphml_and_node_link_hold_the_merged_graph(client: TestClient, merged_lab: int) -> None:
    merged = MergedMap.model_validate_json(client.get("/v1/spaces/lab/map").content)
    graphml = client.get("/v1/spaces/lab/map/graph.graphml")
    assert graphml.status_code == 200
    graph = nx.read_graphml(io.BytesIO(graphml.content))
    assert sorted(graph.nodes) == sorted(n.id for n in merged.nodes)
    assert graph.number_of_edges() == len(merged.links)
    node = merged.nodes[0]
    assert graph.nodes[node.id]["kind"] == node.kind
    assert graph.nodes[node.id]["x"] == pytest.approx(node.x)
    link_json = client.get("/v1/spaces/lab/map/graph.json")
    assert link_json.status_code == 200
    data = json.loads(link_json.content)
    assert len(data["nodes"]) == len(merged.nodes)
    assert "links" in data
    assert nx.node_link_graph(data, edges="links").number_of_nodes() == len(merged.nodes)


def test_grid_forms_are_404_when_the_merge_has_no_grid(
    client: TestClient, make_map: Any, wait_merged: Any
) -> None:
    version = _post(client, make_map("r1", grid=False))["merged_version"]
    wait_merged(client, "lab", version)
    for path in ("grid", "grid.png", "ros.zip"):
        answer = client.get(f"/v1/spaces/lab/map/{path}")
        assert answer.status_code == 404, path
        assert "no grid" in answer.json()["message"]
    assert client.get("/v1/spaces/lab/map/overlay.png").status_code == 200


def test_list_spaces(client: TestClient, make_map: Any, wait_merged: Any) -> None:
    assert client.get("/v1/spaces").json() == {"data": [], "count": 0}
    _post(client, make_map("r1"), space="a")
    version = _post(client, make_map("r2"), space="b")["merged_version"]
    wait_merged(client, "b", version)
    spaces = client.get("/v1/spaces").json()
    assert spaces["count"] == 2
    assert [s["name"] for s in spaces["data"]] == ["a", "b"]
    assert spaces["data"][1]["robots"] == 1
