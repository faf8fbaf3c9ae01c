"""The processes the benchmark runs: the service under test and the bare ceiling endpoint."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["BASELINE_FACTORY", "Server", "baseline_app", "start_server"]

BASELINE_FACTORY = "topomerge.bench.service.processes:baseline_app"
"""The uvicorn ``--factory`` target of :func:`baseline_app`."""
_LISTENING = re.compile(r"Uvicorn running on http://127\.0\.0\.1:(\d+)")


def baseline_app() -> Any:
    """The ceiling: a bare FastAPI endpoint serving the bytes in $TOPOMERGE_BENCH_PAYLOAD
    (``uvicorn --factory topomerge.bench.service.processes:baseline_app``)."""
    from fastapi import FastAPI, Response

    payload = Path(os.environ["TOPOMERGE_BENCH_PAYLOAD"]).read_bytes()
    app = FastAPI()

    @app.get("/map")
    def get_map() -> Response:
        return Response(payload, media_type="application/json")

    return app


@dataclass
class Server:
    """A server process started in its own session, its log and its address."""

    process: subprocess.Popen[bytes]
    log_path: Path
    base_url: str = ""

    def wait(self, timeout: float = 90.0) -> None:
        deadline = time.monotonic() + timeout
        while True:
            text = self.log_path.read_text(errors="replace")
            match = _LISTENING.search(text)
            if match:
                self.base_url = f"http://127.0.0.1:{match.group(1)}"
                return
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the benchmark server did not start:\n{text[-2000:]}")
            time.sleep(0.05)

    def stop(self) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(15.0)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(5.0)


def start_server(command: list[str], log_path: Path, env: dict[str, str]) -> Server:
    """Start ``command`` (a uvicorn server on port 0) and wait until it says its port."""
    with log_path.open("wb") as log:
        process = subprocess.Popen(
            command,
            stdout=log,
            stderr=subprocess.STDOUT,
            env={**os.environ, **env},
            start_new_session=True,
        )
    server = Server(process, log_path)
    try:
        server.wait()
    except BaseException:
        server.stop()
        raise
    return server
