"""PostgreSQL LISTEN in a thread: wakes an API process when a worker stored a merge."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

import psycopg
from sqlalchemy.engine import make_url

__all__ = ["NOTIFY_CHANNEL", "MergeListener"]

NOTIFY_CHANNEL = "topomerge_merged"
"""PostgreSQL channel a worker notifies ('space:version') after storing a merged version
(API processes also poll, so a missed notice only delays the event by a poll)."""

_log = logging.getLogger("service")
_RECONNECT_S = 2.0


class MergeListener:
    """``LISTEN channel`` on its own autocommit connection; calls ``on_notice(payload)``
    from its thread for every notification (and reconnects after a failure).

    A missed notification costs nothing but latency: the API also polls.

    Parameters
    ----------
    url : str
        The SQLAlchemy URL of the PostgreSQL database (``postgresql+psycopg://...``).
    channel : str
    on_notice : callable
        Called with each notification's payload.
    """

    def __init__(self, url: str, channel: str, on_notice: Callable[[str], None]) -> None:
        self._conninfo = (
            make_url(url).set(drivername="postgresql").render_as_string(hide_password=False)
        )
        self._channel = channel
        self._on_notice = on_notice
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pg-listen", daemon=True)
        self.listening = threading.Event()
        """Set once LISTEN is in effect."""

    def start(self) -> None:
        """Start listening in the background."""
        self._thread.start()

    def stop(self) -> None:
        """Stop after at most about a second."""
        self._stop.set()
        self._thread.join(5.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                with psycopg.connect(self._conninfo, autocommit=True, connect_timeout=5) as conn:
                    conn.execute(f'LISTEN "{self._channel}"')
                    self.listening.set()
                    while not self._stop.is_set():
                        for notice in conn.notifies(timeout=1.0):
                            self._on_notice(notice.payload)
            except Exception as exc:
                self.listening.clear()
                _log.warning("LISTEN %s failed (%s); polling only for now", self._channel, exc)
                self._stop.wait(_RECONNECT_S)
