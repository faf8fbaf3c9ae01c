"""The motion command every behaviour produces."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Command"]


@dataclass(frozen=True)
class Command:
    """A motion command: forward speed (m/s) and yaw rate (rad/s, counter-clockwise)."""

    v: float
    omega: float
