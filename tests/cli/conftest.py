"""Fixtures of the command-line tests: those of tests/service/conftest.py (a service in a
thread of this process, robot-map builders, the engine double), loaded from that file
so that both suites share one copy), and a real service on a free port (a thread of this
process, SQLite in a temporary folder, merging in a thread)."""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from topomerge.demo.local_service import LocalService

_SERVICE_CONFTEST = Path(__file__).resolve().parents[1] / "service" / "conftest.py"
_spec = importlib.util.spec_from_file_location("_service_test_fixtures", _SERVICE_CONFTEST)
assert _spec is not None
assert _spec.loader is not None
_fixtures = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = _fixtures  # dataclasses look their module up
_spec.loader.exec_module(_fixtures)

make_map = _fixtures.make_map
wait_merged = _fixtures.wait_merged
tokens = _fixtures.tokens
settings_factory = _fixtures.settings_factory
serve_in_thread = _fixtures.serve_in_thread
separate_engine = _fixtures.separate_engine


@pytest.fixture(scope="module")
def service_url() -> Iterator[str]:
    """Base URL of a topomerge service on 127.0.0.1."""
    with LocalService(merge_processes=0) as service:
        yield service.url
