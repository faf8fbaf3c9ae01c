"""The viewer page in headless Chromium: the demo's two robots, and a fleet of up to 100
robots (as many as a space may hold)
(pan and zoom on the drawn map, layers, the robot list, node provenance, tokens)."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import uvicorn

import merging
import service.merge_job
from schemas import (
    MAX_ROBOTS_PER_SPACE,
    Component,
    MergedLink,
    MergedMap,
    MergedNode,
    NodeRef,
    OccupancyGrid,
    Pose2D,
    ReasonCode,
    RobotMap,
    RobotStatus,
)
from service.main import create_app
from service.settings import Settings

CHROMIUM = Path("/usr/bin/chromium")
# the machine's network is closed: no first-run, sync, component or field-trial traffic
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
SHOTS = Path(__file__).resolve().parents[2] / "out" / "viewer"
"""Screenshots of the fleet case land here (out/ is not committed), for a person to look at."""

pytestmark = pytest.mark.browser


def _playwright() -> Any:
    if not CHROMIUM.exists():
        pytest.skip(f"no browser: {CHROMIUM} is not installed (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:  # pragma: no cover - playwright is a dev dependency
        pytest.skip(f"playwright is not installed: {exc}")
    return sync_playwright


def _launch(p: Any) -> Any:
    return p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)


def test_viewer_draws_the_demo_map_and_lists_its_robots(service_url: str, posted_demo: Any) -> None:
    sync_playwright = _playwright()
    space = posted_demo.result.space
    merged = httpx.get(f"{service_url}/v1/spaces/{space}/map", timeout=30.0).json()
    regions = httpx.get(f"{service_url}/v1/spaces/{space}/map/regions.png", timeout=60.0)
    with sync_playwright() as p:
        browser = _launch(p)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            errors: list[str] = []
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.goto(f"{service_url}/?space={space}", wait_until="domcontentloaded")
            page.wait_for_function(
                f"document.querySelector('#map').dataset.version === '{merged['version']}'"
                " && document.querySelector('#map').dataset.grid === 'yes'",
                timeout=20_000,
            )
            page.wait_for_selector("#robots tbody.robot", timeout=20_000)
            rows = page.eval_on_selector_all(
                "#robots tbody.robot", "rows => rows.map(r => r.dataset.robotId)"
            )
            drawn = page.eval_on_selector("#map", "c => Number(c.dataset.drawnNodes)")
            empty_hidden = page.eval_on_selector("#map-empty", "e => e.hidden")
            status = page.text_content("#status")
            page.check("#layers input[data-layer=regions]")
            page.wait_for_function(
                "document.querySelector('#map').dataset.regions === 'yes'"
                " || !document.querySelector('#map-note').hidden",
                timeout=60_000,
            )
            drew_regions = page.eval_on_selector("#map", "c => c.dataset.regions")
            note = page.text_content("#map-note")
        finally:
            browser.close()
    assert sorted(rows) == ["east", "west"]
    component0 = [n for n in merged["nodes"] if n["component"] == 0]
    assert drawn == len(component0)
    assert empty_hidden
    assert status == "live"
    # the regions layer is the service's picture when it has one, else its reason in words
    assert (drew_regions == "yes") == (regions.status_code == 200), note
    assert errors == []


# --- a fleet: up to 100 robots on a lattice of overlapping 6 x 6 landmark patches ---

FLEET = min(100, MAX_ROBOTS_PER_SPACE)
COLUMNS = 10
SIDE = 6  # landmarks per patch side
SPACING = 4.0  # m between landmarks
PITCH = (SIDE - 1) * SPACING  # m between robots: neighbours share one row or column
SEPARATE = {"r013", "r027", "r041", "r052"}  # not anchored: own components
UNMERGED = {f"r{i:03d}" for i in range(FLEET - 3, FLEET)}  # posted, left out of the merge
READ_TOKEN = "viewer-read-token-0123456789"
ADMIN_TOKEN = "viewer-admin-token-0123456789"


def _robot_id(i: int) -> str:
    return f"r{i:03d}"


def _patch_map(robot_id: str, seq: int = 1) -> dict[str, Any]:
    """A robot's map: a SIDE x SIDE lattice of landmarks joined by corridors, own frame."""
    nodes, links = [], []
    for row in range(SIDE):
        for col in range(SIDE):
            exits = (col < SIDE - 1) + (col > 0) + (row < SIDE - 1) + (row > 0)
            kind = {2: "corner", 3: "t_junction", 4: "x_junction"}.get(exits, "dead_end")
            nodes.append(
                {
                    "id": f"n{row}_{col}",
                    "kind": kind,
                    "x": col * SPACING,
                    "y": row * SPACING,
                    "exits": [],
                }
            )
            if col < SIDE - 1:
                links.append(
                    {
                        "source": f"n{row}_{col}",
                        "target": f"n{row}_{col + 1}",
                        "length": SPACING,
                        "bearing": 0.0,
                    }
                )
            if row < SIDE - 1:
                links.append(
                    {
                        "source": f"n{row}_{col}",
                        "target": f"n{row + 1}_{col}",
                        "length": SPACING,
                        "bearing": math.pi / 2,
                    }
                )
    # its path: along each row of landmarks in turn, back and forth
    path = [
        (col if row % 2 == 0 else SIDE - 1 - col, row) for row in range(SIDE) for col in range(SIDE)
    ]
    trajectory = [
        {
            "t": float(t),
            "x": c * SPACING,
            "y": r * SPACING,
            "theta": 0.0 if r % 2 == 0 else math.pi,
        }
        for t, (c, r) in enumerate(path)
    ]
    return {
        "robot_id": robot_id,
        "seq": seq,
        "stamp": float(seq),
        "heading_reference": "compass",
        "nodes": nodes,
        "links": links,
        "trajectory": trajectory,
    }


