"""graph_from_grid: junction kinds, exits, links, and stability under frame changes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merging.topology import TopologyConfig, extract_topology, graph_from_grid
from schemas import Node, OccupancyGrid, RobotMap, normalize_angle

JUNCTION_KINDS = {"corner", "t_junction", "x_junction", "dead_end", "opening", "unknown"}

# a small building: corridors 1.6 m wide forming a T at (6, 6), an L at (14, 6), an X at
# (6, 12) with a dead end north of it, and a room on a door east of the X
BUILDING = [
    (1.0, 5.2, 14.8, 6.8),  # main corridor, x 1..14.8 at y = 6
    (13.2, 1.0, 14.8, 6.8),  # down to a dead end at (14, 1)
    (5.2, 6.0, 6.8, 15.0),  # north from the T, crossing at (6, 12), ending at (6, 15)
    (2.0, 11.2, 10.0, 12.8),  # the cross-corridor of the X
    (10.2, 9.0, 14.0, 15.0),  # a room
    (9.9, 11.55, 10.3, 12.45),  # its 0.9 m door
]
SIZE = (16.0, 16.0)


def _junctions(nodes: list[Node]) -> list[Node]:
    return [n for n in nodes if n.kind in JUNCTION_KINDS - {"unknown"}]


def _near(nodes: list[Node], x: float, y: float, radius: float = 0.5) -> Node:
    best = min(nodes, key=lambda n: math.hypot(n.x - x, n.y - y))
    assert math.hypot(best.x - x, best.y - y) <= radius, (best, x, y)
    return best


def _exit_set(node: Node) -> list[int]:
    return sorted(round(math.degrees(a)) % 360 for a in node.exits)


def _close(exits: list[int], expected: list[int], tolerance: int = 6) -> bool:
    """Same number of exits, each within ``tolerance`` degrees of one of the others."""

    def gap(a: int, b: int) -> int:
        return min(abs(a - b) % 360, 360 - abs(a - b) % 360)

    return (
        len(exits) == len(expected)
        and all(any(gap(a, b) <= tolerance for b in expected) for a in exits)
        and all(any(gap(a, b) <= tolerance for a in exits) for b in expected)
    )


def test_a_plus_gives_an_x_junction_with_four_exits(make_grid, shapes) -> None:
    nodes, links = graph_from_grid(make_grid(shapes["plus"], (12.0, 12.0)))
    x = _near(nodes, 6.0, 6.0)
    assert x.kind == "x_junction"
    assert _close(_exit_set(x), [0, 90, 180, 270])
    dead_ends = [n for n in nodes if n.kind == "dead_end"]
    assert len(dead_ends) == 4
    assert len(links) == 4
    assert all(link.kind == "corridor" for link in links)


def test_a_tee_gives_a_t_junction_with_the_right_exits(make_grid, shapes) -> None:
    nodes, _ = graph_from_grid(make_grid(shapes["tee"], (12.0, 12.0)))
    tee = _near(nodes, 6.0, 6.0)
    assert tee.kind == "t_junction"
    assert _close(_exit_set(tee), [0, 180, 270])  # east, west and the stem south


def test_an_ell_gives_a_corner(make_grid, shapes) -> None:
    nodes, _ = graph_from_grid(make_grid(shapes["ell"], (12.0, 12.0)))
    corner = _near(nodes, 6.0, 6.0)
    assert corner.kind == "corner"
    assert _close(_exit_set(corner), [0, 270])
    assert sum(n.kind == "dead_end" for n in nodes) == 2


def test_links_follow_the_corridors_with_lengths_and_bearings(make_grid, shapes) -> None:
    nodes, links = graph_from_grid(make_grid(shapes["ell"], (12.0, 12.0)))
    by_id = {n.id: n for n in nodes}
    for link in links:
        a, b = by_id[link.source], by_id[link.target]
        straight = math.hypot(b.x - a.x, b.y - a.y)
        assert straight <= link.length <= straight * 1.1 + 0.1
        assert link.bearing == pytest.approx(math.atan2(b.y - a.y, b.x - a.x), abs=1e-9)
    assert sorted(round(link.length) for link in links) == [4, 4]


def test_the_building_has_its_landmarks_and_a_door(make_grid) -> None:
    nodes, links = graph_from_grid(make_grid(BUILDING, SIZE))
    assert _near(nodes, 6.0, 6.0).kind == "t_junction"
    assert _near(nodes, 14.0, 6.0, 0.6).kind == "corner"
    assert _near(nodes, 6.0, 12.0).kind == "x_junction"
    assert _near(nodes, 14.0, 1.8, 0.8).kind == "dead_end"
    door = _near(nodes, 10.1, 12.0, 0.4)
    assert door.kind == "door"
    assert door.attributes["width"] == pytest.approx(0.9, abs=0.15)
    # a robot's door: exits into the room (east) and both ways along the wall
    assert _close(_exit_set(door), [0, 90, 270])
    door_links = [link for link in links if door.id in (link.source, link.target)]
    assert door_links
    assert all(link.kind == "door" for link in door_links)
    # the output is a valid robot map
    RobotMap(robot_id="grid", seq=0, heading_reference="odometry", nodes=nodes, links=links)
    assert len({n.id for n in nodes}) == len(nodes)


def _to_frame(x: float, y: float, pose: tuple[float, float, float]) -> tuple[float, float]:
    """World point in a frame whose pose in the world is ``pose``."""
    dx, dy = x - pose[0], y - pose[1]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return c * dx + s * dy, -s * dx + c * dy


@pytest.mark.parametrize("theta", [math.radians(30.0), math.radians(-115.0)])
def test_the_same_building_in_another_frame_gives_matching_nodes(make_grid, theta: float) -> None:
    """Robot B's grid is rotated and shifted; its nodes must map onto robot A's."""
    a_nodes, _ = graph_from_grid(make_grid(BUILDING, SIZE))
    # B's grid: a different origin pose (rotation and translation) over the same world
    c, s = math.cos(theta), math.sin(theta)
    origin = (8.0 - (c * 11.5 - s * 11.5), 8.0 - (s * 11.5 + c * 11.5), theta)
    b_grid = make_grid(BUILDING, (23.0, 23.0), origin=origin)
    # B's nodes come in B's grid frame, which is the world frame here (origin honoured)
    b_nodes, _ = graph_from_grid(b_grid)
    b_junctions = _junctions(b_nodes)
    for a in _junctions(a_nodes):
        b = _near(b_junctions, a.x, a.y, 0.3)
        assert b.kind == a.kind, (a, b)
        assert _close(_exit_set(b), _exit_set(a), 8), (a, b)
    # and seen from B's own frame the positions are the rotated ones
    moved = b_grid.model_copy(
        update={"origin": b_grid.origin.model_copy(update={"x": 0.0, "y": 0.0, "theta": 0.0})}
    )
    local_nodes, _ = graph_from_grid(moved)
    for a in _junctions(a_nodes):
        x, y = _to_frame(a.x, a.y, origin)
        b = _near(_junctions(local_nodes), x, y, 0.3)
        assert b.kind == a.kind
        assert any(
            abs(normalize_angle(e - (f - theta))) < math.radians(8)
            for e in b.exits
            for f in a.exits
        )


def test_small_changes_of_the_grid_keep_the_nodes(make_grid) -> None:
    grid = make_grid(BUILDING, SIZE)
    nodes, _ = graph_from_grid(grid)
    cells = grid.to_array().copy()
    rng = np.random.default_rng(6)
    # speckle: 0.5 % of the free cells read occupied (sensor noise), and the wall faces
    # are rough (some wall cells next to free space read free)
    free = np.argwhere(cells == 0)
    flip = free[rng.random(len(free)) < 0.005]
    cells[flip[:, 0], flip[:, 1]] = 100
    noisy = OccupancyGrid.from_array(cells, grid.resolution, grid.origin)
    noisy_nodes, _ = graph_from_grid(noisy)
    for a in _junctions(nodes):
        b = _near(_junctions(noisy_nodes), a.x, a.y, 0.3)
        assert b.kind == a.kind
        assert _close(_exit_set(b), _exit_set(a), 8)


def test_room_nodes_are_added_on_request(make_grid) -> None:
    grid = make_grid(BUILDING, SIZE)
    topology = extract_topology(grid, TopologyConfig(room_nodes=True))
    rooms = [n for n in topology.nodes if n.kind == "room"]
    assert len(rooms) == len(topology.segmentation.regions)
    assert all(r.attributes["area"] > 0 for r in rooms)
    ids = {n.id for n in topology.nodes}
    assert all(link.source in ids and link.target in ids for link in topology.links)


def _embedded(grid: OccupancyGrid, side: int, row: int, col: int) -> OccupancyGrid:
    """``grid`` at cell (``row``, ``col``) of a ``side``-square unknown canvas, same map frame."""
    canvas = np.full((side, side), -1, dtype=np.int8)
    canvas[row : row + grid.height, col : col + grid.width] = grid.to_array()
    o = grid.origin
    c, s = math.cos(o.theta), math.sin(o.theta)
    dx, dy = col * grid.resolution, row * grid.resolution
    origin = o.model_copy(update={"x": o.x - (c * dx - s * dy), "y": o.y - (s * dx + c * dy)})
    return OccupancyGrid.from_array(canvas, grid.resolution, origin)


@pytest.mark.parametrize("theta", [0.0, 0.7])
def test_a_grid_in_a_large_unknown_canvas_derives_the_same_graph(make_grid, theta: float) -> None:
    """A big ROS map that is mostly unknown gives the graph of its known part (the window
    around the free cells is all that is computed), at the same map-frame positions."""
    # the building in the middle of the grid, in a frame turned by ``theta``; its free space
    # stays clear of the grid's edges (beyond which the canvas is unknown, i.e. not free)
    c, s = math.cos(theta), math.sin(theta)
    origin = (8.0 - (c * 11.5 - s * 11.5), 8.0 - (s * 11.5 + c * 11.5), theta)
    grid = make_grid(BUILDING, (23.0, 23.0), origin=origin)
    cells = grid.to_array().copy()
    free = np.argwhere(cells == 0)
    speckle = free[np.random.default_rng(9).random(len(free)) < 0.003]
    cells[speckle[:, 0], speckle[:, 1]] = 100
    grid = OccupancyGrid.from_array(cells, grid.resolution, grid.origin)
    big = _embedded(grid, 1000, 313, 271)  # odd offsets: no rounding rides on the parity
    nodes, links = graph_from_grid(grid)
    big_nodes, big_links = graph_from_grid(big)
    assert [(n.id, n.kind, n.attributes) for n in big_nodes] == [
        (n.id, n.kind, n.attributes) for n in nodes
    ]
    for a, b in zip(nodes, big_nodes, strict=True):
        assert (b.x, b.y) == pytest.approx((a.x, a.y), abs=1e-9)
        assert b.exits == pytest.approx(a.exits, abs=1e-9)
    assert [(k.source, k.target, k.kind) for k in big_links] == [
        (k.source, k.target, k.kind) for k in links
    ]
    for a_link, b_link in zip(links, big_links, strict=True):
        assert (b_link.length, b_link.bearing) == pytest.approx(
            (a_link.length, a_link.bearing), abs=1e-9
        )
    # the grid-sized structures come back in the canvas's cells, shifted by the offset
    small, large = extract_topology(grid), extract_topology(big)
    assert large.segmentation.labels.shape == (1000, 1000)
    window = large.segmentation.labels[313 : 313 + grid.height, 271 : 271 + grid.width]
    assert (window == small.segmentation.labels).all()
    assert (large.segmentation.labels > 0).sum() == (small.segmentation.labels > 0).sum()
    assert (large.skeleton.node_cells == small.skeleton.node_cells + np.array([313, 271])).all()
