"""The grid-topology routes (/map/regions.png, /map/path) and the merge of robots that post
only a grid."""

from __future__ import annotations

import io
import math
import threading
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from robots.world_json import load_world
from schemas import OccupancyGrid, Pose2D
from schemas.api import PlannedPathPublic
from schemas.geometry import Pose, compose, invert, transform_points, wrap_angle
from service.snapshots import MergedSnapshot

RES = 0.1
ORIGIN = Pose2D(x=-2.0, y=-1.0)

# The corridor building below, in frame 'merged' (the engine double serves the first
# robot's grid as the merged grid): a corridor along x (y 0..1.6 m, x -1..14 m) with a
# door at x 5.5..6 m (0.9 m wide, y 0.7..1.6 m), a corridor up from its east end (x
# 12..13.6 m, y 0..10 m), and a closed room (x 0..6 m, y 6..9 m) that no door reaches.
CORRIDOR_START = (0.0, 0.8)
UPPER_GOAL = (12.8, 9.0)
# Shortest way between them with 0.2 m clearance (the robot radius): tangent from the
# start to the 0.2 m circle round the inner corner (12, 1.6), 82.5 degrees of arc, tangent
# to the goal (12.02 + 0.29 + 7.44 m). 8-connected grid steps add up to a few per cent.
GEODESIC = 19.75
IN_THE_DOOR = [(0.05, 1.15), (11.05, 1.15)]  # a straight run through the door's middle
IN_A_WALL = (5.0, 4.0)
IN_THE_CLOSED_ROOM = (3.0, 7.5)


def _building() -> np.ndarray:
    cells = np.full((120, 170), 100, dtype=np.int8)  # 17 m x 12 m, solid walls
    cells[10:26, 10:160] = 0  # the corridor along x
    cells[10:110, 140:156] = 0  # the corridor up
    cells[10:17, 75:80] = 100  # the door's wall stub
    cells[70:100, 20:80] = 0  # the closed room
    return cells


def _grid_map(robot_id: str, cells: np.ndarray, origin: Pose2D, **extra: Any) -> dict[str, Any]:
    grid = OccupancyGrid.from_array(cells, RES, origin)
    return {
        "robot_id": robot_id,
        "seq": 1,
        "heading_reference": "odometry",
        "grid": grid.model_dump(mode="json"),
        **extra,
    }


def _post(client: TestClient, body: dict[str, Any], space: str = "lab") -> int:
    answer = client.post(f"/v1/spaces/{space}/robots/{body['robot_id']}/maps", json=body)
    assert answer.status_code == 202, answer.text
    return int(answer.json()["merged_version"])


@pytest.fixture
def building(client: TestClient, wait_merged: Any) -> TestClient:
    """Space 'lab' whose merged grid is the corridor building."""
    wait_merged(client, "lab", _post(client, _grid_map("r1", _building(), ORIGIN)))
    return client


def _path(client: TestClient, start: Any, goal: Any, space: str = "lab", **params: Any) -> Any:
    def text(p: Any) -> str:
        return p if isinstance(p, str) else f"{p[0]},{p[1]}"

    return client.get(
        f"/v1/spaces/{space}/map/path", params={"from": text(start), "to": text(goal), **params}
    )


# ------------------------------------------------------------------ regions.png


def test_regions_png_is_a_picture_of_the_grid_with_coloured_regions(building: TestClient) -> None:
    answer = building.get("/v1/spaces/lab/map/regions.png")
    assert answer.status_code == 200, answer.text
    assert answer.headers["content-type"] == "image/png"
    image = Image.open(io.BytesIO(answer.content))
    assert image.size == (170, 120)
    pixels = np.asarray(image.convert("RGB")).astype(int)
    # picture rows run top (largest y) down: the corridor along x is near the bottom
    corridor = pixels[120 - 1 - 18, 30]
    assert corridor[0] != corridor[1] or corridor[1] != corridor[2]  # in colour
    assert (pixels[120 - 1 - 50, 70] == 0).all()  # a wall stays black
    colours = {tuple(pixels[120 - 1 - r, c]) for r, c in ((18, 30), (18, 100), (80, 145))}
    assert len(colours) >= 2  # the door separates regions


