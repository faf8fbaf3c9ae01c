"""The demo's parts: start poses, pose errors, the nav grid codec, and anchoring events."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from robots.world_json import load_world
from schemas import (
    Component,
    Correspondence,
    MergedMap,
    MergedNode,
    NodeRef,
    OccupancyGrid,
    Pose2D,
    RobotStatus,
)
from schemas.api import NavOccupancyGrid, RobotsPublic, RobotSummary
from service.exports import generate_nav_grid
from topomerge.demo.fleet import choose_starts
from topomerge.demo.service_reader import grid_from_nav
from topomerge.demo.truth import pose_error, true_relative_pose
from topomerge.demo.watch import MergeWatch, anchoring_event


def test_the_first_two_hospital_robots_start_one_in_each_wing() -> None:
    world = load_world("hospital")
    starts = choose_starts(world, 10, np.random.default_rng(0))
    (west, west_pose), (east, east_pose) = starts[:2]
    assert (west, east) == ("west", "east")
    assert west_pose[0] < -10.0 < 10.0 < east_pose[0]  # Dedeoglu et al. 1999 §4.1
    assert len(starts) == 10
    assert starts[-1][0] == "random"  # the hospital names nine start poses
    assert world.is_free(starts[-1][1][None, :2], clearance=0.5).all()


def test_pose_error_is_the_gap_between_estimated_and_true_relative_pose() -> None:
    a, b = np.array([1.0, 2.0, math.pi / 2]), np.array([1.0, 7.0, math.pi / 2])
    true = true_relative_pose(a, b)
    np.testing.assert_allclose(true, [5.0, 0.0, 0.0], atol=1e-12)  # b is 5 m ahead of a
    err = pose_error([5.3, -0.4, math.radians(-3.0)], true)
    assert err.translation == pytest.approx(0.5)
    assert err.rotation == pytest.approx(math.radians(3.0))
    assert pose_error([0, 0, 3.1], [0, 0, -3.1]).rotation == pytest.approx(2 * math.pi - 6.2)


def test_nav_grid_json_turns_back_into_the_same_grid() -> None:
    cells = np.arange(-1, 59, dtype=np.int8).reshape(6, 10)
    grid = OccupancyGrid.from_array(cells, 0.05, Pose2D(x=-1.5, y=2.0, theta=0.7))
    nav = NavOccupancyGrid.model_validate_json(generate_nav_grid(grid, stamp=12.5))
    back = grid_from_nav(nav)
    np.testing.assert_array_equal(back.to_array(), cells)
    assert (back.width, back.height, back.resolution) == (10, 6, 0.05)
    assert back.origin.x == pytest.approx(-1.5)
    assert back.origin.theta == pytest.approx(0.7)


@dataclass
class _Robot:
    """What anchoring_event needs of a DemoRobot."""

    robot_id: str
    world_from_map: np.ndarray
    stamps: dict[int, float] = field(default_factory=lambda: {3: 30.0})


def _merged(b_pose: tuple[float, float, float]) -> MergedMap:
    refs = [NodeRef(robot_id="a", node_id="n1"), NodeRef(robot_id="b", node_id="n7")]
    return MergedMap(
        version=5,
        robots=[
            RobotStatus(
                robot_id="a", seq=3, component=0, anchored=True, pose=Pose2D(), confidence=1.0
            ),
            RobotStatus(
                robot_id="b",
                seq=3,
                component=0,
                anchored=True,
                pose=Pose2D(x=b_pose[0], y=b_pose[1], theta=b_pose[2]),
                confidence=0.9,
                anchored_to="a",
                anchors=[
                    Correspondence(
                        node_id="n7", other_robot_id="a", other_node_id="n1", residual_m=0.1
                    )
                ],
            ),
        ],
        components=[Component(index=0, frame_id="merged", root_robot_id="a", robot_ids=["a", "b"])],
        nodes=[
            MergedNode(
                id="m1",
                component=0,
                kind="t_junction",
                x=4.0,
                y=1.0,
                detections=2,
                visits=1,
                anchor=True,
                provenance=refs,
            )
        ],
    )


def test_an_anchoring_is_scored_against_the_true_frames_and_flagged_when_wrong() -> None:
    a = _Robot("a", np.array([0.0, 0.0, 0.0]))
    b = _Robot("b", np.array([10.0, 0.5, 0.0]))
    right = anchoring_event(_merged((10.0, 0.0, 0.0)), b, a, 1.0, (2.4, 0.2))  # type: ignore[arg-type]
    assert right is not None
    assert right.error.translation == pytest.approx(0.5)
    assert not right.wrong
    assert right.sim_time == 30.0
    assert (right.landmarks[0].kind, right.landmarks[0].other_node_id) == ("t_junction", "n1")
    # a shift by a door spacing: the landmarks fit, the place is another one
    wrong = anchoring_event(_merged((22.0, 0.0, 0.0)), b, a, 1.0, (2.4, 0.2))  # type: ignore[arg-type]
    assert wrong is not None
    assert wrong.wrong
    assert wrong.error.translation == pytest.approx(math.hypot(12.0, 0.5))


def _status(anchored_to: str | None) -> RobotsPublic:
    rows = [
        RobotSummary(
            robot_id="a",
            seq=1,
            stamp=1.0,
            received_at=1.0,
            nodes=1,
            links=0,
            has_grid=True,
            merged_seq=1,
            anchored=True,
            reason="root",
        ),
        RobotSummary(
            robot_id="b",
            seq=1,
            stamp=1.0,
            received_at=1.0,
            nodes=1,
            links=0,
            has_grid=True,
            merged_seq=1,
            anchored=anchored_to is not None,
            anchored_to=anchored_to,
            reason="...",
        ),
    ]
    return RobotsPublic(space="s", merged_version=1, data=rows, count=2)


def test_the_watch_sees_anchoring_losing_it_and_anchoring_again() -> None:
    watch = MergeWatch([])
    assert watch.changed(_status(None)) == ([], [])
    assert watch.changed(_status("a")) == (["b"], [])
    assert watch.changed(_status("a")) == ([], [])  # still anchored: nothing new
    assert watch.changed(_status(None)) == ([], ["b"])
    assert watch.changed(_status("a")) == (["b"], [])
