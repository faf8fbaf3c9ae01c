"""Fixtures of the command-line tests: a real service on a free port (a thread of this
process, SQLite in a temporary folder, merging in a thread)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from topomerge.demo.local_service import LocalService


@pytest.fixture(scope="module")
def service_url() -> Iterator[str]:
    """Base URL of a topomerge service on 127.0.0.1."""
    with LocalService(merge_processes=0) as service:
        yield service.url
