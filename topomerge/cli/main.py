"""Builds the ``topomerge`` typer application from one module per command."""

from __future__ import annotations

import signal
import sys
from types import FrameType

import typer

from topomerge.bench import abuse as bench_abuse
from topomerge.bench import fleet as bench_fleet
from topomerge.bench import landmarks as bench_landmarks
from topomerge.bench import merge_e2e, merge_grids, merge_synthetic
from topomerge.bench import replay as bench_replay
from topomerge.bench import service as bench_service
from topomerge.bench import topology as bench_topology
from topomerge.cli import demo_cmd, errors, export_cmd, robot_cmd, schema_cmd, serve_cmd
from topomerge.cli.post_map_cmd import register as register_post_map
from topomerge.cli.replay_cmd import register as register_replay
from topomerge.cli.worker_cmd import register as register_worker

__all__ = ["app", "bench_app", "main"]

app = typer.Typer(
    name="topomerge",
    help="Multi-robot map merging: robots post maps, the service anchors and fuses them.",
    no_args_is_help=True,
    rich_markup_mode="rich",
    pretty_exceptions_enable=False,
)
bench_app = typer.Typer(
    help="Benchmarks that write JSON and print a table (see BENCHMARKS.md).",
    no_args_is_help=True,
)
app.add_typer(bench_app, name="bench")


def _exit_on_sigterm(signum: int, frame: FrameType | None) -> None:
    raise SystemExit(128 + signum)


@bench_app.callback()
def _bench_setup() -> None:
    # A benchmark stopped by SIGTERM (timeout, kill) exits through its finally blocks,
    # which stop the servers and workers it started, instead of leaving them running.
    signal.signal(signal.SIGTERM, _exit_on_sigterm)


for command_module in (schema_cmd, serve_cmd, robot_cmd, demo_cmd, export_cmd):
    command_module.register(app)
register_worker(app)  # merge workers apart from the API processes
register_post_map(app)  # real robots' data: a ROS map_server map
register_replay(app)  # real robots' data: CARMEN logs and ROS bags

# Benchmark modules are light at import time: each imports its work when it runs.
bench_app.command("merge-synthetic")(merge_synthetic.command)
bench_app.command("merge")(merge_e2e.command)
bench_app.command("merge-grids")(merge_grids.command)
bench_app.command("landmarks")(bench_landmarks.command)
bench_app.command("service")(bench_service.command)
bench_app.command("topology")(bench_topology.command)
bench_app.command("replay")(bench_replay.command)
bench_app.command("abuse")(bench_abuse.command)
bench_app.command("fleet")(bench_fleet.command)


def main() -> None:
    """Entry point of the console script: project errors become one line and exit code 1."""
    try:
        app()
    except errors.handled_errors() as exc:
        typer.secho(f"error: {exc}", err=True, fg=typer.colors.RED)
        sys.exit(1)


if __name__ == "__main__":  # pragma: no cover
    main()