def test_regions_png_answers_304_to_its_etag_and_differs_per_method(building: TestClient) -> None:
    first = building.get("/v1/spaces/lab/map/regions.png")
    etag = first.headers["etag"]
    again = building.get("/v1/spaces/lab/map/regions.png", headers={"If-None-Match": etag})
    assert again.status_code == 304
    assert again.headers["etag"] == etag
    bahrman = building.get("/v1/spaces/lab/map/regions.png", params={"method": "bahrman"})
    assert bahrman.status_code == 200
    assert bahrman.headers["etag"] != etag
    grid_png = building.get("/v1/spaces/lab/map/grid.png")
    assert grid_png.headers["etag"] != etag
    refused = building.get("/v1/spaces/lab/map/regions.png", params={"method": "voronoi"})
    assert refused.status_code == 422
    assert refused.json()["fields"][0]["field"] == "query.method"


def test_regions_png_is_computed_once_per_version(building: TestClient) -> None:
    first = building.get("/v1/spaces/lab/map/regions.png")
    second = building.get("/v1/spaces/lab/map/regions.png")
    assert first.content == second.content
    runtime = building.app.state.runtime  # type: ignore[attr-defined]
    snapshot = runtime.cache.peek("lab")
    made = snapshot.memo("regions-thrun", lambda: pytest.fail("segmented twice"))
    assert made.segmentation is not None


def test_without_a_grid_the_topology_routes_answer_404(
    client: TestClient, make_map: Any, wait_merged: Any
) -> None:
    wait_merged(client, "lab", _post(client, make_map("r1", grid=False)))
    for answer in (
        client.get("/v1/spaces/lab/map/regions.png"),
        _path(client, CORRIDOR_START, UPPER_GOAL),
    ):
        assert answer.status_code == 404
        assert answer.json()["error"] == "not_found"
        assert "has no grid" in answer.json()["message"]


def test_unknown_space_is_a_404(client: TestClient) -> None:
    for answer in (
        client.get("/v1/spaces/nowhere/map/regions.png"),
        _path(client, CORRIDOR_START, UPPER_GOAL, space="nowhere"),
    ):
        assert answer.status_code == 404
        assert answer.json()["error"] == "not_found"
        assert "nowhere" in answer.json()["message"]


# ------------------------------------------------------------------ path


def test_path_round_the_corner_is_close_to_the_shortest_way(building: TestClient) -> None:
    answer = _path(building, CORRIDOR_START, UPPER_GOAL)
    assert answer.status_code == 200, answer.text
    path = PlannedPathPublic.model_validate_json(answer.content)
    assert path.space == "lab"
    assert path.frame_id == "merged"
    assert path.method == "thrun"
    assert path.version == int(answer.headers["x-merged-version"])
    points = np.array(path.points)
    assert np.hypot(*(points[0] - CORRIDOR_START)) < 0.1  # the start's cell centre
    assert np.hypot(*(points[-1] - UPPER_GOAL)) < 0.1
    assert GEODESIC * 0.98 < path.length_m < GEODESIC * 1.05
    along = float(np.hypot(*np.diff(points, axis=0).T).sum())
    assert along == pytest.approx(path.length_m, rel=1e-6)
    assert len(path.regions) == 2  # through the door
    assert path.expansions >= 1
    assert path.refinement_expansions > 0


def test_a_straight_path_through_the_door_has_its_exact_length(building: TestClient) -> None:
    start, goal = IN_THE_DOOR
    answer = _path(building, start, goal, method="bahrman")
    assert answer.status_code == 200, answer.text
    path = answer.json()
    assert path["method"] == "bahrman"
    assert path["length_m"] == pytest.approx(11.0, abs=1e-6)
    np.testing.assert_allclose(path["points"], [[0.05, 1.15], [11.05, 1.15]], atol=1e-9)


