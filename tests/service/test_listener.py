"""LISTEN/NOTIFY between merge workers and API processes on PostgreSQL."""

from __future__ import annotations

import threading
import uuid

import pytest
from sqlalchemy import create_engine, text

from service.listener import MergeListener


@pytest.mark.postgres
def test_a_notification_reaches_the_listener(pg_url: str) -> None:
    channel = f"tm_test_{uuid.uuid4().hex[:8]}"  # apart from parallel runs
    got: list[str] = []
    arrived = threading.Event()

    def on_notice(payload: str) -> None:
        got.append(payload)
        arrived.set()

    listener = MergeListener(pg_url, channel, on_notice)
    listener.start()
    engine = create_engine(pg_url)
    try:
        assert listener.listening.wait(20.0)
        with engine.begin() as conn:
            conn.execute(text("SELECT pg_notify(:c, 'lab:7')"), {"c": channel})
        assert arrived.wait(20.0)
        assert got == ["lab:7"]
    finally:
        listener.stop()
        engine.dispose()


def test_an_unreachable_database_leaves_the_listener_retrying() -> None:
    listener = MergeListener("postgresql+psycopg://nobody@127.0.0.1:1/none", "c", print)
    listener.start()
    try:
        assert not listener.listening.wait(0.5)
    finally:
        listener.stop()
