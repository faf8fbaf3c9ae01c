"""Fixtures of the service tests: settings on a temporary SQLite file, a started test
client, robot-map builders, an engine double that also returns a grid, and PostgreSQL
schemas that isolate each test."""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import uvicorn
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text

import merging
import service.merge_job
from schemas import OccupancyGrid, Pose2D
from service.main import create_app
from service.settings import Settings

PG_ENV = "TOPOMERGE_TEST_DATABASE_URL"
REPO = Path(__file__).resolve().parents[2]

ROBOT_TOKEN = "robot-r1-token-0123456789"
ROBOT2_TOKEN = "robot-r2-token-0123456789"
ADMIN_TOKEN = "admin-token-0123456789abcdef"
READER_TOKEN = "reader-token-0123456789abcd"


def _make_map(
    robot_id: str = "r1",
    seq: int = 1,
    *,
    nodes: int = 3,
    grid: bool = True,
    trajectory: bool = True,
    offset: float = 0.0,
    rng: int = 0,
) -> dict[str, Any]:
    """A small valid RobotMap as a JSON-ready dict: a corridor of ``nodes`` landmarks."""
    gen = np.random.default_rng(rng)
    xs = np.cumsum(gen.uniform(1.5, 3.0, size=nodes)) + offset
    node_list = []
    for i, x in enumerate(xs):
        kind = "dead_end" if i in (0, nodes - 1) else "corner"
        node_list.append({"id": f"n{i}", "kind": kind, "x": float(x), "y": 0.0, "exits": [0.0]})
    links = [
        {
            "source": f"n{i}",
            "target": f"n{i + 1}",
            "length": float(xs[i + 1] - xs[i]),
            "bearing": 0.0,
        }
        for i in range(nodes - 1)
    ]
    body: dict[str, Any] = {
        "robot_id": robot_id,
        "seq": seq,
        "stamp": float(seq),
        "heading_reference": "compass",
        "nodes": node_list,
        "links": links,
    }
    if grid:
        cells = np.full((20, 40), -1, dtype=np.int8)
        cells[8:12, :] = 0
        cells[7, :] = 100
        cells[12, :] = 100
        body["grid"] = OccupancyGrid.from_array(
            cells, 0.25, Pose2D(x=offset - 1.0, y=-2.5)
        ).model_dump(mode="json")
    if trajectory:
        body["trajectory"] = [
            {"t": float(t), "x": float(offset + 0.5 * t), "y": 0.0, "theta": 0.0} for t in range(8)
        ]
    return body


@pytest.fixture
def make_map() -> Callable[..., dict[str, Any]]:
    """``make_map(robot_id="r1", seq=1, *, nodes=3, grid=True, trajectory=True, offset=0)``:
    a small valid RobotMap as a JSON-ready dict (a corridor of ``nodes`` landmarks)."""
    return _make_map


@pytest.fixture
def wait_merged() -> Callable[..., Any]:
    """``wait_merged(client, space, version)``: GET /map until its version is >= version."""
    return _wait_merged


@pytest.fixture
def tokens() -> dict[str, str]:
    """Tokens the auth tests configure."""
    return {
        "robot": ROBOT_TOKEN,
        "robot2": ROBOT2_TOKEN,
        "admin": ADMIN_TOKEN,
        "reader": READER_TOKEN,
    }


@pytest.fixture
def repo_root() -> Path:
    """The repository root."""
    return REPO


@pytest.fixture
def settings_factory(tmp_path: Path) -> Callable[..., Settings]:
    """Settings on a fresh SQLite file, merging in a thread with short delays."""

    def build(**overrides: Any) -> Settings:
        values: dict[str, Any] = {
            "db_path": tmp_path / "topomerge.db",
            "merge_processes": 0,
            "merge_debounce_s": 0.01,
            "poll_interval_s": 0.05,
            "sse_heartbeat_s": 0.2,
        }
        values.update(overrides)
        return Settings(**values)

    return build


@pytest.fixture
def client_factory(
    settings_factory: Callable[..., Settings],
) -> Iterator[Callable[..., TestClient]]:
    """Start apps (lifespan included) with the given setting overrides."""
    opened: list[TestClient] = []

    def start(**overrides: Any) -> TestClient:
        # a loopback client and Host: an app without tokens serves nothing else
        client = TestClient(
            create_app(settings_factory(**overrides)),
            base_url="http://127.0.0.1",
            client=("127.0.0.1", 50000),
        )
        client.__enter__()
        opened.append(client)
        return client

    yield start
    for client in reversed(opened):
        client.__exit__(None, None, None)


