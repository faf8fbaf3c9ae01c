"""ROS map_server files (map.yaml + map.pgm) to and from :class:`OccupancyGrid`.

Writing follows map_saver: trinary mode, free cells 254, occupied 0, unknown 205, and the
image's top row is the grid's last row (rows are flipped, because an image starts at the
top-left and a grid at the bottom-left); ``scale`` (grey + alpha PNG, transparent =
unknown) and ``raw`` (the cell value as the grey level, 255 = unknown) can be written too.
Reading follows map_server's ``trinary``, ``scale`` and ``raw`` modes for PGM and PNG images.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from numpy.typing import NDArray
from PIL import Image

from schemas.common import Pose2D, normalize_angle
from schemas.floorplan import FloorplanError, image_channels
from schemas.grid import OccupancyGrid

__all__ = [
    "RosMapError",
    "RosMapFiles",
    "RosMapImageError",
    "RosMapMeta",
    "RosMapYamlError",
    "generate_ros_map",
    "parse_ros_map",
    "parse_ros_map_meta",
    "read_ros_map",
    "write_ros_map",
]

FREE_PIXEL = 254
OCCUPIED_PIXEL = 0
UNKNOWN_PIXEL = 205

# map_saver's defaults: a cell >= 65 % is written as occupied, <= 25 % as free.
SAVER_OCCUPIED_PERCENT = 65
SAVER_FREE_PERCENT = 25

RosMode = Literal["trinary", "scale", "raw"]


class RosMapError(ValueError):
    """The YAML or image of a ROS map is malformed (the message says what is wrong)."""


class RosMapYamlError(RosMapError):
    """``map.yaml`` is not YAML, or a key is missing or has a wrong value."""


class RosMapImageError(RosMapError):
    """The map image is missing or cannot be decoded."""


@dataclass(frozen=True)
class RosMapMeta:
    """The keys of a map_server ``map.yaml``.

    Attributes
    ----------
    image : str or None
        Image path as written (relative paths are relative to the YAML's folder).
    resolution : float
        Metres per pixel.
    origin : Pose2D
        Pose of the lower-left pixel's corner in the map frame (x m, y m, yaw rad).
    negate : bool
        Whether white means occupied.
    occupied_thresh, free_thresh : float
        Occupancy probability above which a pixel is occupied, below which it is free.
    mode : {"trinary", "scale", "raw"}
    """

    image: str | None
    resolution: float
    origin: Pose2D
    negate: bool = False
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    mode: RosMode = "trinary"


@dataclass(frozen=True)
class RosMapFiles:
    """The two files of a ROS map, in memory.

    Attributes
    ----------
    yaml_text : str
        Contents of ``map.yaml``.
    image : bytes
        Contents of the image the YAML names (binary PGM, P5).
    image_name : str
        File name the YAML's ``image`` key gives.
    """

    yaml_text: str
    image: bytes
    image_name: str = "map.pgm"


def generate_ros_map(
    grid: OccupancyGrid, image_name: str | None = None, mode: RosMode = "trinary"
) -> RosMapFiles:
    """Encode a grid as map_saver would.

    Parameters
    ----------
    grid : OccupancyGrid
    image_name : str, optional
        Name written into the YAML's ``image`` key (``map.pgm``, or ``map.png`` in scale mode).
    mode : {"trinary", "scale", "raw"}
        ``trinary``: free 254, occupied 0, unknown 205 (map_saver's default). ``scale``: grey
        level 255 * (1 - p) for p = cell / 100, unknown transparent mid grey (a grey +
        alpha PNG).
        ``raw``: the cell value itself as the grey level, unknown 255.

    Returns
    -------
    RosMapFiles
        YAML text and the image (binary PGM P5, maxval 255; PNG in scale mode), rows flipped.
    """
    cells = grid.to_array()
    known = cells >= 0
    if mode == "raw":
        pixels = np.where(known, cells, 255).astype(np.uint8)
    elif mode == "scale":
        grey = np.rint(255.0 * (1.0 - cells.clip(0, 100) / 100.0))
        # map_server tests the thresholds before transparency: an unknown cell needs a grey
        # inside the band (128: p = 0.5) as well as alpha 0
        grey = np.where(known, grey, 128).astype(np.uint8)
        pixels = np.stack([grey, np.where(known, 255, 0).astype(np.uint8)], axis=-1)
    else:
        pixels = np.full(cells.shape, UNKNOWN_PIXEL, dtype=np.uint8)
        pixels[known & (cells <= SAVER_FREE_PERCENT)] = FREE_PIXEL
        pixels[known & (cells >= SAVER_OCCUPIED_PERCENT)] = OCCUPIED_PIXEL
    flipped = np.ascontiguousarray(pixels[::-1])
    if mode == "scale":
        buffer = io.BytesIO()
        Image.fromarray(flipped, mode="LA").save(buffer, format="PNG")
        image = buffer.getvalue()
        name = image_name or "map.png"
    else:
        header = (
            f"P5\n# CREATOR: topomerge {grid.resolution:.3f} m/pix\n"
            f"{grid.width} {grid.height}\n255\n"
        )
        image = header.encode("ascii") + flipped.tobytes()
        name = image_name or "map.pgm"
    meta: dict[str, Any] = {
        "image": name,
        "resolution": float(grid.resolution),
        "origin": [float(grid.origin.x), float(grid.origin.y), float(grid.origin.theta)],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    if mode != "trinary":
        meta["mode"] = mode
    text = yaml.safe_dump(meta, default_flow_style=None, sort_keys=False)
    return RosMapFiles(yaml_text=text, image=image, image_name=name)


def _decode_image(data: bytes, mode: str) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Grey levels and a transparency mask, as map_server reads an image.

    map_server averages the channels; in trinary mode it averages alpha in too, in the
    other modes it leaves alpha out and a fully transparent pixel is unknown.
    """
    try:
        channels, has_alpha = image_channels(data)
    except FloorplanError as exc:
        raise RosMapImageError(f"the map image cannot be decoded: {exc.__cause__ or exc}") from exc
    transparent = (channels[:, :, -1] == 0) if has_alpha else np.zeros(channels.shape[:2], bool)
    if has_alpha and mode != "trinary":
        channels = channels[:, :, :-1]
    return channels.mean(axis=2), transparent


def _number(meta: dict[str, Any], key: str, default: float | None = None) -> float:
    value = meta.get(key, default)
    if value is None:
        raise RosMapYamlError(f"map.yaml has no {key!r}")
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise RosMapYamlError(f"map.yaml {key!r} must be a finite number, got {value!r}")
    return float(value)


def parse_ros_map_meta(yaml_text: str) -> RosMapMeta:
    """Read and check the keys of a ``map.yaml``.

    Parameters
    ----------
    yaml_text : str
        ``image``, ``resolution``, ``origin`` [x, y, yaw], ``negate`` (0/1 or a boolean),
        ``occupied_thresh``, ``free_thresh`` and optionally ``mode`` (trinary by default).

    Returns
    -------
    RosMapMeta

    Raises
    ------
    RosMapYamlError
        When the text is not YAML, or a key is missing or malformed.
    """
    try:
        meta = yaml.safe_load(yaml_text)
    except yaml.YAMLError as exc:
        raise RosMapYamlError(f"map.yaml is not valid YAML: {exc}") from exc
    if not isinstance(meta, dict):
        raise RosMapYamlError("map.yaml must be a mapping of keys to values")
    resolution = _number(meta, "resolution")
    if resolution <= 0:
        raise RosMapYamlError(f"map.yaml resolution must be > 0, got {resolution}")
    origin = meta.get("origin", [0.0, 0.0, 0.0])
    if not isinstance(origin, list) or len(origin) != 3:
        raise RosMapYamlError(f"map.yaml origin must be [x, y, yaw], got {origin!r}")
    ox, oy, oyaw = (_number({"origin": v}, "origin") for v in origin)
    negate = meta.get("negate", 0)
    if negate not in (0, 1):  # True and False compare equal to 1 and 0
        raise RosMapYamlError(f"map.yaml negate must be 0 or 1, got {negate!r}")
    occupied = _number(meta, "occupied_thresh", 0.65)
    free = _number(meta, "free_thresh", 0.196)
    if not 0.0 <= free <= occupied <= 1.0:
        raise RosMapYamlError(
            f"map.yaml needs 0 <= free_thresh <= occupied_thresh <= 1, got {free} and {occupied}"
        )
    mode = meta.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        raise RosMapYamlError(f"map.yaml mode must be trinary, scale or raw, got {mode!r}")
    image = meta.get("image")
    if image is not None and not isinstance(image, str):
        raise RosMapYamlError(f"map.yaml image must be a file name, got {image!r}")
    return RosMapMeta(
        image=image,
        resolution=resolution,
        origin=Pose2D(x=ox, y=oy, theta=normalize_angle(oyaw)),
        negate=bool(negate),
        occupied_thresh=occupied,
        free_thresh=free,
        mode=mode,
    )


def parse_ros_map(yaml_text: str, image: bytes) -> OccupancyGrid:
    """Decode a ROS map as map_server would.

    Per pixel (map_server's image_loader): the grey level ``c`` is the mean of the channels
    (alpha included in trinary mode); ``negate`` turns it into ``255 - c``. ``raw`` keeps
    ``c`` as the cell value (values above 100 are unknown, as nav2's map_server reads
    them). Otherwise ``p = (255 - c) / 255``: ``p > occupied_thresh`` is occupied (100),
    ``p < free_thresh`` free (0); in between is unknown (-1) in trinary mode, and
    ``1 + 98 (p - free) / (occupied - free)`` in scale mode unless the pixel is
    transparent. The image's top row becomes the grid's last row.

    Parameters
    ----------
    yaml_text : str
        Contents of ``map.yaml`` (see :func:`parse_ros_map_meta`).
    image : bytes
        The PGM or PNG the YAML names.

    Returns
    -------
    OccupancyGrid

    Raises
    ------
    RosMapYamlError
        When a key is missing or malformed.
    RosMapImageError
        When the image cannot be decoded.
    """
    meta = parse_ros_map_meta(yaml_text)
    occupied, free = meta.occupied_thresh, meta.free_thresh
    grey, transparent = _decode_image(image, meta.mode)
    pixels, transparent = grey[::-1], transparent[::-1]  # row 0 = bottom of the image
    if meta.negate:
        pixels = 255.0 - pixels
    if meta.mode == "raw":
        value = np.rint(pixels)
        cells = np.where(value > 100, -1, value).astype(np.int8)
    else:
        p = (255.0 - pixels) / 255.0
        cells = np.full(p.shape, -1, dtype=np.int8)
        cells[p > occupied] = 100
        cells[p < free] = 0
        if meta.mode == "scale":
            # map_server: 1 + 98 * ratio between the thresholds; transparent stays unknown
            between = (p >= free) & (p <= occupied) & ~transparent
            ratio = (p[between] - free) / max(occupied - free, 1e-9)
            cells[between] = np.rint(1.0 + 98.0 * ratio).astype(np.int8)
    return OccupancyGrid.from_array(cells, meta.resolution, meta.origin)


def write_ros_map(grid: OccupancyGrid, yaml_path: Path, mode: RosMode = "trinary") -> Path:
    """Write ``NAME.yaml`` and ``NAME.pgm`` (``NAME.png`` in scale mode) beside it.

    Returns the image path; see :func:`generate_ros_map` for ``mode``.
    """
    image_path = yaml_path.with_suffix(".png" if mode == "scale" else ".pgm")
    files = generate_ros_map(grid, image_name=image_path.name, mode=mode)
    image_path.write_bytes(files.image)
    yaml_path.write_text(files.yaml_text, encoding="utf-8")
    return image_path


def read_ros_map(yaml_path: Path) -> OccupancyGrid:
    """Read a ROS map from its YAML file and the image it names (relative to the YAML).

    Raises
    ------
    RosMapYamlError
        A malformed YAML, or one without an ``image`` key.
    RosMapImageError
        The image is missing or cannot be decoded.
    OSError
        The YAML itself cannot be read.
    """
    text = yaml_path.read_text(encoding="utf-8")
    meta = parse_ros_map_meta(text)
    if meta.image is None:
        raise RosMapYamlError(f"{yaml_path} has no 'image' key naming the map image")
    image_path = Path(meta.image)
    if not image_path.is_absolute():
        image_path = yaml_path.parent / image_path
    try:
        image = image_path.read_bytes()
    except OSError as exc:
        raise RosMapImageError(
            f"the map image {str(image_path)!r} named by {yaml_path} cannot be read: "
            f"{exc.strerror or exc}"
        ) from exc
    return parse_ros_map(text, image)
