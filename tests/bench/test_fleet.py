"""`topomerge bench fleet` at a tiny size on PostgreSQL: every key of its JSON, and the
fault part loses no acknowledged post."""

from __future__ import annotations

import os

import pytest

from topomerge.bench.fleet import run_fleet

PG_ENV = "TOPOMERGE_TEST_DATABASE_URL"


@pytest.mark.postgres
def test_a_tiny_fleet_run_reports_every_figure_and_loses_nothing() -> None:
    pg_url = os.environ.get(PG_ENV)
    if not pg_url:
        pytest.skip(f"{PG_ENV} is not set (e.g. postgresql+psycopg://postgres@127.0.0.1/test)")
    values = run_fleet(
        pg_url, spaces=2, robots=3, big_robots=3, big_posts=2, seconds=4.0, interval=2.0
    )
    assert set(values["spaces_50x10"]) >= {"errors", "post_p99_ms", "get_p99_ms"}
    assert values["spaces_50x10"]["posts"] > 0
    assert values["fault"]["acknowledged_posts"] > 0
    assert values["fault"]["lost_posts"] == 0
    assert values["fault"]["stuck_spaces"] == 0
    robots_100 = values["robots_100"]
    assert robots_100["merge_after_post_ms_median"] is not None
    assert robots_100["freshness_p99_ms"] is not None
    assert "contention_ratio_get_p99" in values


@pytest.mark.postgres
def test_big_only_runs_just_the_big_space() -> None:
    pg_url = os.environ.get(PG_ENV)
    if not pg_url:
        pytest.skip(f"{PG_ENV} is not set (e.g. postgresql+psycopg://postgres@127.0.0.1/test)")
    values = run_fleet(pg_url, robots=3, big_robots=3, big_posts=2, big_only=True)
    assert "spaces_50x10" not in values
    assert "fault" not in values
    assert values["robots_100"]["robots"] == 3
    assert len(values["robots_100"]["merge_after_post_ms"]) == 2
    assert len(values["load_average_start"]) == 3


def test_a_big_space_beyond_the_robot_limit_is_refused_before_posting() -> None:
    from schemas import MAX_ROBOTS_PER_SPACE

    with pytest.raises(ValueError, match=str(MAX_ROBOTS_PER_SPACE)):
        run_fleet(
            "postgresql+psycopg://unused@127.0.0.1:1/none",
            big_robots=MAX_ROBOTS_PER_SPACE + 1,
            big_only=True,
        )
