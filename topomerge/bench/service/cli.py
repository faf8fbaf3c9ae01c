"""``topomerge bench service``: the command, its JSON and its table."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from topomerge.bench.service.measure import (
    TARGET_FRESHNESS_P99_MS,
    TARGET_GET_P99_MS,
    TARGET_GET_RPS_SHARE,
    TARGET_POST_P99_MS,
    run_benchmark,
)

__all__ = ["command"]


def _pair(values: dict[str, Any], prefix: str) -> str:
    low, high = values[f"{prefix}_p50_ms"], values[f"{prefix}_p99_ms"]
    return "-" if low is None or high is None else f"{low:.1f} / {high:.1f}"


def _row(table: Any, name: str, value: Any, target: str = "", met: bool | None = None) -> None:
    shown = f"{value:,.1f}" if isinstance(value, float) else str(value)
    verdict = "" if met is None else ("[green]met[/green]" if met else "[red]not met[/red]")
    table.add_row(name, shown, target, verdict)


def command(
    json_out: Annotated[Path, typer.Option("--json", help="Write the figures here.")] = Path(
        "out/bench_service.json"
    ),
    robots: Annotated[int, typer.Option(min=1, help="Robots posting at 1 Hz.")] = 20,
    seconds: Annotated[float, typer.Option(min=1.0, help="Measured phase, seconds.")] = 30.0,
    readers: Annotated[int, typer.Option(min=1, help="Readers of GET /map.")] = 4,
    reader_hz: Annotated[
        float, typer.Option(min=0.0, help="Each reader's polls per second while measuring.")
    ] = 20.0,
    db: Annotated[
        str | None, typer.Option(help="Database URL (default: a fresh SQLite file).")
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of the generated building.")] = 0,
) -> None:
    """The service under load: robots post maps at 1 Hz while readers poll the merged map.

    Each robot posts 60-landmark maps with 400x400 grids. Latency and freshness are
    measured with readers polling at --reader-hz; then throughput with readers back to
    back (robots still posting), and, as the ceiling, a bare FastAPI endpoint serving the
    same bytes to the same readers.

    Example: [bold]topomerge bench service --json out/bench_service.json --robots 20
    --seconds 30[/bold]
    """
    from rich.console import Console
    from rich.table import Table

    result = run_benchmark(
        robots=robots, seconds=seconds, readers=readers, reader_hz=reader_hz, db=db, seed=seed
    )
    v = result.values
    json_out.parent.mkdir(parents=True, exist_ok=True)
    json_out.write_text(json.dumps(v, indent=2) + "\n", encoding="utf-8")
    table = Table(
        title=f"topomerge bench service: {v['robots']} robots at 1 Hz, {readers} readers "
        f"at {reader_hz:g} Hz, {seconds:g} s"
    )
    for column in ("figure", "value", "target", ""):
        table.add_column(column)

    warm = f"{v['warmup_seconds']:.1f} s" + ("" if v["warmup_complete"] else " (timed out)")
    _row(table, "first merge of every robot (warm-up)", warm)
    left = len(v["robots_left_out"])
    _row(table, "robots anchored / left out (last merged map)", f"{v['robots_anchored']} / {left}")
    _row(table, "requests", v["requests"])
    _row(table, "errors", v["errors"], "0", v["errors"] == 0)
    for label, key, bound in (
        ("POST", "post", TARGET_POST_P99_MS),
        ("GET", "get", TARGET_GET_P99_MS),
        ("freshness", "freshness", TARGET_FRESHNESS_P99_MS),
    ):
        p99 = v[f"{key}_p99_ms"]
        _row(table, f"{label} p50 ms", v[f"{key}_p50_ms"])
        _row(table, f"{label} p99 ms", p99, f"<= {bound:g}", p99 is not None and p99 <= bound)
    _row(table, "bare endpoint GET p50 / p99 ms", _pair(v, "baseline_get"))
    _row(table, "GET rps (back to back)", v["get_rps"])
    _row(table, "GET p99 ms (back to back)", v["saturated_get_p99_ms"])
    _row(table, "baseline rps", v["baseline_rps"])
    share = v["get_rps_share_of_baseline"]
    _row(
        table,
        "GET rps / baseline",
        share,
        f">= {TARGET_GET_RPS_SHARE:g}",
        share is not None and share >= TARGET_GET_RPS_SHARE,
    )
    _row(
        table,
        "server-side POST / GET p99 ms (bucket)",
        f"<= {v['server_post_p99_ms_at_most']} / <= {v['server_get_p99_ms_at_most']}",
    )
    _row(table, "merges", v["merges"])
    _row(table, "merge mean ms", v["merge_mean_ms"])
    _row(table, "posts never seen merged", v["unobserved_posts"])
    Console().print(table)
    typer.echo(f"wrote {json_out}")
