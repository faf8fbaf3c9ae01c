"""Figures from the service's /metrics text, read with ``prometheus_client.parser``."""

from __future__ import annotations

import math
from collections.abc import Iterator

from prometheus_client.parser import text_string_to_metric_families
from prometheus_client.samples import Sample

__all__ = ["sample_sum", "server_quantile"]

_REQUEST_BUCKETS = "topomerge_http_request_duration_seconds_bucket"


def _samples(text: str, name: str) -> Iterator[Sample]:
    for family in text_string_to_metric_families(text):
        for sample in family.samples:
            if sample.name == name:
                yield sample


def sample_sum(text: str, name: str, **labels: str) -> float | None:
    """Sum of the samples called ``name`` whose labels include ``labels``; None if none.

    Parameters
    ----------
    text : str
        A Prometheus text exposition.
    name : str
        Sample name as exposed (``topomerge_merges_total``, ``..._seconds_sum``).
    **labels : str
        Label values a sample must have.
    """
    values = [
        s.value
        for s in _samples(text, name)
        if all(s.labels.get(key) == value for key, value in labels.items())
    ]
    return float(sum(values)) if values else None


def server_quantile(text: str, method: str, route: str, q: float) -> float | None:
    """Upper bound (ms) of the histogram bucket holding the ``q`` quantile of the
    service's own request-duration metric (2xx answers, the whole run); None without
    any such answer."""
    buckets: dict[float, float] = {}
    for s in _samples(text, _REQUEST_BUCKETS):
        labels = s.labels
        status = labels.get("status", "")
        if labels.get("method") != method or labels.get("route") != route:
            continue
        if len(status) != 3 or not status.startswith("2"):
            continue
        edge = float(labels["le"])  # "+Inf" reads as inf
        buckets[edge] = buckets.get(edge, 0.0) + s.value
    if not buckets or buckets.get(math.inf, 0.0) == 0.0:
        return None
    total = buckets[math.inf]
    for edge in sorted(buckets):
        if buckets[edge] >= q * total:
            return 1000.0 * edge
    return None  # pragma: no cover - the +Inf bucket holds everything
