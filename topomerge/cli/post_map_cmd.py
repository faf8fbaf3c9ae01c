"""``topomerge post-map``: post a ROS map_server map (map.yaml + image) as a grid-only robot map."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from topomerge.cli.errors import TopomergeError

__all__ = ["MapFileError", "post_map", "register"]


class MapFileError(TopomergeError):
    """The map_server files cannot be read (the message says which and why)."""


def post_map(
    map_yaml: Annotated[
        Path, typer.Argument(help="map_server YAML (its image path is relative to it).")
    ],
    server: Annotated[str, typer.Option(help="Service base URL, e.g. http://localhost:8000.")],
    robot_id: Annotated[str, typer.Option("--robot", help="Robot id in the space.")],
    space: Annotated[str, typer.Option(help="Space the map is posted to.")] = "default",
    token: Annotated[str | None, typer.Option(help="Bearer token for the service.")] = None,
    frame_id: Annotated[str, typer.Option(help="Name of the map's frame.")] = "map",
) -> None:
    """Post a map_server map (slam_toolbox, gmapping, map_saver) as a grid-only RobotMap.

    The service derives the map's topology from the grid. Each post takes the seq after
    the one the service has stored for the robot, so posting an updated map replaces the
    previous one.

    Example: [bold]topomerge post-map maps/floor1.yaml --server http://localhost:8000
    --space lab --robot r1[/bold]
    """
    from rich.console import Console

    from robots.client import MapClient
    from robots.replay_runner import grid_only_map
    from schemas.ros_map import RosMapError, read_ros_map

    console = Console(stderr=True)
    try:
        grid = read_ros_map(map_yaml)
    except RosMapError as exc:
        raise MapFileError(f"{map_yaml}: {exc}") from exc
    with MapClient(server, space, token=token) as client:
        stored = client.stored_seq(robot_id)
        seq = 0 if stored is None else stored + 1
        robot_map = grid_only_map(robot_id, seq, grid, frame_id=frame_id)
        result = client.post_map(robot_map)
    known = int((grid.to_array() >= 0).sum())
    console.print(
        f"posted {map_yaml} as {robot_id!r} seq {result.body.get('seq', seq)} in space "
        f"{space!r}: {grid.width} x {grid.height} cells at {grid.resolution:g} m "
        f"({known} known); merged_version {result.body.get('merged_version', '?')}"
        + (" (already stored)" if result.body.get("duplicate") else "")
    )


def register(app: typer.Typer) -> None:
    """Add the command to the application."""
    app.command("post-map")(post_map)
