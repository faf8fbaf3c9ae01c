"""Helpers the behaviours share: degrees and a fast angle wrap."""

from __future__ import annotations

import math

from schemas import normalize_angle

__all__: list[str] = []

_DEG = math.pi / 180.0


def _wrap(angle: float) -> float:
    """:func:`schemas.normalize_angle`, with a fast path for angles already in range."""
    if -math.pi < angle <= math.pi:
        return angle
    return normalize_angle(angle)
