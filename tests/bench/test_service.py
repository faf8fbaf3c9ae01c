"""`topomerge bench service`: the generated maps, the freshness measure, the /metrics
figures, one tiny run."""

from __future__ import annotations

import json
import math
from pathlib import Path

from typer.testing import CliRunner

from schemas import RobotMap
from topomerge.bench.service import generate_fleet
from topomerge.bench.service.fleet import with_seq
from topomerge.bench.service.measure import freshness, percentile
from topomerge.bench.service.prometheus import sample_sum, server_quantile
from topomerge.cli.main import app

KEYS = {
    "robots",
    "requests",
    "errors",
    "post_p50_ms",
    "post_p99_ms",
    "get_p50_ms",
    "get_p99_ms",
    "freshness_p99_ms",
    "get_rps",
    "baseline_rps",
}


def test_the_fleet_posts_valid_maps_of_the_requested_size() -> None:
    fleet = generate_fleet(3, nodes=20, grid_side=80, variants=2, rng=4)
    assert len(fleet) == 3
    assert all(len(snapshots) == 2 for snapshots in fleet)
    robot_map = RobotMap.model_validate_json(with_seq(fleet[1][1], 17))
    assert robot_map.robot_id == "r01"
    assert robot_map.seq == 17
    assert len(robot_map.nodes) == 20
    assert robot_map.grid is not None
    assert (robot_map.grid.width, robot_map.grid.height) == (80, 80)
    cells = robot_map.grid.to_array()
    assert (cells == 0).any()
    assert (cells == 100).any()
    assert (cells == -1).any()
    assert robot_map.trajectory
    # the same seed gives the same maps
    assert generate_fleet(3, nodes=20, grid_side=80, variants=2, rng=4) == fleet


def test_freshness_is_the_wait_for_the_first_read_that_includes_a_post() -> None:
    acks = [(1.0, 3), (2.0, 5), (3.0, 9)]
    seen = [(0.5, 2), (1.2, 2), (1.5, 4), (2.1, 5), (2.9, 6)]
    fresh = freshness(acks, seen)
    assert fresh[0] == 500.0
    assert math.isclose(fresh[1], 100.0)
    assert fresh[2] == math.inf


def test_a_tiny_run_writes_every_key(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    result = CliRunner().invoke(
        app,
        [
            "bench",
            "service",
            "--json",
            str(out),
            "--robots",
            "2",
            "--seconds",
            "1",
            "--readers",
            "2",
        ],
    )
    assert result.exit_code == 0, result.output
    values = json.loads(out.read_text())
    assert set(values) >= KEYS
    assert values["robots"] == 2
    assert values["errors"] == 0
    assert values["posts"] >= 2
    assert values["baseline_rps"] > 0
    assert "GET rps / baseline" in result.output


def test_server_quantiles_come_from_the_latency_histogram() -> None:
    route = "/v1/spaces/{space}/map"
    lines = [
        f'topomerge_http_request_duration_seconds_bucket{{le="{le}",method="GET",'
        f'route="{route}",status="{status}"}} {count}'
        for le, status, count in [
            ("0.005", "200", 50.0),
            ("0.01", "200", 98.0),
            ("0.02", "200", 100.0),
            ("+Inf", "200", 100.0),
            ("0.005", "304", 10.0),
            ("+Inf", "304", 10.0),
            ("+Inf", "404", 500.0),  # errors are not counted
        ]
    ]
    text = "\n".join(lines) + "\n"
    assert server_quantile(text, "GET", route, 0.5) == 5.0
    assert server_quantile(text, "GET", route, 0.99) == 20.0
    assert server_quantile(text, "POST", route, 0.5) is None


def test_percentiles_are_nearest_rank_and_none_when_infinite() -> None:
    assert percentile([1.0, 2.0, 3.0, 4.0], 50) == 2.0
    assert percentile([1.0] * 99 + [math.inf], 99) == 1.0
    assert percentile([1.0] * 98 + [math.inf] * 2, 99) is None
    assert percentile([], 50) is None


def test_metric_figures_come_from_a_real_exposition() -> None:
    from prometheus_client import CollectorRegistry, Counter, Histogram, generate_latest

    registry = CollectorRegistry()
    merges = Counter("topomerge_merges", "merges", ["outcome"], registry=registry)
    merges.labels(outcome="merged").inc(3)
    merges.labels(outcome="failed").inc()
    requests = Histogram(
        "topomerge_http_request_duration_seconds",
        "requests",
        ["method", "route", "status"],
        buckets=(0.005, 0.01, 0.02),
        registry=registry,
    )
    route = "/v1/spaces/{space}/map"
    for seconds in (0.004, 0.004, 0.008, 0.015):
        requests.labels(method="GET", route=route, status="200").observe(seconds)
    requests.labels(method="GET", route=route, status="500").observe(1.0)
    text = generate_latest(registry).decode()
    assert sample_sum(text, "topomerge_merges_total", outcome="merged") == 3.0
    assert sample_sum(text, "topomerge_merges_total") == 4.0
    assert sample_sum(text, "topomerge_merges_total", outcome="busy") is None
    assert server_quantile(text, "GET", route, 0.5) == 5.0
    assert server_quantile(text, "GET", route, 0.99) == 20.0


def test_fleet_maps_use_the_synthetic_building_kinds_and_stay_connected() -> None:
    fleet = generate_fleet(2, nodes=30, grid_side=100, variants=1, rng=7)
    for snapshots in fleet:
        robot_map = RobotMap.model_validate_json(snapshots[0])
        kinds = {node.kind for node in robot_map.nodes}
        assert kinds <= {"corner", "t_junction", "x_junction", "dead_end"}
        assert len(robot_map.links) >= len(robot_map.nodes) - 1  # a connected part
        # the trajectory starts at the start landmark and walks along the links
        first = robot_map.trajectory[0]
        assert (first.x, first.y) == (robot_map.nodes[0].x, robot_map.nodes[0].y)