@pytest.mark.parametrize(
    ("value", "name"),
    [
        ("abc", "from"),
        ("1,2,3", "from"),
        ("1", "from"),
        ("nan,1", "from"),
        ("inf,0", "from"),
        ("1e999,0", "from"),
        ("1, 2", "from"),
        ("", "from"),
        ("0x10,1", "to"),
        ("1;2", "to"),
    ],
)
def test_a_malformed_point_is_a_422_naming_it(building: TestClient, value: str, name: str) -> None:
    start, goal = (value, UPPER_GOAL) if name == "from" else (CORRIDOR_START, value)
    answer = _path(building, start, goal)
    assert answer.status_code == 422, answer.text
    body = answer.json()
    assert body["error"] == "validation_error"
    assert body["fields"][0]["field"] == f"query.{name}"
    assert body["message"].startswith(f"query.{name}")


def test_a_missing_point_is_a_422_naming_it(building: TestClient) -> None:
    answer = building.get("/v1/spaces/lab/map/path", params={"from": "0,0.8"})
    assert answer.status_code == 422
    assert answer.json()["fields"][0]["field"] == "query.to"


@pytest.mark.parametrize(
    ("start", "goal", "name", "kind", "words"),
    [
        (IN_A_WALL, UPPER_GOAL, "from", "not_free", "not in free space"),
        (CORRIDOR_START, (40.0, 0.8), "to", "outside_grid", "outside the merged grid"),
        (CORRIDOR_START, (-1.95, 0.8), "to", "not_free", "not in free space"),  # the wall
    ],
)
def test_a_point_off_the_free_space_is_a_422_naming_it(
    building: TestClient, start: Any, goal: Any, name: str, kind: str, words: str
) -> None:
    answer = _path(building, start, goal)
    assert answer.status_code == 422, answer.text
    problem = answer.json()["fields"][0]
    assert problem["field"] == f"query.{name}"
    assert problem["type"] == kind
    assert words in problem["message"]


def test_a_point_beside_a_wall_starts_from_the_nearest_cell_the_robot_fits(
    building: TestClient,
) -> None:
    answer = _path(building, (0.0, 0.05), (0.0, 1.55))  # free cells, 0.05 m from the walls
    assert answer.status_code == 200, answer.text
    points = np.array(answer.json()["points"])
    assert 0.2 < points[0][1] < 0.35  # the robot radius, 0.2 m, from the wall
    assert 1.25 < points[-1][1] < 1.4


def test_no_path_into_a_closed_room_is_a_404(building: TestClient) -> None:
    answer = _path(building, CORRIDOR_START, IN_THE_CLOSED_ROOM)
    assert answer.status_code == 404, answer.text
    assert answer.json()["error"] == "not_found"
    assert answer.json()["message"].startswith("no path")


def test_concurrent_path_queries_share_one_planner(building: TestClient) -> None:
    answers: list[Any] = []

    def ask() -> None:
        answers.append(_path(building, CORRIDOR_START, UPPER_GOAL))

    threads = [threading.Thread(target=ask) for _ in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(30.0)
    assert [a.status_code for a in answers] == [200] * 4
    assert len({a.content for a in answers}) == 1


# ------------------------------------------------------------------ memo


def _snapshot() -> MergedSnapshot:
    return MergedSnapshot("lab", 1, '"v1"', 0.0, b"{}", None, b"")


def test_memo_computes_once_even_when_asked_at_the_same_time() -> None:
    snapshot = _snapshot()
    calls: list[int] = []
    gate = threading.Event()

    def make() -> object:
        calls.append(1)
        gate.wait(5.0)
        return object()

    results: list[object] = []
    threads = [
        threading.Thread(target=lambda: results.append(snapshot.memo("k", make))) for _ in range(3)
    ]
    for thread in threads:
        thread.start()
    gate.set()
    for thread in threads:
        thread.join(10.0)
    assert len(calls) == 1
    assert len({id(r) for r in results}) == 1


def test_memo_keeps_nothing_when_make_fails() -> None:
    snapshot = _snapshot()

    def fail() -> int:
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError):
        snapshot.memo("k", fail)
    assert snapshot.memo("k", lambda: 7) == 7


