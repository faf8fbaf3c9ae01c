"""``topomerge worker``: a merge worker that claims merge jobs from the database."""

from __future__ import annotations

import signal
import threading
from typing import Annotated, Any, Literal

import typer

__all__ = ["register", "worker"]


def worker(
    db: Annotated[
        str | None,
        typer.Option(
            help="Database URL such as postgresql+psycopg://user@host/db, or a SQLite file "
            "(default: TOPOMERGE_DATABASE_URL, else TOPOMERGE_DB_PATH)."
        ),
    ] = None,
    merge_processes: Annotated[
        int | None,
        typer.Option(min=0, help="Budgeted merge processes of this worker (0: a thread)."),
    ] = None,
    lease: Annotated[
        float | None,
        typer.Option(min=0.1, help="Lease on a space's merge, s (TOPOMERGE_WORKER_LEASE_S)."),
    ] = None,
    log_format: Annotated[
        Literal["text", "json"] | None,
        typer.Option(help="Log lines as text or JSON (default: TOPOMERGE_LOG_FORMAT)."),
    ] = None,
) -> None:
    """Merge spaces for API replicas started with [bold]topomerge serve --no-worker[/bold].

    The worker claims one space at a time from the jobs table (FOR UPDATE SKIP LOCKED on
    PostgreSQL), renews its lease while it merges, stores the merged version and the
    pairwise results (which every worker reuses), and notifies the API processes. Run as
    many as there are cores to spare; a killed worker's space is merged by another once
    its lease runs out. Stops on SIGINT/SIGTERM after the current merge.

    Example: [bold]topomerge worker --db postgresql+psycopg://postgres@127.0.0.1/topomerge[/bold]
    """
    from service.fleet_worker import FleetWorker
    from service.logs import configure_logging
    from topomerge.cli.serve_cmd import build_settings

    settings, _ = build_settings(None, None, db, log_format, merge_processes)
    if lease is not None:
        settings = settings.model_copy(update={"worker_lease_s": lease})
    configure_logging(settings.log_format, settings.log_level)
    stop = threading.Event()

    def _stop(_signum: int, _frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    fleet_worker = FleetWorker(settings)
    fleet_worker.start()
    try:
        fleet_worker.run(stop)
    finally:
        fleet_worker.close()


def register(app: typer.Typer) -> None:
    """Add the command to the application."""
    app.command("worker")(worker)
