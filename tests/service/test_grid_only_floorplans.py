"""Two robots that post only grids cut from a real floor plan are merged by the service."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from schemas import OccupancyGrid, Pose2D
from schemas.geometry import Pose, invert, relative, transform_points, wrap_angle
from topomerge.bench.grid_pairs import seen_world

RES = 0.05  # the floor plans' metres per pixel (../shared/data/README.md)
FLOORPLANS = Path(__file__).resolve().parents[3] / "shared" / "data" / "floorplans"


def _cells_of_plan(path: Path) -> np.ndarray:
    """A floor plan as occupancy cells, row 0 at the bottom (nav_msgs): >= 250 free."""
    grey = np.asarray(Image.open(path).convert("L"))
    cells = np.where(grey >= 250, 0, 100).astype(np.int8)
    return np.ascontiguousarray(cells[::-1])


def _drawn_plan() -> np.ndarray:
    """A small irregular floor the test draws itself (1 m walls of 0.1 m, 0.05 m cells):
    rooms of different sizes off an L-shaped corridor, so that no shift or turn fits it
    but the right one."""
    cells = np.full((360, 440), 100, dtype=np.int8)

    def free(x0: float, y0: float, x1: float, y1: float) -> None:
        cells[round(y0 / RES) : round(y1 / RES), round(x0 / RES) : round(x1 / RES)] = 0

    free(1.0, 1.0, 21.0, 3.0)  # south corridor
    free(19.0, 1.0, 21.0, 17.0)  # east corridor
    for x0, x1, y1 in ((1.5, 5.0, 8.0), (5.5, 11.5, 6.0), (12.0, 14.5, 10.5), (15.0, 18.5, 7.0)):
        free(x0, 3.2, x1, y1)  # rooms north of the south corridor
        free((x0 + x1) / 2 - 0.45, 2.9, (x0 + x1) / 2 + 0.45, 3.3)  # their doors
    for y0, y1, x0 in ((4.0, 9.0, 14.8), (9.5, 12.0, 16.0), (12.5, 16.5, 13.0)):
        free(x0, y0, 18.8, y1)  # rooms west of the east corridor
        free(18.7, (y0 + y1) / 2 - 0.45, 19.1, (y0 + y1) / 2 + 0.45)
    return cells


def _view(cells: np.ndarray, rows: slice, cols: slice, turn: float) -> tuple[np.ndarray, Pose]:
    """A robot's grid of one window of the plan, its frame turned by ``turn``.

    Returns the robot's cells (nearest plan cell at each cell centre; unknown outside the
    window) and the pose of the robot's frame (its grid's corner) in the plan's frame.
    """
    x0, x1 = cols.start * RES, cols.stop * RES
    y0, y1 = rows.start * RES, rows.stop * RES
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    in_robot = transform_points(invert((0.0, 0.0, turn)), corners)
    low, high = in_robot.min(axis=0), in_robot.max(axis=0)
    robot_in_plan: Pose = (*transform_points((0.0, 0.0, turn), low[None, :])[0], turn)
    width, height = (int(v) for v in np.ceil((high - low) / RES))
    jj, ii = np.meshgrid(np.arange(width), np.arange(height))
    centres = np.column_stack([(jj.ravel() + 0.5) * RES, (ii.ravel() + 0.5) * RES])
    plan = np.floor(transform_points(robot_in_plan, centres) / RES).astype(np.int64)
    col, row = plan[:, 0], plan[:, 1]
    inside = (col >= cols.start) & (col < cols.stop) & (row >= rows.start) & (row < rows.stop)
    out = np.full(width * height, -1, dtype=np.int8)
    out[inside] = cells[row[inside], col[inside]]
    return out.reshape(height, width), robot_in_plan


def _grid_map(robot_id: str, cells: np.ndarray) -> dict[str, Any]:
    grid = OccupancyGrid.from_array(cells, RES, Pose2D(x=0.0, y=0.0))
    return {
        "robot_id": robot_id,
        "seq": 1,
        "heading_reference": "odometry",
        "topology_source": "grid",
        "grid": grid.model_dump(mode="json"),
    }


def _post(client: TestClient, body: dict[str, Any], space: str) -> int:
    answer = client.post(f"/v1/spaces/{space}/robots/{body['robot_id']}/maps", json=body)
    assert answer.status_code == 202, answer.text
    return int(answer.json()["merged_version"])


def _check_merged(
    client: TestClient, wait_merged: Any, plan: np.ndarray, space: str, turn: float
) -> None:
    # what a robot's map of the plan holds: free space, the wall faces next to it
    # (0.1 m deep), unknown beyond
    cells = seen_world(plan)
    h, w = cells.shape
    # A: the west 70 %, B: the east 70 % turned by ``turn``; they share 40 % of the plan
    a_cells, a_in_plan = _view(cells, slice(0, h), slice(0, int(0.7 * w)), 0.0)
    b_cells, b_in_plan = _view(cells, slice(0, h), slice(int(0.3 * w), w), turn)
    _post(client, _grid_map("a", a_cells), space)
    version = _post(client, _grid_map("b", b_cells), space)
    wait_merged(client, space, version, timeout=120.0)
    robots = {r["robot_id"]: r for r in client.get(f"/v1/spaces/{space}/robots").json()["data"]}
    assert robots["b"]["anchored"], robots["b"]["reason"]
    pose = {k: (v["pose"]["x"], v["pose"]["y"], v["pose"]["theta"]) for k, v in robots.items()}
    found = relative(pose["a"], pose["b"])
    truth = relative(a_in_plan, b_in_plan)
    # the error at the middle of the overlap (plan x = 50 % of the width), as the
    # benchmarks measure it
    middle = np.array([[0.5 * w * RES, 0.5 * h * RES]])
    in_b = transform_points(invert(b_in_plan), middle)
    gap = transform_points(found, in_b) - transform_points(truth, in_b)
    assert float(np.hypot(*gap[0])) < 0.5
    assert abs(math.degrees(float(wrap_angle(found[2] - truth[2])))) < 3.0


def test_two_grid_only_robots_on_a_drawn_floor_are_merged(
    client: TestClient, wait_merged: Any, real_engine: None
) -> None:
    _check_merged(client, wait_merged, _drawn_plan(), "drawn", 0.6)


@pytest.mark.skipif(not FLOORPLANS.is_dir(), reason="../shared/data/floorplans is absent")
@pytest.mark.parametrize("plan", ["Freiburg79_scan", "lab_intel"])
def test_two_grid_only_robots_cut_from_a_real_floor_plan_are_merged(
    plan: str, client: TestClient, wait_merged: Any, real_engine: None
) -> None:
    cells = _cells_of_plan(FLOORPLANS / f"{plan}.png")
    _check_merged(client, wait_merged, cells, plan.lower(), -1.1)