# ------------------------------------------------------------------ grid-only robots


def _pose_of(summary: dict[str, Any]) -> Pose:
    pose = summary["pose"]
    return (pose["x"], pose["y"], pose["theta"])


def test_two_robots_that_post_only_grids_are_anchored_with_the_right_pose(
    client: TestClient, wait_merged: Any, real_engine: None
) -> None:
    # Two robots that mapped overlapping halves of office_loop (its true occupancy at
    # 0.1 m): A the west 420 x 340 cells, B the east 423 x 343, sharing 260 x 300 cells
    # (55 % of A). A's frame is the world shifted by (2, 1) m; B was turned by exactly 90
    # degrees (its cells are np.rot90 of its window) and its grid's corner sits at (-3, 2)
    # in its own frame. Neither sends a node: the service derives both graphs.
    truth_grid = load_world("office_loop").true_occupancy(RES)
    cells = truth_grid.to_array()
    world_x, world_y = truth_grid.origin.x, truth_grid.origin.y
    a_rows, a_cols = slice(0, 340), slice(0, 420)
    b_rows, b_cols = slice(40, 383), slice(160, 583)

    a_in_world: Pose = (2.0, 1.0, 0.0)
    a_window_in_world: Pose = (world_x + a_cols.start * RES, world_y + a_rows.start * RES, 0.0)
    a_origin = compose(invert(a_in_world), a_window_in_world)
    b_window = cells[b_rows, b_cols]
    b_window_in_world: Pose = (world_x + b_cols.start * RES, world_y + b_rows.start * RES, 0.0)
    # np.rot90: turned[i, j] = window[j, W - 1 - i], so the turned grid's corner is the
    # window's (W, 0) corner and its x axis is the window's y axis
    turned_in_world = compose(b_window_in_world, (b_window.shape[1] * RES, 0.0, math.pi / 2))
    b_origin: Pose = (-3.0, 2.0, 0.0)
    b_in_world = compose(turned_in_world, invert(b_origin))
    b_in_a = compose(invert(a_in_world), b_in_world)

    _post(
        client,
        _grid_map(
            "a", cells[a_rows, a_cols], Pose2D(x=a_origin[0], y=a_origin[1]), topology_source="grid"
        ),
        space="office",
    )
    version = _post(
        client,
        _grid_map(
            "b", np.rot90(b_window), Pose2D(x=b_origin[0], y=b_origin[1]), topology_source="grid"
        ),
        space="office",
    )
    wait_merged(client, "office", version, timeout=30.0)

    robots = {r["robot_id"]: r for r in client.get("/v1/spaces/office/robots").json()["data"]}
    assert robots["a"]["anchored"], robots["a"]["reason"]
    assert robots["b"]["anchored"], robots["b"]["reason"]
    found = compose(invert(_pose_of(robots["a"])), _pose_of(robots["b"]))
    assert math.hypot(found[0] - b_in_a[0], found[1] - b_in_a[1]) < 0.5
    assert abs(math.degrees(float(wrap_angle(found[2] - b_in_a[2])))) < 3.0

    # the merged grid joins both halves: a path from the west door, which only A saw, to
    # the east door, which only B saw (world cells (201, 5) and (201, 575))
    west, east = (np.array([[world_x + (c + 0.5) * RES, world_y + 201.5 * RES]]) for c in (5, 575))
    a_pose = _pose_of(robots["a"])
    start, goal = (
        transform_points(compose(a_pose, invert(a_in_world)), p)[0] for p in (west, east)
    )
    answer = _path(client, tuple(start), tuple(goal), space="office")
    assert answer.status_code == 200, answer.text
    assert answer.json()["length_m"] > float(np.hypot(*(goal - start)))
