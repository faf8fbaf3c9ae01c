"""Prometheus metrics of one service process (its own registry, not the global one)."""

from __future__ import annotations

from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    generate_latest,
)

__all__ = ["CONTENT_TYPE_LATEST", "ServiceMetrics"]

_LATENCY_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.02, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
_MERGE_BUCKETS = (0.001, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 30.0)


class ServiceMetrics:
    """The metrics /metrics exposes.

    Attributes
    ----------
    requests : Histogram
        ``topomerge_http_request_duration_seconds{method, route, status}``; ``route`` is
        the path template (``/v1/spaces/{space}/map``), 'unmatched' for unknown paths.
    posts : Counter
        ``topomerge_map_posts_total{outcome}``: stored, duplicate, rejected.
    merges : Counter
        ``topomerge_merges_total{outcome}``: merged, failed, unchanged, busy, overran,
        continued (stopped at its soft deadline with the pairs so far kept, to go on),
        refused (robots left out before the merge: their grids' estimate is over the
        memory ceiling; the merge goes on without them).
    merge_seconds : Histogram
        ``topomerge_merge_duration_seconds``: time in merge_maps (parsing excluded).
    merge_total_seconds : Histogram
        ``topomerge_merge_job_duration_seconds``: load, parse, merge and store.
    robots : Gauge
        ``topomerge_robots{space}``: robots with a stored map.
    merged_version : Gauge
        ``topomerge_merged_version{space}``: the latest merged version seen.
    """

    def __init__(self) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        self.requests = Histogram(
            "topomerge_http_request_duration_seconds",
            "HTTP request latency by method, route template and status.",
            ["method", "route", "status"],
            buckets=_LATENCY_BUCKETS,
            registry=self.registry,
        )
        self.posts = Counter(
            "topomerge_map_posts_total",
            "Robot map posts by outcome.",
            ["outcome"],
            registry=self.registry,
        )
        self.merges = Counter(
            "topomerge_merges_total",
            "Merge attempts by outcome.",
            ["outcome"],
            registry=self.registry,
        )
        self.merge_seconds = Histogram(
            "topomerge_merge_duration_seconds",
            "Time spent in merging.merge_maps per merge.",
            buckets=_MERGE_BUCKETS,
            registry=self.registry,
        )
        self.merge_total_seconds = Histogram(
            "topomerge_merge_job_duration_seconds",
            "Time of a whole merge job: load, parse, merge, store.",
            buckets=_MERGE_BUCKETS,
            registry=self.registry,
        )
        self.robots = Gauge(
            "topomerge_robots",
            "Robots with a stored map, per space.",
            ["space"],
            registry=self.registry,
        )
        self.merged_version = Gauge(
            "topomerge_merged_version",
            "Latest merged version seen, per space.",
            ["space"],
            registry=self.registry,
        )

    def render(self) -> bytes:
        """The Prometheus text exposition of every metric."""
        return generate_latest(self.registry)
