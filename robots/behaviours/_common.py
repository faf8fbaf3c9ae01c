"""Helpers the behaviours share: degrees."""

from __future__ import annotations

import math

__all__: list[str] = []

_DEG = math.pi / 180.0
