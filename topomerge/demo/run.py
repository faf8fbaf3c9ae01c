"""run_demo: simulated robots explore, post their maps, the service merges them, files come out."""

from __future__ import annotations

import math
import re
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.live import Live

from robots.client import ClientError, MapClient
from robots.errors import RobotsError
from robots.world import World
from robots.world_json import load_world
from schemas import MergedMap, RobotStatus
from topomerge.demo.config import DemoConfig
from topomerge.demo.display import LiveView, anchoring_report, summary_tables
from topomerge.demo.errors import DemoError
from topomerge.demo.fleet import DemoRobot, build_fleet
from topomerge.demo.local_service import LocalService
from topomerge.demo.outputs import write_outputs, write_summary
from topomerge.demo.service_reader import ServiceReader, check_service
from topomerge.demo.truth import pose_array, pose_error, true_relative_pose
from topomerge.demo.watch import AnchoringEvent, MergeWatch

__all__ = ["DemoResult", "run_demo"]

_POLL_S = 0.25
"""Wall seconds between two looks at GET /robots while the robots explore."""


@dataclass
class DemoResult:
    """What a demo run produced.

    Attributes
    ----------
    server, space : str
        Where the robots posted.
    merged : MergedMap
        The last merged map the service served.
    all_anchored : bool
        True when every robot ended up in frame 'merged'.
    summary : dict
        The figures of the closing tables (also in ``out/summary.json``).
    files : list of Path
    robots : list of DemoRobot
        The simulated robots with their mappers (ground truth included).
    events : list of AnchoringEvent
        Every anchoring the demo saw, in order.
    """

    server: str
    space: str
    merged: MergedMap
    all_anchored: bool
    summary: dict[str, Any]
    files: list[Path] = field(default_factory=list)
    robots: list[DemoRobot] = field(default_factory=list)
    events: list[AnchoringEvent] = field(default_factory=list)


def _slug(text: str) -> str:
    slug = re.sub(r"[^a-z0-9_-]+", "-", text.lower()).strip("-_")[:40]
    return slug or "demo"


def _load(spec: str) -> World:
    try:
        return load_world(spec)
    except RobotsError as exc:
        raise DemoError(str(exc)) from exc


def _corridor_width(world: World) -> float:
    """Beyond a corridor width of error, matched landmarks sit in another corridor."""
    width = world.metadata.get("corridor_width")
    return float(width) if isinstance(width, int | float) and width > 0 else 2.0


def _poll(reader: ServiceReader, watch: MergeWatch, console: Console, started: float) -> None:
    """Look at the robots' status; print each new anchoring with its evidence."""
    newly, lost = watch.changed(reader.robots())
    for robot_id in lost:
        row = watch.summary(robot_id)
        console.print(
            f"[yellow]{robot_id} is no longer anchored[/yellow]: {row.reason if row else ''}"
        )
    if not newly:
        return
    found = reader.merged()
    if found is None:
        return
    for robot_id in newly:
        event = watch.record(found[0], robot_id, time.monotonic() - started)
        if event is not None:
            console.print(anchoring_report(event))


def _post(robot: DemoRobot, t: float) -> None:
    """Post the robot's snapshot (``topology_source="robot"``: its own graph, even empty)."""
    assert robot.poster is not None
    robot.poster.post_now(t)


def _explore(
    fleet: list[DemoRobot],
    config: DemoConfig,
    reader: ServiceReader,
    watch: MergeWatch,
    view: LiveView,
    console: Console,
    started: float,
) -> float:
    """Step every robot together for the configured time, posting as they go."""
    dt = fleet[0].sim.config.dt
    steps = round(config.seconds / dt)
    next_post = config.post_every
    next_poll = time.monotonic()
    t = 0.0
    for _ in range(steps):
        for robot in fleet:
            robot.step()
        t = fleet[0].sim.t
        if t + 1e-9 >= next_post:
            next_post += config.post_every
            for robot in fleet:
                _post(robot, t)
        if time.monotonic() >= next_poll:
            next_poll = time.monotonic() + _POLL_S
            _poll(reader, watch, console, started)
            view.advance(t)
    for robot in fleet:  # the final snapshots, whatever the period
        if robot.last is None or robot.last.stamp < t:
            _post(robot, t)
    return t


