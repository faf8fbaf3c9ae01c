"""A benchmark stopped by SIGTERM runs its clean-up: no server or worker left behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

SCRIPT = textwrap.dedent(
    """
    import subprocess, sys, time
    from topomerge.cli.main import _bench_setup

    _bench_setup()  # what every `topomerge bench ...` runs first
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    print(child.pid, flush=True)
    try:
        time.sleep(120)
    finally:  # as the benchmarks stop the servers and workers they started
        child.kill()
        child.wait()
    """
)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_sigterm_exits_through_the_finally_blocks() -> None:
    bench = subprocess.Popen([sys.executable, "-c", SCRIPT], stdout=subprocess.PIPE, text=True)
    assert bench.stdout is not None
    child = int(bench.stdout.readline())
    assert _alive(child)
    bench.send_signal(signal.SIGTERM)
    assert bench.wait(timeout=30) == 128 + signal.SIGTERM
    deadline = time.monotonic() + 10
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(child), "the benchmark's child outlived it"


def test_every_bench_command_installs_the_handler(monkeypatch: pytest.MonkeyPatch) -> None:
    from typer.testing import CliRunner

    from topomerge.cli.main import _exit_on_sigterm, app

    installed: list[object] = []
    monkeypatch.setattr(signal, "signal", lambda signum, handler: installed.append(handler))
    # the group's callback runs before any of its commands (even before --help)
    result = CliRunner().invoke(app, ["bench", "merge-synthetic", "--help"])
    assert result.exit_code == 0, result.output
    assert installed == [_exit_on_sigterm]
    installed.clear()
    result = CliRunner().invoke(app, ["serve", "--help"])  # not a benchmark: left alone
    assert result.exit_code == 0, result.output
    assert installed == []
