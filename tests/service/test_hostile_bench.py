"""topomerge bench abuse: the probes run against a real service and report what they saw."""

from __future__ import annotations

import pytest

from topomerge.bench import abuse


def test_freshness_is_measured_from_each_answer_to_the_first_read_including_it() -> None:
    normal = abuse._Normal("http://127.0.0.1:9")
    normal.acks = [(1.0, 3), (2.0, 5), (9.0, 7)]
    normal.seen = [(1.1, 2), (1.2, 3), (2.5, 4), (2.6, 6)]
    fresh = normal.freshness(0.0, 5.0)
    assert fresh == pytest.approx([200.0, 600.0])
    assert abuse._p99([5.0]) == 5.0
    assert abuse._p99([]) is None


def test_an_unknown_probe_is_refused() -> None:
    with pytest.raises(Exception, match="unknown probes"):
        abuse.run_benchmark(["no_such_probe"])


@pytest.mark.slow
def test_a_quick_probe_reports_status_freshness_and_usage() -> None:
    values = abuse.run_benchmark(
        ["no_content_type", "foreign_host"], baseline_seconds=6.0, probe_seconds=2.0
    )
    rows = {row["probe"]: row for row in values["probes"]}
    assert rows["no_content_type"]["statuses"] == [415]
    assert rows["foreign_host"]["statuses"] == [403, 403]
    for row in rows.values():
        assert row["ok"] is True
        assert row["peak_rss_mib"] > 0
        assert row["cpu_seconds"] >= 0
        assert row["baseline_freshness_p99_ms"] is not None