def _settle(
    reader: ServiceReader,
    watch: MergeWatch,
    view: LiveView,
    console: Console,
    started: float,
    timeout: float,
) -> bool:
    """Wait until the service merged every robot's last snapshot (or ``timeout`` passes)."""
    deadline = time.monotonic() + timeout
    while True:
        _poll(reader, watch, console, started)
        if watch.settled():
            return True
        if time.monotonic() > deadline:
            return False
        view.advance(view.progress.tasks[0].completed, "waiting for the last merge")
        time.sleep(0.1)


def _robot_row(
    robot: DemoRobot, status: RobotStatus | None, root: DemoRobot | None, watch: MergeWatch
) -> dict[str, Any]:
    """One robot's line of the summary; the pose error is that of its frame in 'merged'."""
    anchored, err = "no", None
    if status is not None and not status.anchored and status.anchored_to is not None:
        anchored = f"no; to {status.anchored_to} in component {status.component}"
    if status is not None and status.anchored:
        anchored = "root" if status.anchored_to is None else f"to {status.anchored_to}"
        if status.anchored_to is not None and status.pose is not None and root is not None:
            # frame 'merged' is the root robot's map frame
            true = true_relative_pose(root.world_from_map, robot.world_from_map)
            err = pose_error(pose_array(status.pose), true)
    since = watch.current.get(robot.robot_id)
    last = robot.last
    return {
        "robot_id": robot.robot_id,
        "start": robot.start,
        "distance_m": round(robot.sim.distance_travelled, 2),
        "nodes": len(last.nodes) if last else 0,
        "links": len(last.links) if last else 0,
        "posts": robot.poster.posted if robot.poster else 0,
        "anchored": anchored,
        "anchors": len(status.anchors) if status else 0,
        "reason": status.reason if status else "never posted: no landmark found",
        "pose_error_m": None if err is None else round(err.translation, 3),
        "pose_error_deg": None if err is None else round(math.degrees(err.rotation), 2),
        "anchored_since_sim_s": None if since is None else round(since.sim_time, 1),
        "anchored_since_wall_s": None if since is None else round(since.wall_time, 2),
        "anchorings": sum(1 for e in watch.events if e.robot_id == robot.robot_id),
    }


def _summary(
    fleet: list[DemoRobot],
    merged: MergedMap,
    watch: MergeWatch,
    config: DemoConfig,
    world: World,
    simulated: float,
    explore_wall: float,
) -> dict[str, Any]:
    """The figures of the closing tables (and of summary.json)."""
    root_id = merged.components[0].root_robot_id if merged.components else None
    by_id = {robot.robot_id: robot for robot in fleet}
    root = by_id.get(root_id) if root_id else None
    rows = [_robot_row(r, merged.robot(r.robot_id), root, watch) for r in fleet]
    return {
        "world": world.name,
        "robots_count": len(fleet),
        "seed": config.seed,
        "minutes": config.minutes,
        "simulated_s": round(simulated, 1),
        "explore_wall_s": round(explore_wall, 2),
        "robots": rows,
        "anchorings": len(watch.events),
        "anchorings_wrong": sum(1 for e in watch.events if e.wrong),
        "wrong_beyond_m": watch.tolerance[0],
        "merged": {
            "version": merged.version,
            "root": root_id,
            "robots": len(merged.robots),
            "anchored": sum(1 for r in merged.robots if r.anchored),
            "components": len(merged.components),
            "nodes": sum(1 for n in merged.nodes if n.component == 0),
            "links": sum(1 for link in merged.links if link.component == 0),
            "anchor_nodes": sum(1 for n in merged.nodes if n.anchor),
        },
    }