@pytest.fixture
def client(client_factory: Callable[..., TestClient]) -> TestClient:
    """A started service without tokens."""
    return client_factory()


def _wait_merged(
    client: Any, space: str, version: int, timeout: float = 10.0, headers: Any = None
) -> Any:
    """GET the merged map until its version is >= ``version``; returns the response."""
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        last = client.get(f"/v1/spaces/{space}/map", headers=headers)
        if last.status_code == 200 and int(last.headers["x-merged-version"]) >= version:
            return last
        time.sleep(0.02)
    raise AssertionError(f"merged version {version} of {space!r} not served; last: {last}")


def _double_engine(
    maps: Any,
    *,
    anchored: bool,
    version: int = 0,
    stamp: float = 0.0,
) -> merging.MergeResult:
    """A deterministic stand-in for merging.merge_maps, so these tests check the service
    and not the engine (which has its own tests and benchmarks).

    ``anchored=False``: every robot is its own component (the root of component 0 is the
    first robot by id). ``anchored=True``: every robot is in component 0, robot i at
    x = 10 i, yaw 0.1 i, and node n1 of each is an anchor. The merged grid is the first
    robot's grid.
    """
    from schemas import Component, MergedMap, MergedNode, NodeRef, RobotStatus

    ordered = sorted(maps, key=lambda m: m.robot_id)
    poses = {
        m.robot_id: Pose2D(x=10.0 * i, y=0.0, theta=0.1 * i) if anchored else Pose2D()
        for i, m in enumerate(ordered)
    }
    robots, nodes, components = [], [], []
    for i, m in enumerate(ordered):
        component = 0 if anchored else i
        root = i == 0 or not anchored
        robots.append(
            RobotStatus(
                robot_id=m.robot_id,
                seq=m.seq,
                component=component,
                anchored=component == 0,
                pose=poses[m.robot_id],
                confidence=1.0 if root else 0.9,
                anchored_to=None if root else ordered[0].robot_id,
                reason="root of its component" if root else "3 anchors",
            )
        )
        if root:
            components.append(
                Component(
                    index=component,
                    frame_id="merged" if component == 0 else f"merged/{component}",
                    root_robot_id=m.robot_id,
                    robot_ids=[r.robot_id for r in ordered] if anchored else [m.robot_id],
                )
            )
        pose = poses[m.robot_id]
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        for node in m.nodes:
            nodes.append(
                MergedNode(
                    id=f"{m.robot_id}/{node.id}",
                    component=component,
                    kind=node.kind,
                    x=pose.x + c * node.x - s * node.y,
                    y=pose.y + s * node.x + c * node.y,
                    detections=node.detections,
                    visits=node.visits,
                    anchor=anchored and node.id == "n1",
                    provenance=[NodeRef(robot_id=m.robot_id, node_id=node.id)],
                )
            )
    merged = MergedMap(
        version=version, stamp=stamp, robots=robots, components=components, nodes=nodes
    )
    grid = ordered[0].grid if ordered else None
    return merging.MergeResult(merged=merged, grid=grid, poses=poses)


def _separate_engine(
    maps: Any, *, version: int = 0, stamp: float = 0.0, **_ignored: Any
) -> merging.MergeResult:
    return _double_engine(maps, anchored=False, version=version, stamp=stamp)


def _anchoring_engine(
    maps: Any, *, version: int = 0, stamp: float = 0.0, **_ignored: Any
) -> merging.MergeResult:
    return _double_engine(maps, anchored=True, version=version, stamp=stamp)