def _fleet_grid(columns: int, rows: int, resolution: float = 0.2) -> OccupancyGrid:
    """Corridors along the landmark lattice, walls beside them, unknown inside the blocks."""
    margin = 2.0
    width = round((columns * PITCH + 2 * margin) / resolution)
    height = round((rows * PITCH + 2 * margin) / resolution)
    x = (np.arange(width) + 0.5) * resolution - margin
    y = (np.arange(height) + 0.5) * resolution - margin
    dx = np.abs((x + SPACING / 2) % SPACING - SPACING / 2)[None, :]
    dy = np.abs((y + SPACING / 2) % SPACING - SPACING / 2)[:, None]
    inside = ((x >= -1.0) & (x <= columns * PITCH + 1.0))[None, :] & (
        (y >= -1.0) & (y <= rows * PITCH + 1.0)
    )[:, None]
    free = inside & ((dx < 0.8) | (dy < 0.8))
    wall = inside & ~free & ((dx < 1.0) | (dy < 1.0))
    cells = np.full((height, width), -1, dtype=np.int8)
    cells[wall] = 100
    cells[free] = 0
    return OccupancyGrid.from_array(cells, resolution, Pose2D(x=-margin, y=-margin))


def _neighbour(i: int) -> str:
    """The robot the double says robot i was joined through: left, else below, else r000."""
    for j in (i - 1 if i % COLUMNS else -1, i - COLUMNS):
        if j >= 0 and _robot_id(j) not in SEPARATE:
            return _robot_id(j)
    return _robot_id(0)


