"""The merged map in other formats: GraphML, node-link JSON, nav_msgs JSON, ROS map zip."""

from __future__ import annotations

import io
import json
import math
import zipfile
from typing import Any

import networkx as nx
import numpy as np
from numpy.typing import NDArray

from schemas import MERGED_FRAME, MergedMap, OccupancyGrid
from schemas.ros_map import generate_ros_map

__all__ = [
    "generate_graphml",
    "generate_nav_grid",
    "generate_node_link",
    "generate_ros_zip",
    "merged_graph",
]


def merged_graph(merged: MergedMap) -> nx.MultiDiGraph:
    """The fused landmark graph as a networkx graph.

    Directed, so that each link's bearing (source to target) keeps its meaning; a
    multigraph, so that two links between the same landmarks (a corridor and a door,
    say) both survive.

    Node attributes: kind, x, y (metres, component frame), component, detections,
    visits, anchor, exits (JSON list of radians), provenance ('robot:node' joined by ',').
    Edge attributes: kind, length (m), bearing (rad), component, traversals, robots (',').
    Graph attributes: frame_id, version, stamp.
    """
    graph = nx.MultiDiGraph(frame_id=merged.frame_id, version=merged.version, stamp=merged.stamp)
    for node in merged.nodes:
        graph.add_node(
            node.id,
            kind=node.kind,
            x=node.x,
            y=node.y,
            component=node.component,
            detections=node.detections,
            visits=node.visits,
            anchor=node.anchor,
            exits=json.dumps(list(node.exits)),
            provenance=",".join(f"{ref.robot_id}:{ref.node_id}" for ref in node.provenance),
        )
    for link in merged.links:
        graph.add_edge(
            link.source,
            link.target,
            kind=link.kind,
            length=link.length,
            bearing=link.bearing,
            component=link.component,
            traversals=link.traversals,
            robots=",".join(link.robots),
        )
    return graph


def generate_graphml(merged: MergedMap) -> bytes:
    """GraphML (UTF-8) of :func:`merged_graph`."""
    return "\n".join(nx.generate_graphml(merged_graph(merged))).encode("utf-8")


def generate_node_link(merged: MergedMap) -> dict[str, Any]:
    """node-link JSON of :func:`merged_graph` (keys ``nodes`` and ``links``, as d3)."""
    data: dict[str, Any] = nx.node_link_data(merged_graph(merged), edges="links")
    return data


def generate_nav_grid(grid: OccupancyGrid, *, stamp: float, frame_id: str = MERGED_FRAME) -> bytes:
    """The grid as nav_msgs/OccupancyGrid JSON (ROS 2 field names), UTF-8 bytes.

    Parameters
    ----------
    grid : OccupancyGrid
    stamp : float
        Unix time for header.stamp and info.map_load_time, s.
    frame_id : str
        header.frame_id.

    Returns
    -------
    bytes
        JSON matching :class:`schemas.api.NavOccupancyGrid`; ``data`` is a list of
        width*height ints, row-major from cell (0, 0).
    """
    sec = math.floor(stamp)
    nanosec = min(round((stamp - sec) * 1e9), 999_999_999)
    yaw = grid.origin.theta
    head = {
        "header": {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame_id},
        "info": {
            "map_load_time": {"sec": sec, "nanosec": nanosec},
            "resolution": grid.resolution,
            "width": grid.width,
            "height": grid.height,
            "origin": {
                "position": {"x": grid.origin.x, "y": grid.origin.y, "z": 0.0},
                # yaw about z as a unit quaternion
                "orientation": {
                    "x": 0.0,
                    "y": 0.0,
                    "z": math.sin(yaw / 2.0),
                    "w": math.cos(yaw / 2.0),
                },
            },
        },
    }
    prefix = (json.dumps(head)[:-1] + ', "data": [').encode("utf-8")
    return b"".join((prefix, _json_cells(grid.to_array()), b"]}"))


def _cell_texts() -> NDArray[np.uint8]:
    """Row v + 1: the text of cell value v (-1..100) and a comma, padded with NULs to 4."""
    table = np.zeros((102, 4), dtype=np.uint8)
    for value in range(-1, 101):
        text = f"{value},".encode()
        table[value + 1, : len(text)] = np.frombuffer(text, dtype=np.uint8)
    return table


_CELL_TEXTS = _cell_texts()


def _json_cells(cells: NDArray[np.int8]) -> bytes:
    """The cells as comma-separated decimal text, encoded with numpy: a table lookup per
    cell and one mask, instead of a Python string per cell (a 4096 x 4096 grid took 1.8 GiB
    as a list of ints)."""
    flat = cells.ravel()
    if flat.size == 0:
        return b""
    text = _CELL_TEXTS[flat.astype(np.int16) + 1].ravel()
    compact: bytes = text[text != 0][:-1].tobytes()  # without the last comma
    return compact


def generate_ros_zip(grid: OccupancyGrid, *, name: str = "map") -> bytes:
    """A zip with ``NAME.yaml`` and ``NAME.pgm`` that ROS map_server loads.

    Parameters
    ----------
    grid : OccupancyGrid
    name : str
        Base name of the two files.

    Returns
    -------
    bytes
        The zip archive (deflated).
    """
    files = generate_ros_map(grid, image_name=f"{name}.pgm")
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr(f"{name}.yaml", files.yaml_text)
        archive.writestr(files.image_name, files.image)
    return buffer.getvalue()
