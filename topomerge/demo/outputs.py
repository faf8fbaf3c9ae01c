"""The demo's files: each robot's map, the merged overlay, the overlay on the floor plan,
merged.json, the ROS map files and the summary figures."""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robots.world import World
from schemas import MergedMap, OccupancyGrid, Pose2D, RobotMap
from service.render import render_overlay, render_robot_map, robot_colour

__all__ = ["FLOORPLAN_RESOLUTION", "write_outputs", "write_summary"]

FLOORPLAN_RESOLUTION = 0.1
"""Cell size of the true floor plan drawn under the merged map, metres."""


def _pose(xyt: NDArray[np.float64]) -> Pose2D:
    return Pose2D(x=float(xyt[0]), y=float(xyt[1]), theta=float(xyt[2]))


def write_outputs(
    out: Path,
    world: World,
    maps: Sequence[RobotMap],
    world_from_map: Mapping[str, NDArray[np.float64]],
    merged: MergedMap,
    merged_json: bytes,
    grid: OccupancyGrid | None,
    ros_zip: bytes | None,
) -> list[tuple[Path, str]]:
    """Write every file of a run under ``out`` (created when missing).

    Parameters
    ----------
    out : Path
    world : World
        For the true floor plan.
    maps : sequence of RobotMap
        Each robot's last snapshot, in its own frame.
    world_from_map : mapping of str to ndarray of shape (3,)
        True pose of each robot's map frame in the world (scoring only): the merged frame
        is the root robot's frame, so the root's pose places the merged map on the plan.
    merged : MergedMap
        As served by GET /map; ``merged_json`` its bytes.
    grid : OccupancyGrid or None
        The merged grid (GET /map/grid).
    ros_zip : bytes or None
        GET /map/ros.zip; its map.yaml and map.pgm are extracted.

    Returns
    -------
    list of (Path, str)
        Each file written and what it shows.
    """
    out.mkdir(parents=True, exist_ok=True)
    written: list[tuple[Path, str]] = []
    # colours as in the overlay: the i-th robot in id order gets the i-th palette colour
    order = {rid: i for i, rid in enumerate(sorted(m.robot_id for m in maps))}
    for robot_map in sorted(maps, key=lambda m: m.robot_id):
        path = out / f"{robot_map.robot_id}_map.png"
        colour = robot_colour(order[robot_map.robot_id])
        render_robot_map(robot_map, colour=colour).save(path)
        written.append((path, f"{robot_map.robot_id}'s own map, in its own frame"))

    path = out / "overlay.png"
    render_overlay(merged, grid, maps).save(path)
    written.append(
        (path, "merged map; anchoring landmarks circled (after Dedeoglu et al. 1999, Fig. 12)")
    )

    root = merged.components[0].root_robot_id if merged.components else None
    if root is not None and root in world_from_map:
        plan = world.true_occupancy(FLOORPLAN_RESOLUTION)
        path = out / "floorplan.png"
        # the topological map and paths on the plan, as Dedeoglu et al. 1999 Fig. 13 (without the
        # merged
        # grid, which would hide the true walls; overlay.png has it)
        render_overlay(
            merged, None, maps, frame_pose=_pose(world_from_map[root]), background=plan
        ).save(path)
        written.append(
            (path, "merged map on the true floor plan (after Dedeoglu et al. 1999 Fig. 13)")
        )

    path = out / "merged.json"
    path.write_bytes(merged_json)
    written.append((path, f"the merged map, version {merged.version} (MergedMap JSON)"))

    if ros_zip is not None:
        with zipfile.ZipFile(io.BytesIO(ros_zip)) as archive:
            for name in archive.namelist():
                target = out / Path(name).name
                target.write_bytes(archive.read(name))
                written.append((target, "ROS map_server file of the merged grid"))

    return written


def write_summary(out: Path, summary: Mapping[str, Any]) -> Path:
    """Write the figures of the closing tables as ``out/summary.json``."""
    path = out / "summary.json"
    path.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path