@pytest.fixture(autouse=True)
def separate_engine(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    """By default merges use the engine double (every robot its own component, the first
    robot's grid as the merged grid); a test that asks for ``real_engine`` gets
    merging.merge_maps itself."""
    if "real_engine" not in request.fixturenames:
        monkeypatch.setattr(service.merge_job, "merge_maps", _separate_engine)


@pytest.fixture
def real_engine() -> None:
    """Merge with the real merging.merge_maps (in-process)."""


@pytest.fixture
def anchored_engine(monkeypatch: pytest.MonkeyPatch) -> None:
    """Merge with the engine double that anchors every robot (robot i at x = 10 i, yaw
    0.1 i; node n1 of each an anchor)."""
    monkeypatch.setattr(service.merge_job, "merge_maps", _anchoring_engine)


@pytest.fixture
def pg_url() -> str:
    """The PostgreSQL test URL, or skip."""
    url = os.environ.get(PG_ENV)
    if not url:
        pytest.skip(f"{PG_ENV} is not set (e.g. postgresql+psycopg://postgres@127.0.0.1/test)")
    return url


@pytest.fixture
def pg_schema(pg_url: str) -> Iterator[str]:
    """A fresh PostgreSQL schema for one test, dropped afterwards."""
    name = f"tm_test_{os.getpid()}_{uuid.uuid4().hex[:8]}"
    yield name
    engine = create_engine(pg_url)
    with engine.begin() as conn:
        conn.execute(text(f'DROP SCHEMA IF EXISTS "{name}" CASCADE'))
    engine.dispose()


@pytest.fixture
def serve_in_thread(settings_factory: Callable[..., Settings]) -> Iterator[Callable[..., str]]:
    """Run the app on a real uvicorn server (free port, a thread of this process); the
    function returns the base URL. Engine doubles patched in this process apply."""
    running: list[tuple[uvicorn.Server, threading.Thread]] = []

    def start(**overrides: Any) -> str:
        app = create_app(settings_factory(**overrides))
        config = uvicorn.Config(
            app,
            host="127.0.0.1",
            port=0,
            log_config=None,
            access_log=False,
            lifespan="on",
            timeout_graceful_shutdown=1,
        )
        server = uvicorn.Server(config)
        thread = threading.Thread(target=server.run, daemon=True)
        thread.start()
        deadline = time.monotonic() + 15.0
        while not server.started:
            if time.monotonic() > deadline or not thread.is_alive():
                raise RuntimeError("the test server did not start")
            time.sleep(0.01)
        running.append((server, thread))
        port = server.servers[0].sockets[0].getsockname()[1]
        return f"http://127.0.0.1:{port}"

    yield start
    for server, thread in reversed(running):
        server.should_exit = True
        thread.join(10.0)


@dataclass
class ServiceProcess:
    """A `topomerge serve` subprocess (its own process group)."""

    process: subprocess.Popen[bytes]
    base_url: str
    log_path: Path

    def wait_ready(self, timeout: float = 60.0) -> ServiceProcess:
        """Wait for the listening line and a 200 from /readyz; returns self."""
        deadline = time.monotonic() + timeout
        while not self.base_url:
            match = _LISTENING.search(self.log())
            if match:
                self.base_url = f"http://127.0.0.1:{match.group(1)}"
                break
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the service did not start:\n{self.log()}")
            time.sleep(0.05)
        while httpx.get(f"{self.base_url}/readyz", timeout=5.0).status_code != 200:
            if time.monotonic() > deadline:
                raise RuntimeError(f"the service is not ready:\n{self.log()}")
            time.sleep(0.05)
        return self

    def kill9(self) -> None:
        """kill -9 the service and its merge workers (the whole process group)."""
        os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait(10.0)

    def stop(self) -> None:
        """SIGTERM, then SIGKILL after 10 s."""
        if self.process.poll() is not None:
            return
        os.killpg(self.process.pid, signal.SIGTERM)
        try:
            self.process.wait(10.0)
        except subprocess.TimeoutExpired:
            self.kill9()

    def log(self) -> str:
        """What it printed so far."""
        return self.log_path.read_text(encoding="utf-8", errors="replace")


_LISTENING = re.compile(r"Uvicorn running on http://127\.0\.0\.1:(\d+)")


@pytest.fixture
def spawn_service(tmp_path: Path) -> Iterator[Callable[..., ServiceProcess]]:
    """Start `topomerge serve --port 0 --db DB` subprocesses (``wait=False``: call
    ``wait_ready()`` yourself); each is stopped afterwards."""
    started: list[ServiceProcess] = []

    def spawn(db: str, *, wait: bool = True, **env: str) -> ServiceProcess:
        log_path = tmp_path / f"service-{len(started)}.log"
        environment = {
            **os.environ,
            "TOPOMERGE_MERGE_DEBOUNCE_S": "0.02",
            "TOPOMERGE_POLL_INTERVAL_S": "0.1",
            "TOPOMERGE_MERGE_PROCESSES": "0",
            **env,
        }
        with log_path.open("wb") as log:
            process = subprocess.Popen(
                [sys.executable, "-m", "topomerge.cli.main", "serve", "--port", "0", "--db", db],
                stdout=log,
                stderr=subprocess.STDOUT,
                env=environment,
                cwd=tmp_path,
                start_new_session=True,
            )
        proc = ServiceProcess(process, "", log_path)
        started.append(proc)
        return proc.wait_ready() if wait else proc

    yield spawn
    for running in reversed(started):
        running.stop()
