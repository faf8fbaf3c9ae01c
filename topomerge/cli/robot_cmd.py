"""``topomerge robot``: simulate one sonar robot, map on line, and post its map to a service."""

from __future__ import annotations

import time
from typing import Annotated

import typer

from schemas.common import is_slug

__all__ = ["register", "robot"]


def robot(
    world: Annotated[str, typer.Option(help="Shipped world name or a .json/.png/.pgm path.")],
    robot_id: Annotated[str, typer.Option("--id", help="Robot id in the space (a-z, 0-9, -_).")],
    server: Annotated[str, typer.Option(help="Service base URL, e.g. http://localhost:8000.")],
    start: Annotated[
        str | None, typer.Option(help="Start pose name of the world (its first when omitted).")
    ] = None,
    space: Annotated[str, typer.Option(help="Space the map is posted to.")] = "default",
    speedup: Annotated[
        float,
        typer.Option(help="Simulated seconds per wall second; 0 runs as fast as possible."),
    ] = 1.0,
    minutes: Annotated[float, typer.Option(help="Simulated minutes to run.")] = 10.0,
    seed: Annotated[int, typer.Option(help="Seed of the robot's noise and choices.")] = 0,
    token: Annotated[str | None, typer.Option(help="Bearer token for the service.")] = None,
    no_compass: Annotated[
        bool, typer.Option("--no-compass", help="No compass: an odometry-referenced map.")
    ] = False,
    period: Annotated[float, typer.Option(help="Simulated seconds between posts.")] = 5.0,
    sonar: Annotated[
        str, typer.Option(help="Sonar ring preset: pioneer16, pioneer_at, ring16, ring24.")
    ] = "pioneer16",
) -> None:
    """Simulate a robot exploring a world and post its map every few simulated seconds.

    Each post is a full RobotMap snapshot with an increasing seq, so a failed post loses
    nothing; connection errors and 5xx answers are retried with back-off.

    Example: [bold]topomerge robot --world hospital --start west --id r1
    --server http://localhost:8000 --speedup 20[/bold]
    """
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from robots.client import MapClient, ServiceUnavailableError, SnapshotPoster
    from robots.mapper import MapperConfig, RobotMapper
    from robots.simulation import RobotConfig, SimulatedRobot
    from robots.world_json import load_world

    if minutes <= 0 or period <= 0 or speedup < 0:
        raise typer.BadParameter("--minutes and --period must be > 0 and --speedup >= 0")
    if not is_slug(robot_id):
        raise typer.BadParameter(
            f"--id {robot_id!r}: use 1-64 lower-case letters, digits, '-' or '_', "
            "starting with a letter or digit"
        )
    console = Console(stderr=True)
    the_world = load_world(world)
    config = RobotConfig(compass=None) if no_compass else RobotConfig()
    sim = SimulatedRobot(the_world, start, sonar=sonar, config=config, rng=seed)
    mapper = RobotMapper(robot_id, MapperConfig(use_compass=not no_compass))
    failures: list[str] = []

    def failed(exc: ServiceUnavailableError) -> None:
        failures.append(str(exc))
        console.print(f"[yellow]post failed, the next snapshot carries everything: {exc}")

    seconds = minutes * 60.0
    with MapClient(server, space, token=token) as client:
        poster = SnapshotPoster(client, mapper.snapshot, period=period, on_error=failed)
        wall0 = time.perf_counter()
        columns = (
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.fields[status]}"),
            TimeRemainingColumn(),
        )
        with Progress(*columns, console=console) as bar:
            task = bar.add_task(f"{robot_id} in {the_world.name}", total=seconds, status="")
            for frame in sim.run(seconds):
                mapper.process(frame)
                result = poster.maybe_post(frame.t)
                if result is not None:
                    bar.update(
                        task,
                        status=(
                            f"seq {poster.seq - 1}: {len(mapper.topo.nodes)} nodes, "
                            f"{len(mapper.topo.links)} links, "
                            f"merged v{result.body.get('merged_version', '?')}"
                        ),
                    )
                bar.update(task, completed=frame.t)
                if speedup > 0:
                    ahead = frame.t / speedup - (time.perf_counter() - wall0)
                    if ahead > 0:
                        time.sleep(ahead)
            poster.post_now(sim.t)
    raw, corrected, distance = mapper.truth.position_errors()
    console.print(
        f"{robot_id}: {distance:.0f} m driven, {len(mapper.topo.nodes)} nodes, "
        f"{poster.posted} posts ({poster.failed} failed); odometry error raw {raw:.2f} m, "
        f"corrected {corrected:.2f} m"
    )


def register(app: typer.Typer) -> None:
    """Add the command to the application."""
    app.command("robot")(robot)
