"""Wall time per engine step for the profiling scripts: wraps module functions in place."""

from __future__ import annotations

import functools
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

STEPS: dict[str, list[float]] = defaultdict(list)
"""Seconds of every call of each wrapped step, by label (cleared by the caller)."""


def timed(module: Any, name: str, label: str) -> None:
    """Replace ``module.name`` by a wrapper that appends each call's wall time, s, to
    ``STEPS[label]``; a no-op when the module has no such function (the engine before or
    after a change)."""
    if not hasattr(module, name):
        return
    original: Callable[..., Any] = getattr(module, name)

    @functools.wraps(original)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            STEPS[label].append(time.perf_counter() - t0)

    setattr(module, name, wrapper)