def _fleet_engine(
    maps: Any, *, version: int = 0, stamp: float = 0.0, **_ignored: Any
) -> merging.MergeResult:
    """A deterministic stand-in for merging.merge_maps that places robot i on a lattice.

    Robots on neighbouring lattice places share a row or column of landmarks, which are
    fused (provenance of two or four robots; those on a patch corner are anchors). The
    robots in SEPARATE form their own components; those in UNMERGED are left out.
    """
    ordered = sorted((m for m in maps if m.robot_id not in UNMERGED), key=lambda m: m.robot_id)
    main = [m for m in ordered if m.robot_id not in SEPARATE]
    poses: dict[str, Pose2D] = {}
    robots: list[RobotStatus] = []
    components = [
        Component(
            index=0,
            frame_id="merged",
            root_robot_id=main[0].robot_id,
            robot_ids=[m.robot_id for m in main],
        )
    ]
    fused: dict[tuple[int, int, int], dict[str, Any]] = {}
    links: dict[tuple[str, str], dict[str, Any]] = {}
    for m in ordered:
        i = int(m.robot_id[1:])
        separate = m.robot_id in SEPARATE
        if separate:
            component = len(components)
            components.append(
                Component(
                    index=component,
                    frame_id=f"merged/{component}",
                    root_robot_id=m.robot_id,
                    robot_ids=[m.robot_id],
                )
            )
            pose = Pose2D()
        else:
            component = 0
            pose = Pose2D(x=(i % COLUMNS) * PITCH, y=(i // COLUMNS) * PITCH)
        poses[m.robot_id] = pose
        root = m.robot_id == main[0].robot_id or separate
        extra: dict[str, Any] = {}
        if separate:
            reason = "2 landmarks matched, 3 needed: not anchored yet"
            extra["reason_code"] = ReasonCode.TOO_FEW_ANCHORS
        elif root:
            reason = "root of the merged frame"
            extra["reason_code"] = ReasonCode.ROOT
        else:
            neighbour = _neighbour(i)
            reason = f"anchored to {neighbour} through {SIDE} shared landmarks"
            extra["reason_code"] = ReasonCode.ANCHORED
        robots.append(
            RobotStatus(
                robot_id=m.robot_id,
                seq=m.seq,
                component=component,
                anchored=component == 0,
                pose=pose,
                confidence=1.0 if root else round(0.6 + 0.4 * ((i * 37) % 100) / 100, 2),
                anchored_to=None if root else _neighbour(i),
                reason=reason,
                **extra,
            )
        )
        ids: dict[str, str] = {}
        for node in m.nodes:
            x, y = pose.x + node.x, pose.y + node.y
            key = (component, round(x / SPACING), round(y / SPACING))
            entry = fused.get(key)
            if entry is None:
                entry = {
                    "id": f"m{len(fused)}",
                    "component": component,
                    "kind": node.kind,
                    "x": x,
                    "y": y,
                    "provenance": [],
                }
                fused[key] = entry
            entry["provenance"].append(NodeRef(robot_id=m.robot_id, node_id=node.id))
            ids[node.id] = entry["id"]
        for link in m.links:
            pair = (ids[link.source], ids[link.target])
            merged_link = links.setdefault(
                pair, {"link": link, "component": component, "robots": []}
            )
            merged_link["robots"].append(m.robot_id)
    nodes = [
        MergedNode(
            id=e["id"],
            component=e["component"],
            kind=e["kind"],
            x=e["x"],
            y=e["y"],
            detections=len(e["provenance"]),
            visits=len(e["provenance"]),
            anchor=len(e["provenance"]) >= 4,
            provenance=e["provenance"],
        )
        for e in fused.values()
    ]
    merged_links = [
        MergedLink(
            source=source,
            target=target,
            component=v["component"],
            length=v["link"].length,
            bearing=v["link"].bearing,
            kind="corridor",
            traversals=len(v["robots"]),
            robots=v["robots"],
        )
        for (source, target), v in links.items()
    ]
    merged = MergedMap(
        version=version,
        stamp=stamp,
        robots=robots,
        components=components,
        nodes=nodes,
        links=merged_links,
    )
    rows = max(int(m.robot_id[1:]) // COLUMNS for m in main) + 1
    grid = _fleet_grid(COLUMNS, rows)
    return merging.MergeResult(merged=merged, grid=grid, poses=poses)


@contextmanager
def _serve(settings: Settings) -> Iterator[str]:
    """The app under uvicorn in a thread of this process (the engine double applies)."""
    server = uvicorn.Server(
        uvicorn.Config(
            create_app(settings),
            host="127.0.0.1",
            port=0,
            log_config=None,
            access_log=False,
            lifespan="on",
            timeout_graceful_shutdown=1,
        )
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20.0
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("the fleet service did not start")
        time.sleep(0.01)
    port = server.servers[0].sockets[0].getsockname()[1]
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(10.0)


def post_fleet(url: str, space: str, token: str | None, robots: int = FLEET) -> int:
    """Post ``robots`` patch maps and wait for the merge that includes them all; returns
    the merged version."""
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    revision = 0
    with httpx.Client(base_url=url, headers=headers, timeout=30.0) as client:
        for i in range(robots):
            body = _patch_map(_robot_id(i))
            RobotMap.model_validate(body)  # the builder makes valid maps
            answer = client.post(f"/v1/spaces/{space}/robots/{_robot_id(i)}/maps", json=body)
            assert answer.status_code == 202, answer.text
            revision = answer.json()["merged_version"]
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:
            got = client.get(f"/v1/spaces/{space}/map")
            if got.status_code == 200 and int(got.headers["x-merged-version"]) >= revision:
                return int(got.headers["x-merged-version"])
            time.sleep(0.05)
    raise AssertionError(f"the merge of version {revision} was not served")


def _settings(folder: Path, **overrides: Any) -> Settings:
    """Settings for a fleet service on SQLite in ``folder``, merging in a thread."""
    values: dict[str, Any] = {
        "db_path": folder / "fleet.db",
        "database_url": None,
        "merge_processes": 0,
        "merge_debounce_s": 0.2,
        "poll_interval_s": 0.05,
        "sse_heartbeat_s": 1.0,
        "sqlite_synchronous": "NORMAL",
        "admin_tokens": [],
        "robot_tokens": {},
        "read_tokens": [],
        "log_level": "WARNING",
    }
    values.update(overrides)
    return Settings(**values)


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, dict[str, Any]]]:
    """A service whose space 'fleet' holds FLEET robots, merged by the fleet engine double;
    yields its URL and the merged map it serves."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(service.merge_job, "merge_maps", _fleet_engine)
        with _serve(_settings(tmp_path_factory.mktemp("fleet"))) as url:
            post_fleet(url, "fleet", None)
            merged = httpx.get(f"{url}/v1/spaces/fleet/map", timeout=30.0).json()
            yield url, merged


def _open_fleet(browser: Any, url: str, width: int, height: int) -> tuple[Any, list[str]]:
    page = browser.new_page(viewport={"width": width, "height": height})
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(f"{url}/?space=fleet", wait_until="domcontentloaded")
    page.wait_for_function(
        "document.querySelector('#map').dataset.grid === 'yes'"
        f" && document.querySelectorAll('#robots tbody.robot').length === {FLEET}",
        timeout=30_000,
    )
    return page, errors


_OVERFLOW = """() => {
  const page = document.documentElement;
  const list = document.querySelector('#robots-wrap');
  const side = document.querySelector('#side');
  return {
    page: page.scrollWidth - page.clientWidth,
    list: list.scrollWidth - list.clientWidth,
    listRight: list.getBoundingClientRect().right,
    sideRight: side.getBoundingClientRect().right,
    width: window.innerWidth,
    cut: [...document.querySelectorAll('#robots tbody.robot td')]
      .filter((td) => !td.classList.contains('reason') && td.scrollWidth > td.clientWidth + 1)
      .length,
  };
}"""


@pytest.mark.parametrize(("width", "height"), [(1400, 900), (1000, 800)])
def test_fleet_list_fits_the_page_and_filters(
    fleet: tuple[str, dict[str, Any]], width: int, height: int
) -> None:
    sync_playwright = _playwright()
    url, merged = fleet
    with sync_playwright() as p:
        browser = _launch(p)
        try:
            page, errors = _open_fleet(browser, url, width, height)
            overflow = page.evaluate(_OVERFLOW)
            assert overflow["page"] == 0, overflow
            assert overflow["list"] == 0, overflow
            assert overflow["cut"] == 0, overflow  # ids, badges and figures are never clipped
            assert overflow["sideRight"] <= overflow["width"], overflow
            count = page.text_content("#robot-count")
            SHOTS.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(SHOTS / f"fleet-{width}x{height}.png"))
            page.select_option("#status-filter", "separate")
            separate = page.eval_on_selector_all(
                "#robots tbody.robot", "rows => rows.map(r => r.dataset.robotId)"
            )
            page.select_option("#status-filter", "")
            page.fill("#robot-filter", "not merged")
            unmerged = page.eval_on_selector_all(
                "#robots tbody.robot", "rows => rows.map(r => r.dataset.robotId)"
            )
            filtered_count = page.text_content("#robot-count")
            page.fill("#robot-filter", "")
            page.click("#robots th button[data-sort=robot]")  # robot id, descending now
            first = page.eval_on_selector("#robots tbody.robot", "r => r.dataset.robotId")
        finally:
            browser.close()
    anchored = sum(r["anchored"] for r in merged["robots"])
    assert count == f"{FLEET} · {anchored} anchored"
    assert sorted(separate) == sorted(SEPARATE & {_robot_id(i) for i in range(FLEET)})
    assert sorted(unmerged) == sorted(UNMERGED)
    assert filtered_count == f"{len(UNMERGED)} of {FLEET} · {anchored} anchored"
    assert first == _robot_id(FLEET - 1)
    assert errors == []


def test_fleet_map_layers_toggle_and_a_node_click_shows_its_provenance(
    fleet: tuple[str, dict[str, Any]],
) -> None:
    sync_playwright = _playwright()
    url, merged = fleet
    main = [n for n in merged["nodes"] if n["component"] == 0]
    # a landmark four robots saw (a patch corner inside the lattice), near the middle
    mid_x = (min(n["x"] for n in main) + max(n["x"] for n in main)) / 2
    mid_y = (min(n["y"] for n in main) + max(n["y"] for n in main)) / 2
    corners = [n for n in main if len(n["provenance"]) == 4]
    node = min(corners, key=lambda n: math.hypot(n["x"] - mid_x, n["y"] - mid_y))
    with sync_playwright() as p:
        browser = _launch(p)
        try:
            page, errors = _open_fleet(browser, url, 1400, 900)
            drawn = page.eval_on_selector("#map", "c => Number(c.dataset.drawnNodes)")
            before = page.eval_on_selector("#map", "c => c.toDataURL()")
            page.uncheck("#layers input[data-layer=grid]")
            page.wait_for_function("document.querySelector('#map').dataset.grid === 'no'")
            without_grid = page.eval_on_selector("#map", "c => c.toDataURL()")
            page.check("#layers input[data-layer=grid]")
            page.uncheck("#layers input[data-layer=graph]")
            page.wait_for_function("document.querySelector('#map').dataset.drawnNodes === '0'")
            page.check("#layers input[data-layer=graph]")
            # hiding one robot hides the nodes only it saw
            page.uncheck(f"#robots tbody[data-robot-id={_robot_id(0)}] input[type=checkbox]")
            page.wait_for_function(
                f"document.querySelector('#map').dataset.drawnNodes !== '{drawn}'"
            )
            one_hidden = page.eval_on_selector("#map", "c => Number(c.dataset.drawnNodes)")
            page.check(f"#robots tbody[data-robot-id={_robot_id(0)}] input[type=checkbox]")
            page.click("#zoom-in")
            page.click("#zoom-in")
            point = page.evaluate(f"window.topomergeViewer.nodeOnPage('{node['id']}')")
            page.mouse.move(point[0] - 40, point[1] - 30)  # a drag pans and selects nothing
            page.mouse.down()
            page.mouse.move(point[0] + 20, point[1] + 10, steps=4)
            page.mouse.up()
            after_drag = page.text_content("#details-body")
            point = page.evaluate(f"window.topomergeViewer.nodeOnPage('{node['id']}')")
            canvas = page.eval_on_selector("#map", "c => c.getBoundingClientRect().toJSON()")
            assert canvas["left"] < point[0] < canvas["right"], (point, canvas)
            assert canvas["top"] < point[1] < canvas["bottom"], (point, canvas)
            page.mouse.click(point[0], point[1])
            page.wait_for_selector("#provenance li")
            provenance = page.eval_on_selector_all(
                "#provenance li", "l => l.map(x => x.textContent)"
            )
            title = page.text_content("#provenance-title")
            page.screenshot(path=str(SHOTS / "fleet-node-1400x900.png"))
            page.click("#details-body button:has-text('show only these robots')")
            page.wait_for_function(
                f"document.querySelector('#map').dataset.drawnNodes !== '{drawn}'"
            )
            solo = page.eval_on_selector("#map", "c => Number(c.dataset.drawnNodes)")
            page.click("#show-listed")
            # a robot on the map: its own path, placed where the merge put its frame
            anchored = _robot_id(COLUMNS + 2)
            page.click(f"#robots tbody[data-robot-id={anchored}] .robot-name")
            page.wait_for_function("document.querySelector('#map').dataset.track !== '0'")
            track = int(page.eval_on_selector("#map", "c => c.dataset.track"))
            page.screenshot(path=str(SHOTS / "fleet-robot-1400x900.png"))
            # a robot of the list: its reason (and reason code when the service sends one)
            separate = sorted(SEPARATE)[0]
            page.click(f"#robots tbody[data-robot-id={separate}] .robot-name")
            details = page.text_content("#details-body")
        finally:
            browser.close()
    only_r000 = sum(all(ref["robot_id"] == _robot_id(0) for ref in n["provenance"]) for n in main)
    assert drawn == len(main)
    assert one_hidden == len(main) - only_r000
    assert without_grid != before
    assert "Click a node" in after_drag
    expected = [f"{ref['robot_id']} node {ref['node_id']}" for ref in node["provenance"]]
    assert [" ".join(item.split()) for item in provenance] == expected
    assert title == "fuses 4 nodes of 4 robots:"
    four = {ref["robot_id"] for ref in node["provenance"]}
    assert solo == sum(bool(four & {ref["robot_id"] for ref in n["provenance"]}) for n in main)
    assert track == SIDE * SIDE
    status = next(r for r in merged["robots"] if r["robot_id"] == separate)
    assert status["reason"] in details
    if "reason_code" in status:
        assert status["reason_code"] in details
    assert errors == []


def test_fleet_page_follows_new_merges_live(fleet: tuple[str, dict[str, Any]]) -> None:
    sync_playwright = _playwright()
    url, merged = fleet
    with sync_playwright() as p:
        browser = _launch(p)
        try:
            page, errors = _open_fleet(browser, url, 1000, 800)
            page.wait_for_function("document.querySelector('#status').textContent === 'live'")
            version = int(page.eval_on_selector("#map", "c => c.dataset.version"))
            robot = _robot_id(5)
            answer = httpx.post(
                f"{url}/v1/spaces/fleet/robots/{robot}/maps", json=_patch_map(robot, seq=2)
            )
            assert answer.status_code == 202, answer.text
            wanted = answer.json()["merged_version"]
            page.wait_for_function(
                f"Number(document.querySelector('#map').dataset.version) >= {wanted}",
                timeout=30_000,
            )
            seq = page.text_content(f"#robots tbody[data-robot-id={robot}] td.num")
            shown = page.text_content("#version")
        finally:
            browser.close()
    assert version == merged["version"]
    assert seq == "2"
    assert shown is not None
    assert shown.startswith("version ")
    assert int(shown.split()[-1]) >= wanted
    assert errors == []


def test_viewer_asks_for_a_token_and_then_shows_the_fleet(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sync_playwright = _playwright()
    monkeypatch.setattr(service.merge_job, "merge_maps", _fleet_engine)
    settings = _settings(
        tmp_path,
        admin_tokens=[ADMIN_TOKEN],
        read_tokens=[READ_TOKEN],
        require_read_token=True,
    )
    errors: list[str] = []
    with _serve(settings) as url:
        post_fleet(url, "fleet", ADMIN_TOKEN, robots=6)
        assert httpx.get(f"{url}/v1/spaces/fleet/map").status_code == 401
        with sync_playwright() as p:
            browser = _launch(p)
            try:
                page = browser.new_page(viewport={"width": 1000, "height": 800})
                page.on("pageerror", lambda exc: errors.append(str(exc)))
                page.goto(f"{url}/?space=fleet", wait_until="domcontentloaded")
                page.wait_for_selector("#token-form:not([hidden])", timeout=20_000)
                page.fill("#token", READ_TOKEN)
                page.click("#token-form button[type=submit]")
                page.wait_for_function(
                    "document.querySelector('#map').dataset.grid === 'yes'"
                    " && document.querySelectorAll('#robots tbody.robot').length === 6"
                    " && document.querySelector('#status').textContent === 'live'",
                    timeout=30_000,
                )
                form_hidden = page.eval_on_selector("#token-form", "f => f.hidden")
            finally:
                browser.close()
    assert form_hidden
    assert errors == []


def test_fleet_list_shows_reason_codes_when_the_service_sends_them(
    fleet: tuple[str, dict[str, Any]],
) -> None:
    """RobotStatus gains a ``reason_code``; until the service sends one, the page is fed a
    merged map that carries it (the service's own answer, one field added per robot)."""
    sync_playwright = _playwright()
    url, _merged = fleet
    codes = {
        _robot_id(i): "anchored" if _robot_id(i) not in SEPARATE else "too_few_anchors"
        for i in range(FLEET)
    }

    def add_codes(route: Any) -> None:
        answer = route.fetch()
        body = answer.json()
        for status in body["robots"]:
            status.setdefault("reason_code", codes[status["robot_id"]])
        route.fulfill(response=answer, json=body)

    with sync_playwright() as p:
        browser = _launch(p)
        try:
            page = browser.new_page(viewport={"width": 1000, "height": 800})
            errors: list[str] = []
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.route("**/v1/spaces/fleet/map", add_codes)
            page.goto(f"{url}/?space=fleet", wait_until="domcontentloaded")
            page.wait_for_function(
                f"document.querySelectorAll('#robots tbody.robot').length === {FLEET}",
                timeout=30_000,
            )
            page.fill("#robot-filter", "too_few_anchors")
            listed = page.eval_on_selector_all(
                "#robots tbody.robot", "rows => rows.map(r => r.dataset.robotId)"
            )
            shown = page.eval_on_selector_all(
                "#robots tbody.robot .code", "codes => codes.map(c => c.textContent)"
            )
            overflow = page.evaluate(_OVERFLOW)
            page.click(f"#robots tbody[data-robot-id={listed[0]}] .robot-name")
            details = page.text_content("#details-body")
        finally:
            browser.close()
    assert sorted(listed) == sorted(SEPARATE & set(codes))
    assert shown == ["too_few_anchors"] * len(listed)
    assert "reason codetoo_few_anchors" in details
    assert overflow["page"] == 0
    assert overflow["list"] == 0
    assert errors == []
