"""``topomerge replay``: map recorded robots (a CARMEN log or a ROS bag) and post their maps."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

__all__ = ["register", "replay"]


def _topic_list(values: list[str] | None) -> list[str] | None:
    """``--topics /a/scan,/a/odom --topics /b/scan`` -> the topics named."""
    if not values:
        return None
    return [t.strip() for value in values for t in value.split(",") if t.strip()]


def replay(
    source: Annotated[
        Path,
        typer.Argument(help="A CARMEN log, a ROS 1 .bag, or a ROS 2 bag folder (sqlite3, MCAP)."),
    ],
    server: Annotated[str, typer.Option(help="Service base URL, e.g. http://localhost:8000.")],
    space: Annotated[str, typer.Option(help="Space the maps are posted to.")] = "default",
    robots: Annotated[
        int | None,
        typer.Option(
            help="Split a one-robot recording into this many robots (disjoint time windows)."
        ),
    ] = None,
    topics: Annotated[
        list[str] | None,
        typer.Option(
            help="Bag topics to replay (LaserScan, Odometry, /tf, OccupancyGrid), "
            "comma-separated or repeated; by default every namespace with a scan or a map."
        ),
    ] = None,
    speedup: Annotated[
        float,
        typer.Option(
            help="Seconds of each robot's time per wall second (time-window robots run side "
            "by side); 0 runs as fast as it can."
        ),
    ] = 0.0,
    period: Annotated[float, typer.Option(help="Robot seconds between posted snapshots.")] = 10.0,
    robot_prefix: Annotated[
        str | None,
        typer.Option(help="Robot id of a log or of top-level topics (default: the file name)."),
    ] = None,
    max_range: Annotated[
        float, typer.Option(help="Laser readings beyond this are 'no echo', metres.")
    ] = 8.0,
    token: Annotated[str | None, typer.Option(help="Bearer token for the service.")] = None,
) -> None:
    """Replay recorded robots through the mapper and post their maps as they grow.

    Laser scans with their raw odometry are mapped on line, as a live robot would; an
    OccupancyGrid topic is posted as a grid-only map as it updates. Namespaced topics
    (/robot1/scan, /robot2/scan) are several robots; [bold]--robots N[/bold] makes N
    robots of one recording, each starting in its own frame. Snapshot seqs come from the
    replay, so running it again skips what the service already stored.

    Example: [bold]topomerge replay ../shared/data/logs/intel.gfs.log --robots 2
    --server http://localhost:8000 --space intel[/bold]
    """
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
    from rich.table import Table

    from robots.client import MapClient
    from robots.replay_runner import RobotReplay, open_replay, run_replay

    if speedup < 0 or period <= 0 or max_range <= 0:
        raise typer.BadParameter("--speedup must be >= 0, --period and --max-range > 0")
    console = Console(stderr=True)
    plan = open_replay(
        source,
        robots=robots,
        topics=_topic_list(topics),
        prefix=robot_prefix,
        max_range=max_range,
    )
    ids = ", ".join(f"{s.robot_id} ({s.source})" for s in plan.streams)
    console.print(f"{plan.description}: {len(plan.streams)} robot(s): {ids}")
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[status]}"),
        TimeRemainingColumn(),
    )
    wall0 = time.perf_counter()
    with (
        MapClient(server, space, token=token) as client,
        Progress(*columns, console=console) as bar,
    ):
        task = bar.add_task("replay", total=max(plan.duration, 1e-9), status="")

        def progress(clock: float, robot: RobotReplay) -> None:
            bar.update(
                task,
                completed=min(clock, plan.duration),
                status=f"{robot.robot_id}: {robot.frames + robot.grids} in, "
                f"{robot.posted} posted, {robot.skipped} already stored",
            )

        results = run_replay(plan, client, period=period, speedup=speedup, progress=progress)
        bar.update(task, completed=plan.duration)
    wall = time.perf_counter() - wall0
    table = Table(title=f"replay of {source.name} into space {space!r}")
    for name in ("robot", "from", "frames", "grids", "posted", "skipped", "failed", "last seq"):
        table.add_column(name, justify="left" if name in ("robot", "from") else "right")
    table.add_column("nodes/links", justify="right")
    table.add_column("merged v", justify="right")
    for r in results:
        table.add_row(
            r.robot_id,
            r.source,
            str(r.frames),
            str(r.grids),
            str(r.posted),
            str(r.skipped),
            str(r.failed),
            "-" if r.last_seq is None else str(r.last_seq),
            f"{r.nodes}/{r.links}",
            "-" if r.merged_version is None else str(r.merged_version),
        )
    Console().print(table)
    console.print(
        f"{plan.recorded:.0f} s of recording ({plan.duration:.0f} s of replay clock, the "
        f"robots side by side) in {wall:.1f} s wall: {plan.recorded / max(wall, 1e-9):.0f} "
        "recorded seconds per wall second"
    )
    for r in results:
        for error in r.errors[:3]:
            console.print(f"[yellow]{r.robot_id}: post failed, a later one carried it: {error}")


def register(app: typer.Typer) -> None:
    """Add the command to the application."""
    app.command("replay")(replay)
