"""``topomerge serve``: run the map-merging HTTP service (uvicorn)."""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Annotated, Any, Literal

import typer

__all__ = ["build_settings", "register", "serve"]

_log = logging.getLogger("topomerge.serve")


def build_settings(
    host: str | None = None,
    port: int | None = None,
    db: str | None = None,
    log_format: str | None = None,
    merge_processes: int | None = None,
) -> tuple[Any, list[str]]:
    """Settings from ``TOPOMERGE_*`` with the command-line options on top.

    ``db`` is a SQLAlchemy URL when it contains ``://`` (PostgreSQL), else a SQLite
    file path. With no token configured, a non-loopback ``host`` is replaced by
    127.0.0.1, so that an open API is not on the network.

    Returns
    -------
    settings : service.settings.Settings
    warnings : list of str
        What was changed and why, for the log.
    """
    from service.settings import Settings, is_loopback

    overrides: dict[str, Any] = {}
    if host is not None:
        overrides["host"] = host
    if port is not None:
        overrides["port"] = port
    if db is not None:
        if "://" in db:
            overrides["database_url"] = db
        else:
            overrides["db_path"] = Path(db)
            overrides["database_url"] = None
    if log_format is not None:
        overrides["log_format"] = log_format
    if merge_processes is not None:
        overrides["merge_processes"] = merge_processes
    settings = Settings(**overrides)
    warnings = []
    if not settings.auth_enabled and not is_loopback(settings.host):
        warnings.append(
            "no tokens configured (TOPOMERGE_ADMIN_TOKENS / TOPOMERGE_ROBOT_TOKENS): "
            f"binding to 127.0.0.1 instead of {settings.host} so that the open API is not "
            "on the network"
        )
        settings = settings.model_copy(update={"host": "127.0.0.1"})
    return settings, warnings


def _export_environment(settings: Any) -> None:
    """Hand the settings to worker processes, which read them from the environment."""
    names = ("database_url", "db_path", "host", "port", "log_format", "merge_processes")
    for name in (*names, "merge_in_api"):
        value = getattr(settings, name)
        key = f"TOPOMERGE_{name.upper()}"
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = str(value)


def serve(
    host: Annotated[
        str | None, typer.Option(help="Address to bind (default: TOPOMERGE_HOST or 127.0.0.1).")
    ] = None,
    port: Annotated[
        int | None,
        typer.Option(help="Port (default: TOPOMERGE_PORT or 8000); 0 picks a free one."),
    ] = None,
    db: Annotated[
        str | None,
        typer.Option(
            help="SQLite file, or a database URL such as postgresql+psycopg://user@host/db "
            "(default: TOPOMERGE_DATABASE_URL, else TOPOMERGE_DB_PATH or ./topomerge.db)."
        ),
    ] = None,
    workers: Annotated[
        int, typer.Option(min=1, help="Service processes on this port (use PostgreSQL for >1).")
    ] = 1,
    merge_processes: Annotated[
        int | None,
        typer.Option(min=0, help="Merge worker processes per service process (0: a thread)."),
    ] = None,
    log_format: Annotated[
        Literal["text", "json"] | None,
        typer.Option(help="Log lines as text or JSON (default: TOPOMERGE_LOG_FORMAT)."),
    ] = None,
    worker: Annotated[
        bool,
        typer.Option(
            "--worker/--no-worker",
            help="Merge in this process (default); --no-worker for API-only replicas, with "
            "`topomerge worker` processes merging.",
        ),
    ] = True,
) -> None:
    """Run the map-merging service (API under /v1, docs at /docs, viewer at /).

    Robots post their maps; a background worker per space merges them; readers get the
    merged map, grid, pictures and ROS files. Every other setting comes from
    TOPOMERGE_* environment variables (see the README).

    Example: [bold]topomerge serve --port 8000 --db maps.db[/bold]

    Example: [bold]TOPOMERGE_ADMIN_TOKENS=... topomerge serve --host 0.0.0.0 --db
    postgresql+psycopg://postgres@127.0.0.1/topomerge --workers 2[/bold]
    """
    import uvicorn

    from service.logs import configure_logging
    from service.main import create_app

    settings, warnings = build_settings(host, port, db, log_format, merge_processes)
    if not worker:
        settings = settings.model_copy(update={"merge_in_api": False})
    configure_logging(settings.log_format, settings.log_level)
    for warning in warnings:
        _log.warning(warning)
    common: dict[str, Any] = {
        "host": settings.host,
        "port": settings.port,
        "log_config": None,
        "access_log": False,
        "timeout_graceful_shutdown": 3,
        "server_header": False,
    }
    if workers > 1:
        _export_environment(settings)
        uvicorn.run("service.main:serve_app", factory=True, workers=workers, **common)
    else:
        uvicorn.run(create_app(settings), **common)


def register(app: typer.Typer) -> None:
    """Add the command to the application."""
    app.command("serve")(serve)
