"""What the merge benchmarks count as correct, and the small statistics they report."""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable

from schemas.geometry import pose_error as planar_pose_error

__all__ = [
    "MIN_SHARED",
    "ROTATION_TOLERANCE_DEG",
    "TRANSLATION_TOLERANCE_M",
    "median",
    "pose_error",
    "rate",
    "within_tolerance",
]

TRANSLATION_TOLERANCE_M = 0.5  # BENCHMARKS.md: a merge is correct within 0.5 m ...
ROTATION_TOLERANCE_DEG = 3.0  # ... and 3 degrees of the oracle alignment
MIN_SHARED = 4  # an overlapping pair or run shares at least four true landmarks


def pose_error(
    est: tuple[float, float, float], ref: tuple[float, float, float]
) -> tuple[float, float]:
    """Translation (m) and absolute rotation (degrees) between two planar poses."""
    translation, rotation = planar_pose_error(est, ref)
    return translation, math.degrees(rotation)


def within_tolerance(translation_m: float, rotation_deg: float) -> bool:
    """Whether a pose error is within the benchmarks' 0.5 m and 3 degrees."""
    return translation_m <= TRANSLATION_TOLERANCE_M and rotation_deg <= ROTATION_TOLERANCE_DEG


def rate(num: int, den: int) -> float | None:
    """``num / den`` to four places, None for an empty denominator."""
    return round(num / den, 4) if den else None


def median(values: Iterable[float | None]) -> float | None:
    """Median of the values that are not None, to four places; None when there are none."""
    kept = [v for v in values if v is not None]
    return round(statistics.median(kept), 4) if kept else None
