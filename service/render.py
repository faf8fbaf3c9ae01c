"""Pictures of grids and maps (Pillow): a grid as an image, a robot's map, the merged overlay.

Pure functions of the wire types: no files, no network. :class:`MapCanvas` is the common
piece: a picture of a region of one frame (metres, REP 103: x right, y up on the page) on
which grids, graphs, trajectories and frames are drawn, so other tools can compose their
own pictures (a robot's map on a floor plan, say).
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw, ImageFont

from schemas import MergedMap, OccupancyGrid, Pose2D, RobotMap
from schemas import geometry as planar
from schemas.geometry import IDENTITY, Pose
from schemas.ros_map import FREE_PIXEL, UNKNOWN_PIXEL

__all__ = [
    "PALETTE",
    "MapCanvas",
    "grid_to_grey",
    "png_bytes",
    "render_grid",
    "render_overlay",
    "render_robot_map",
    "robot_colour",
    "transform_points",
]

RGB = tuple[int, int, int]

PALETTE: tuple[RGB, ...] = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (23, 190, 207),
    (188, 189, 34),
    (127, 127, 127),
)
"""Robot colours, in order (the 'tab10' qualitative palette's hues)."""

ANCHOR_COLOUR: RGB = (220, 0, 0)
UNKNOWN_GREY = UNKNOWN_PIXEL
"""Unknown cells, as map_saver writes them (DESIGN.md)."""
FREE_GREY = FREE_PIXEL
BACKGROUND: RGB = (235, 235, 235)


def robot_colour(index: int) -> RGB:
    """The colour of the ``index``-th robot (cycles through :data:`PALETTE`)."""
    return PALETTE[index % len(PALETTE)]


def grid_to_grey(cells: NDArray[np.int8]) -> NDArray[np.uint8]:
    """Grey levels of occupancy cells, in grid order (row 0 = y min).

    Parameters
    ----------
    cells : ndarray of shape (H, W), int8
        -1 unknown, 0..100 occupancy percent.

    Returns
    -------
    ndarray of shape (H, W), uint8
        Free 254, occupied 0, linear in between (254 - 2.54 p), unknown 205, as map_saver.
    """
    values = cells.astype(np.float32)
    grey: NDArray[np.uint8] = np.rint(FREE_GREY - values * (FREE_GREY / 100.0)).astype(np.uint8)
    grey[cells < 0] = UNKNOWN_GREY
    return grey


def render_grid(grid: OccupancyGrid, *, scale: int = 1) -> Image.Image:
    """A grid as a grey picture, one pixel per cell (times ``scale``), top row = y max.

    Parameters
    ----------
    grid : OccupancyGrid
    scale : int
        Pixels per cell along each side, >= 1.

    Returns
    -------
    PIL.Image.Image
        Mode "L", size (width * scale, height * scale). The grid's origin yaw is not
        applied: the picture is in the grid's own cell frame.
    """
    if scale < 1:
        raise ValueError(f"scale must be >= 1 pixel per cell, got {scale}")
    image = Image.fromarray(np.ascontiguousarray(grid_to_grey(grid.to_array())[::-1]), "L")
    if scale > 1:
        image = image.resize((grid.width * scale, grid.height * scale), Image.Resampling.NEAREST)
    return image


def png_bytes(image: Image.Image, *, compress_level: int = 6) -> bytes:
    """Encode a picture as PNG."""
    buffer = io.BytesIO()
    image.save(buffer, format="PNG", compress_level=compress_level)
    return buffer.getvalue()


def _pose(pose: Pose2D | None) -> Pose:
    """A wire pose as a tuple; the identity for None."""
    return IDENTITY if pose is None else pose.as_pose()


def transform_points(pose: Pose2D | None, points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Points of a child frame (shape (N, 2), metres) in the parent frame where the child
    has ``pose`` (identity when None): :func:`schemas.geometry.transform_points`."""
    return planar.transform_points(_pose(pose), points)


def _compose(outer: Pose2D | None, inner: Pose2D | None) -> Pose2D | None:
    if outer is None or inner is None:
        return inner if outer is None else outer
    return Pose2D.of(planar.compose(outer.as_pose(), inner.as_pose()))


def _grid_corners(grid: OccupancyGrid, pose: Pose2D | None) -> NDArray[np.float64]:
    w, h = grid.width * grid.resolution, grid.height * grid.resolution
    local = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
    return transform_points(pose, transform_points(grid.origin, local))


@dataclass
class MapCanvas:
    """A picture of the axis-aligned region of one frame starting at (x_min, y_max).

    Attributes
    ----------
    image : PIL.Image.Image
        Mode "RGBA"; pixel (0, 0) is the top-left corner, at (x_min, y_max).
    x_min, y_max : float
        Frame coordinates of the top-left corner, metres.
    pixels_per_metre : float
    """

    image: Image.Image
    x_min: float
    y_max: float
    pixels_per_metre: float

    @classmethod
    def fit(
        cls,
        points: NDArray[np.float64],
        *,
        max_side: int = 1024,
        margin: float = 1.0,
        max_pixels_per_metre: float = 200.0,
        background: RGB = BACKGROUND,
    ) -> MapCanvas:
        """A canvas covering ``points`` plus ``margin`` metres, at most ``max_side`` pixels.

        Parameters
        ----------
        points : ndarray of shape (N, 2), float
            Frame coordinates that must be visible, metres (any N >= 0).
        max_side : int
            Longest side of the picture, pixels.
        margin : float
            Space around the points, metres.
        max_pixels_per_metre : float
            Upper bound on the zoom (for tiny maps).
        background : tuple of int
            RGB fill.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts) == 0:
            pts = np.zeros((1, 2))
        lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
        span = np.maximum(hi - lo, 1e-3)
        ppm = min(max_side / float(span.max()), max_pixels_per_metre)
        width = max(1, min(max_side, math.ceil(span[0] * ppm)))
        height = max(1, min(max_side, math.ceil(span[1] * ppm)))
        image = Image.new("RGBA", (width, height), (*background, 255))
        return cls(image, float(lo[0]), float(hi[1]), ppm)

    def to_pixels(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Frame coordinates (N, 2) in metres to pixel coordinates (N, 2)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        u = (pts[:, 0] - self.x_min) * self.pixels_per_metre
        v = (self.y_max - pts[:, 1]) * self.pixels_per_metre
        return np.column_stack([u, v])

    def _layer(self) -> tuple[Image.Image, ImageDraw.ImageDraw]:
        layer = Image.new("RGBA", self.image.size, (0, 0, 0, 0))
        return layer, ImageDraw.Draw(layer)

    def _flatten(self, layer: Image.Image) -> None:
        self.image.alpha_composite(layer)

    def draw_grid(
        self, grid: OccupancyGrid, *, pose: Pose2D | None = None, opacity: float = 1.0
    ) -> None:
        """Paint a grid; ``pose`` is the pose of the grid's frame in the canvas frame.

        Unknown cells are left transparent, so what is under them shows through.
        """
        frame = _compose(pose, grid.origin)  # pose of cell (0, 0)'s corner
        assert frame is not None
        c, s = math.cos(frame.theta), math.sin(frame.theta)
        ppm, res = self.pixels_per_metre, grid.resolution
        # Output pixel (U, V) -> canvas frame (x_min + U/ppm, y_max - V/ppm) -> grid frame
        # (rotate by -theta about the origin) -> input pixel (col, height - row).
        dx, dy = self.x_min - frame.x, self.y_max - frame.y
        a, b, cc = c / (ppm * res), -s / (ppm * res), (c * dx + s * dy) / res
        d, e = s / (ppm * res), c / (ppm * res)
        f = grid.height - (-s * dx + c * dy) / res
        grey = render_grid(grid)
        alpha = np.where(grid.to_array()[::-1] < 0, 0, round(255 * opacity)).astype(np.uint8)
        rgba = Image.merge("RGBA", (grey, grey, grey, Image.fromarray(alpha, "L")))
        warped = rgba.transform(
            self.image.size,
            Image.Transform.AFFINE,
            (a, b, cc, d, e, f),
            resample=Image.Resampling.NEAREST,
            fillcolor=(0, 0, 0, 0),
        )
        self._flatten(warped)

    def draw_path(
        self, points: NDArray[np.float64], colour: RGB, *, width: int = 2, opacity: float = 0.8
    ) -> None:
        """A polyline through frame points (N, 2), metres."""
        if len(points) < 2:
            return
        layer, draw = self._layer()
        pix = [tuple(p) for p in self.to_pixels(points)]
        draw.line(pix, fill=(*colour, int(255 * opacity)), width=width, joint="curve")
        self._flatten(layer)

    def draw_graph(
        self,
        positions: Mapping[str, tuple[float, float]],
        edges: Iterable[tuple[str, str]],
        *,
        node_colours: Mapping[str, RGB] | None = None,
        edge_colour: RGB = (60, 60, 60),
        default_node_colour: RGB = (0, 0, 0),
        node_radius: float = 4.0,
        edge_width: int = 2,
    ) -> None:
        """Nodes as dots and edges as straight segments, frame coordinates in metres."""
        layer, draw = self._layer()
        for source, target in edges:
            if source in positions and target in positions:
                (u0, v0), (u1, v1) = self.to_pixels(
                    np.array([positions[source], positions[target]])
                )
                draw.line([(u0, v0), (u1, v1)], fill=(*edge_colour, 230), width=edge_width)
        colours = node_colours or {}
        r = node_radius
        for node_id, xy in positions.items():
            ((u, v),) = self.to_pixels(np.array([xy]))
            colour = colours.get(node_id, default_node_colour)
            draw.ellipse([u - r, v - r, u + r, v + r], fill=(*colour, 255), outline=(0, 0, 0, 255))
        self._flatten(layer)

    def draw_rings(
        self,
        points: NDArray[np.float64],
        colour: RGB = ANCHOR_COLOUR,
        *,
        radius: float = 10.0,
        width: int = 3,
    ) -> None:
        """Circles around frame points (N, 2): the anchors (Dedeoglu et al. 1999, Fig. 12)."""
        layer, draw = self._layer()
        for u, v in self.to_pixels(points):
            draw.ellipse(
                [u - radius, v - radius, u + radius, v + radius],
                outline=(*colour, 255),
                width=width,
            )
        self._flatten(layer)

    def draw_frame(
        self, pose: Pose2D, colour: RGB, *, label: str | None = None, length: float = 28.0
    ) -> None:
        """A frame's axes at its pose: x as a long arrow, y as a short one (pixels)."""
        layer, draw = self._layer()
        ((u, v),) = self.to_pixels(np.array([[pose.x, pose.y]]))
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        fill = (*colour, 255)
        for (ax, ay), size, width in (((c, s), length, 3), ((-s, c), 0.5 * length, 2)):
            tip = (u + ax * size, v - ay * size)
            draw.line([(u, v), tip], fill=fill, width=width)
            back, side = (-ax * 7.0, ay * 7.0), (-ay * 4.0, -ax * 4.0)
            draw.polygon(
                [
                    tip,
                    (tip[0] + back[0] + side[0], tip[1] + back[1] + side[1]),
                    (tip[0] + back[0] - side[0], tip[1] + back[1] - side[1]),
                ],
                fill=fill,
            )
        draw.rectangle([u - 3, v - 3, u + 3, v + 3], outline=(0, 0, 0, 255), fill=fill)
        if label:
            draw.text((u + 6, v + 4), label, fill=(0, 0, 0, 255), font=_font())
        self._flatten(layer)

    def draw_legend(self, entries: Sequence[tuple[str, RGB | None]]) -> None:
        """A box in the top-left corner naming each colour (None: greyed out entry)."""
        if not entries:
            return
        layer, draw = self._layer()
        font = _font()
        line = 16
        width = 20 + max(int(draw.textlength(text, font=font)) for text, _ in entries)
        draw.rectangle(
            [4, 4, 8 + width, 8 + line * len(entries)],
            fill=(255, 255, 255, 210),
            outline=(0, 0, 0, 255),
        )
        for i, (text, colour) in enumerate(entries):
            y = 7 + i * line
            if colour is not None:
                draw.rectangle([8, y + 3, 16, y + 11], fill=(*colour, 255))
            draw.text(
                (20, y), text, fill=(0, 0, 0, 255) if colour else (120, 120, 120, 255), font=font
            )
        self._flatten(layer)

    def to_rgb(self) -> Image.Image:
        """The picture without alpha."""
        return self.image.convert("RGB")


def _font() -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:  # Pillow's bundled scalable font, when Pillow has FreeType
        return ImageFont.load_default(size=13)
    except (TypeError, OSError, ImportError):  # pragma: no cover - Pillow without FreeType
        return ImageFont.load_default()


def _trajectory_points(robot_map: RobotMap) -> NDArray[np.float64]:
    if not robot_map.trajectory:
        return np.zeros((0, 2))
    return np.array([[p.x, p.y] for p in robot_map.trajectory], dtype=np.float64)


def render_robot_map(
    robot_map: RobotMap,
    *,
    colour: RGB | None = None,
    frame_pose: Pose2D | None = None,
    background: OccupancyGrid | None = None,
    max_side: int = 1024,
) -> Image.Image:
    """One robot's own map: its grid, graph, trajectory and frame.

    Parameters
    ----------
    robot_map : RobotMap
    colour : tuple of int, optional
        RGB of the robot's nodes, path and frame; the first palette colour when omitted.
    frame_pose : Pose2D, optional
        Pose of the robot's frame in the picture's frame (e.g. a floor plan's frame, from
        ground truth); the robot's own frame when omitted.
    background : OccupancyGrid, optional
        A grid in the picture's frame drawn first (a floor plan), half transparent.
    max_side : int
        Longest side of the picture, pixels.

    Returns
    -------
    PIL.Image.Image
        Mode "RGB".
    """
    colour = colour or robot_colour(0)
    nodes = {n.id: (n.x, n.y) for n in robot_map.nodes}
    node_xy = transform_points(frame_pose, np.array(list(nodes.values())).reshape(-1, 2))
    positions = {key: (float(x), float(y)) for key, (x, y) in zip(nodes, node_xy, strict=True)}
    path = transform_points(frame_pose, _trajectory_points(robot_map))
    extent = [node_xy, path, transform_points(frame_pose, np.zeros((1, 2)))]
    if robot_map.grid is not None:
        extent.append(_grid_corners(robot_map.grid, frame_pose))
    if background is not None:
        extent.append(_grid_corners(background, None))
    canvas = MapCanvas.fit(np.concatenate(extent), max_side=max_side)
    if background is not None:
        canvas.draw_grid(background, opacity=0.5)
    if robot_map.grid is not None:
        canvas.draw_grid(robot_map.grid, pose=frame_pose, opacity=0.85 if background else 1.0)
    canvas.draw_path(path, colour)
    canvas.draw_graph(
        positions,
        [(link.source, link.target) for link in robot_map.links],
        default_node_colour=colour,
    )
    canvas.draw_frame(frame_pose or Pose2D(), colour, label=robot_map.robot_id)
    return canvas.to_rgb()


def render_overlay(
    merged: MergedMap,
    grid: OccupancyGrid | None,
    robot_maps: Iterable[RobotMap],
    *,
    poses: Mapping[str, Pose2D] | None = None,
    component: int = 0,
    frame_pose: Pose2D | None = None,
    background: OccupancyGrid | None = None,
    max_side: int = 1024,
) -> Image.Image:
    """The merged map: grid, fused graph, anchors circled, each robot's frame and path.

    After Dedeoglu et al. 1999, Fig. 12 ("combined topological maps ... with shared landmarks
    encircled to indicate the anchoring points"), with the merged grid underneath and
    each robot's trajectory and frame in its own colour.

    Parameters
    ----------
    merged : MergedMap
    grid : OccupancyGrid or None
        The merged grid, in the component's frame ('merged' for component 0).
    robot_maps : iterable of RobotMap
        The robots' own maps; their trajectories are drawn, moved by each robot's pose.
    poses : mapping of str to Pose2D, optional
        Pose of each robot's frame in the component's frame (``MergeResult.poses``); the
        poses in ``merged.robots`` are used when omitted.
    component : int
        Which component to draw (0: frame 'merged').
    frame_pose : Pose2D, optional
        Pose of the component's frame in the picture's frame (e.g. a floor plan's).
    background : OccupancyGrid, optional
        A grid in the picture's frame drawn first (a floor plan), half transparent.
    max_side : int
        Longest side of the picture, pixels.

    Returns
    -------
    PIL.Image.Image
        Mode "RGB". Robots of other components are listed, greyed, in the legend.
    """
    statuses = sorted(merged.robots, key=lambda r: r.robot_id)
    colours = {status.robot_id: robot_colour(i) for i, status in enumerate(statuses)}
    maps = {m.robot_id: m for m in robot_maps}
    robot_poses: dict[str, Pose2D] = {}
    for status in statuses:
        pose = (poses or {}).get(status.robot_id, status.pose)
        if status.component == component and pose is not None:
            robot_poses[status.robot_id] = pose

    nodes = [n for n in merged.nodes if n.component == component]
    node_xy = transform_points(frame_pose, np.array([[n.x, n.y] for n in nodes]).reshape(-1, 2))
    positions = {n.id: (float(x), float(y)) for n, (x, y) in zip(nodes, node_xy, strict=True)}
    node_colours: dict[str, RGB] = {}
    for node in nodes:
        owners = {ref.robot_id for ref in node.provenance}
        if len(owners) == 1:
            node_colours[node.id] = colours.get(owners.pop(), (0, 0, 0))
    paths = {
        robot_id: transform_points(_compose(frame_pose, pose), _trajectory_points(maps[robot_id]))
        for robot_id, pose in robot_poses.items()
        if robot_id in maps
    }
    frames = {robot_id: _compose(frame_pose, pose) for robot_id, pose in robot_poses.items()}

    extent = [node_xy, *paths.values()]
    extent += [np.array([[p.x, p.y]]) for p in frames.values() if p is not None]
    if grid is not None:
        extent.append(_grid_corners(grid, frame_pose))
    if background is not None:
        extent.append(_grid_corners(background, None))
    canvas = MapCanvas.fit(np.concatenate(extent), max_side=max_side)
    if background is not None:
        canvas.draw_grid(background, opacity=0.5)
    if grid is not None:
        canvas.draw_grid(grid, pose=frame_pose, opacity=0.85 if background else 1.0)
    for robot_id, path in paths.items():
        canvas.draw_path(path, colours[robot_id])
    canvas.draw_graph(
        positions,
        [(link.source, link.target) for link in merged.links if link.component == component],
        node_colours=node_colours,
    )
    anchors = np.array([positions[n.id] for n in nodes if n.anchor]).reshape(-1, 2)
    canvas.draw_rings(anchors)
    for robot_id, pose in frames.items():
        if pose is not None:
            canvas.draw_frame(pose, colours[robot_id], label=robot_id)
    legend: list[tuple[str, RGB | None]] = []
    for status in statuses:
        if status.robot_id in robot_poses:
            legend.append((status.robot_id, colours[status.robot_id]))
        else:
            legend.append((f"{status.robot_id} (not anchored)", None))
    canvas.draw_legend(legend)
    return canvas.to_rgb()
