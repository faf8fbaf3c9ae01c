"""``topomerge demo``: simulated robots explore a building; the service anchors and merges them."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

__all__ = ["DEFAULT_MINUTES", "demo", "register"]

DEFAULT_MINUTES = 10.0
"""Simulated minutes of the default run (fits 60 s of wall time on 2 cores, README)."""


def demo(
    world: Annotated[
        str,
        typer.Option(
            help="A shipped world (hospital, office_loop, maze, corridor_grid) or a "
            "world file (.json, .png/.pgm floor plan)."
        ),
    ] = "hospital",
    robots: Annotated[int, typer.Option(min=2, max=10, help="How many robots explore.")] = 2,
    seed: Annotated[int, typer.Option(help="Seeds sensors, odometry and exploration.")] = 1,
    minutes: Annotated[
        float, typer.Option(min=0.1, help="Simulated exploration time, minutes.")
    ] = DEFAULT_MINUTES,
    server: Annotated[
        str | None,
        typer.Option(
            help="Use this running service (e.g. http://127.0.0.1:8000) instead of "
            "starting one in this process."
        ),
    ] = None,
    space: Annotated[
        str | None,
        typer.Option(
            help="Space to post to (default: the world's name; on --server a fresh "
            "'<world>-<time>' name)."
        ),
    ] = None,
    token: Annotated[
        str | None,
        typer.Option(
            envvar="TOPOMERGE_TOKEN",
            help="Bearer token for a service with tokens; "
            "it posts for every robot, so an admin token.",
        ),
    ] = None,
    post_every: Annotated[
        float, typer.Option(min=0.5, help="Simulated seconds between two posts of one robot.")
    ] = 10.0,
    out: Annotated[Path, typer.Option(help="Folder for the pictures and map files.")] = Path("out"),
) -> None:
    """Simulated robots explore a building and post their maps; the service merges them.

    By default two sonar robots explore the hospital, one from each wing, neither knowing
    where the other started (Dedeoglu et al. 1999 §4.1); they post their maps as they go, and the
    service anchors one to the other as soon as the evidence is strong enough.

    Starts the service in this process (SQLite in a temporary folder, a free port on
    127.0.0.1) unless --server is given; shows simulated time, nodes and links per robot
    and the merge status; prints the anchoring landmarks and the estimated against the
    true relative pose when the robots are anchored; writes each robot's map, the merged
    overlay, the overlay on the true floor plan, merged.json and map.yaml/map.pgm to --out.

    Example: [bold]topomerge demo[/bold]

    Example: [bold]topomerge demo --robots 4 --minutes 12 --seed 3 --out out/four[/bold]

    Example: [bold]topomerge demo --server http://127.0.0.1:8000[/bold]
    """
    from topomerge.demo import DemoConfig, run_demo

    config = DemoConfig(
        world=world,
        robots=robots,
        seed=seed,
        minutes=minutes,
        server=server,
        out=out,
        space=space,
        token=token,
        post_every=post_every,
    )
    run_demo(config)


def register(app: typer.Typer) -> None:
    """Add the command to the application."""
    app.command("demo")(demo)