def run_demo(config: DemoConfig, console: Console | None = None) -> DemoResult:
    """Run the whole demo: service, robots, live status, anchoring report, files, summary.

    Parameters
    ----------
    config : DemoConfig
    console : rich Console, optional
        Where everything is shown (standard output when omitted).

    Returns
    -------
    DemoResult

    Raises
    ------
    DemoError
        Unknown world, a service that cannot be reached or refuses the maps, or no merged
        map at the end.
    """
    console = console or Console()
    started = time.monotonic()
    world = _load(config.world)
    with ExitStack() as stack:
        if config.server is None:
            console.print("starting the service (SQLite in a temporary folder) ...")
            service = stack.enter_context(LocalService())
            server, where = service.url, f"embedded service at {service.url}"
            space = config.space or _slug(world.name)
        else:
            server, where = config.server.rstrip("/"), f"service at {config.server}"
            check_service(server)
            space = config.space or f"{_slug(world.name)}-{time.strftime('%Y%m%d-%H%M%S')}"
        client = stack.enter_context(MapClient(server, space, token=config.token, retries=3))
        reader = stack.enter_context(ServiceReader(server, space, token=config.token))
        fleet = build_fleet(
            world,
            config.robots,
            config.seed,
            client,
            post_every=config.post_every,
            sonar=config.sonar,
        )
        console.print(
            f"[bold]{len(fleet)} robots[/bold] in world [bold]{world.name}[/bold] "
            f"({', '.join(f'{r.robot_id} from {r.start}' for r in fleet)}), seed "
            f"{config.seed}, {config.minutes:g} simulated minutes; posting every "
            f"{config.post_every:g} s to space [bold]{space}[/bold] of the {where}. "
            "No robot knows where the others started."
        )
        watch = MergeWatch(fleet, tolerance_m=_corridor_width(world))
        view = LiveView(fleet, watch, config.seconds)
        explore_start = time.monotonic()
        try:
            with Live(view, console=console, refresh_per_second=6):
                simulated = _explore(fleet, config, reader, watch, view, console, started)
                explore_wall = time.monotonic() - explore_start
                settled = _settle(reader, watch, view, console, started, config.settle_timeout)
                view.advance(simulated, "done" if settled else "gave up waiting")
            console.print()
        except ClientError as exc:
            raise DemoError(str(exc)) from exc
        if not settled:
            console.print(
                f"[yellow]the service had not merged the last snapshots within "
                f"{config.settle_timeout:.0f} s; what follows is the latest merged map[/yellow]"
            )
        found = reader.merged()
        if found is None:
            if not any(robot.last for robot in fleet):
                raise DemoError(
                    f"no robot found a landmark in {config.minutes:g} simulated minutes, so "
                    "none posted a map; give --minutes a larger value"
                )
            raise DemoError(f"the service has no merged map for space {space!r}")
        merged, merged_json = found
        grid, ros_zip = reader.grid(), reader.ros_zip()
        summary = _summary(fleet, merged, watch, config, world, simulated, explore_wall)
        summary.update({"server": server if config.server else "embedded", "space": space})
        maps = [robot.last for robot in fleet if robot.last is not None]
        truth = {robot.robot_id: robot.world_from_map for robot in fleet}
        files = write_outputs(config.out, world, maps, truth, merged, merged_json, grid, ros_zip)
    summary["wall_s"] = round(time.monotonic() - started, 2)
    files.append((write_summary(config.out, summary), "the figures of the tables above"))
    console.print(summary_tables(summary))
    statuses = [merged.robot(robot.robot_id) for robot in fleet]
    missing = [r.robot_id for r, s in zip(fleet, statuses, strict=True) if not (s and s.anchored)]
    all_anchored = not missing
    if all_anchored:
        console.print(
            f"[bold green]merged:[/bold green] all {len(fleet)} robots are anchored in frame "
            f"'merged' (root {summary['merged']['root']})."
        )
    else:
        console.print(
            f"[bold yellow]not merged:[/bold yellow] {', '.join(missing)} "
            "could not be anchored with enough evidence in "
            f"{config.minutes:g} simulated minutes (see 'reason' in merged.json); try "
            "--minutes with a larger value or another --seed."
        )
    for path, what in files:
        console.print(f"  wrote {path}  [dim]{what}[/dim]")
    return DemoResult(
        server, space, merged, all_anchored, summary, [p for p, _ in files], fleet, watch.events
    )
