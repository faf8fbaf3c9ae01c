"""World files: the JSON codec of vector worlds (a pydantic model), shipped worlds, loading.

The document model :class:`WorldDocument` validates a file and gives its JSON Schema
(:func:`world_json_schema`); :func:`parse_world` / :func:`generate_world` convert between
JSON text and :class:`~robots.world.World`, :func:`read_world` / :func:`write_world` wrap
them for files, and :func:`load_world` finds a shipped world by name or any world file
(JSON or floor-plan image) by path. docs/worlds.md describes the format.
"""

from __future__ import annotations

import json
import re
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Final, Literal, cast

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializerFunctionWrapHandler,
    StrictBool,
    StrictFloat,
    StrictInt,
    StrictStr,
    ValidationError,
    model_serializer,
)

from robots.errors import RobotsError
from robots.types import GroundTruthLandmark
from robots.world import Door, World
from robots.world_bitmap import world_from_floorplan
from schemas import NodeKind, normalize_angle

__all__ = [
    "SHIPPED_WORLDS",
    "WORLD_FORMAT",
    "DoorDocument",
    "LandmarkDocument",
    "WorldDocument",
    "generate_world",
    "load_world",
    "parse_world",
    "read_world",
    "world_json_schema",
    "write_world",
]

WORLD_FORMAT: Final = "topomerge.world"
"""Value of the ``format`` key of a world JSON file."""
_WORLD_VERSION: Final = 1
_NUMBER_LIST = re.compile(r"\[\s*((?:-?[0-9.eE+-]+,?\s*)+)\]")

SHIPPED_WORLDS: tuple[str, ...] = ("hospital", "office_loop", "maze", "corridor_grid")
"""Worlds packaged in ``robots/worlds/`` (regenerate with scripts/build_worlds.py)."""

_Number = Annotated[float, Field(strict=True, allow_inf_nan=False)]
"""A finite JSON number (an integer is taken as a float; a boolean is refused)."""
_Segment = tuple[_Number, _Number, _Number, _Number]
_Pose = tuple[_Number, _Number, _Number]
_Attribute = StrictStr | StrictBool | StrictInt | StrictFloat


class DoorDocument(BaseModel):
    """A door of a world file: ``id``, the ``segment`` across the opening, ``open``."""

    model_config = ConfigDict(frozen=True)

    id: StrictStr
    segment: _Segment = Field(description="x0, y0, x1, y1 of the door leaf, metres.")
    open: StrictBool = Field(description="An open door is a gap; a closed one is a wall.")


class LandmarkDocument(BaseModel):
    """A true landmark of a world file (docs/worlds.md gives the conventions)."""

    model_config = ConfigDict(frozen=True)

    id: StrictStr
    kind: NodeKind
    x: _Number = Field(description="Metres, world frame.")
    y: _Number = Field(description="Metres, world frame.")
    exits: list[_Number] = Field(description="World headings, radians in (-pi, pi].")
    attributes: dict[str, _Attribute] = Field(
        default_factory=dict, description="Extra facts: doors carry state and detectable."
    )

    @model_serializer(mode="wrap")
    def _without_empty_attributes(self, handler: SerializerFunctionWrapHandler) -> Any:
        out = handler(self)
        if not out.get("attributes"):
            out.pop("attributes", None)
        return out


class WorldDocument(BaseModel):
    """The JSON form of a vector world (``"format": "topomerge.world"``, version 1)."""

    model_config = ConfigDict(frozen=True)

    format: Literal["topomerge.world"] = WORLD_FORMAT
    version: Literal[1] = _WORLD_VERSION
    name: StrictStr
    description: StrictStr = ""
    metadata: dict[str, Any] = Field(
        default_factory=dict, description="Free-form facts: JSON numbers and strings."
    )
    walls: list[_Segment] = Field(description="x0, y0, x1, y1 per wall segment, metres.")
    doors: list[DoorDocument] = Field(default_factory=list)
    start_poses: dict[str, _Pose] = Field(
        default_factory=dict, description="Name to x, y (metres), theta (radians)."
    )
    landmarks: list[LandmarkDocument] = Field(default_factory=list)


def world_json_schema() -> dict[str, Any]:
    """The JSON Schema of a world file (from :class:`WorldDocument`)."""
    return WorldDocument.model_json_schema()


# ---------------------------------------------------------------------- World <-> document
def _r(value: float) -> float:
    """Round a coordinate for JSON: micrometres are plenty and keep files stable."""
    out = round(float(value), 6)
    return 0.0 if out == 0 else out


def _angle(value: float) -> float:
    """An angle for JSON: unrounded, since rounding pi up would wrap it to -pi."""
    return normalize_angle(float(value))


def _segment(values: Any) -> tuple[float, float, float, float]:
    x0, y0, x1, y1 = (_r(v) for v in values)
    return (x0, y0, x1, y1)


def _document(world: World) -> WorldDocument:
    """The file form of a vector world, coordinates rounded to micrometres."""
    return WorldDocument.model_construct(
        format=WORLD_FORMAT,
        version=_WORLD_VERSION,
        name=world.name,
        description=world.description,
        metadata=world.metadata,
        walls=[_segment(seg) for seg in world.walls],
        doors=[
            DoorDocument.model_construct(id=d.id, segment=_segment(d.segment), open=d.open)
            for d in world.doors
        ],
        start_poses={
            key: (_r(pose[0]), _r(pose[1]), _angle(pose[2]))
            for key, pose in world.start_poses.items()
        },
        landmarks=[
            LandmarkDocument.model_construct(
                id=lm.id,
                kind=cast(NodeKind, lm.kind),
                x=_r(lm.x),
                y=_r(lm.y),
                exits=[_angle(e) for e in lm.exits],
                attributes=dict(lm.attributes),
            )
            for lm in world.landmarks
        ],
    )


def _world(doc: WorldDocument) -> World:
    return World(
        [list(w) for w in doc.walls],
        doors=[Door(id=d.id, segment=d.segment, open=d.open) for d in doc.doors],
        start_poses={k: list(v) for k, v in doc.start_poses.items()},
        landmarks=[
            GroundTruthLandmark(
                id=lm.id,
                kind=lm.kind,
                x=lm.x,
                y=lm.y,
                exits=tuple(normalize_angle(e) for e in lm.exits),
                attributes=dict(lm.attributes),
            )
            for lm in doc.landmarks
        ],
        name=doc.name,
        description=doc.description,
        metadata=doc.metadata,
    )


# ---------------------------------------------------------------------- JSON text
def generate_world(world: World) -> str:
    """Serialise a vector world to JSON text (the format of docs/worlds.md).

    Raises
    ------
    RobotsError
        For bitmap worlds, whose free space is the image, not the walls.
    """
    if world.is_bitmap:
        raise RobotsError("bitmap worlds have no JSON form: load them from their image")
    text = json.dumps(_document(world).model_dump(mode="json"), indent=1)
    # one line per list of numbers (a wall, a pose, exits): readable and diff-friendly
    return _NUMBER_LIST.sub(_one_line, text) + "\n"


def _one_line(match: re.Match[str]) -> str:
    return "[" + ", ".join(v for v in re.split(r"[\s,]+", match.group(1)) if v) + "]"


_NUMBER_LISTS: dict[tuple[str, ...], tuple[int, str]] = {
    # loc pattern ("*" = any index or key) -> (loc items naming the list, what it must be)
    ("walls", "*"): (2, "a list of 4 finite numbers"),
    ("doors", "*", "segment"): (3, "a list of 4 finite numbers"),
    ("start_poses", "*"): (2, "a list of 3 finite numbers (x, y, theta)"),
    ("landmarks", "*", "exits"): (3, "a list of finite numbers"),
    ("landmarks", "*", "x"): (3, "a finite number"),
    ("landmarks", "*", "y"): (3, "a finite number"),
}


def _where(loc: tuple[int | str, ...]) -> str:
    """``("walls", 3)`` -> ``walls[3]``; ``("start_poses", "left")`` -> ``start_poses.left``."""
    out = ""
    for item in loc:
        out += f"[{item}]" if isinstance(item, int) else (f".{item}" if out else str(item))
    return out


def _lookup(doc: Any, loc: tuple[int | str, ...]) -> Any:
    for item in loc:
        try:
            doc = doc[item]
        except (KeyError, IndexError, TypeError):
            return None
    return doc


def _message(doc: Any, error: ValidationError) -> str:
    """One line naming the first wrong field (``walls[3] must be a list of 4 ...``)."""
    first = error.errors()[0]
    loc = tuple(first["loc"])
    for pattern, (length, what) in _NUMBER_LISTS.items():
        head = loc[: len(pattern)]
        if len(head) == len(pattern) and all(
            p in ("*", h) for p, h in zip(pattern, head, strict=True)
        ):
            prefix = loc[:length]
            return f"{_where(prefix)} must be {what}, got {_lookup(doc, prefix)!r}"
    where = _where(loc) or "world"
    if first["type"] == "missing":
        return f"{where}: missing"
    return f"{where} is {first['input']!r}: {first['msg']}"


def parse_world(text: str) -> World:
    """Read a vector world from JSON text (docs/worlds.md).

    Raises
    ------
    RobotsError
        Naming the first field that is wrong.
    """
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise RobotsError(f"world file is not valid JSON: {exc}") from exc
    if not isinstance(doc, dict):
        raise RobotsError("world file must hold a JSON object")
    # the two keys that say what the file is get their own message, before any field
    if doc.get("format") != WORLD_FORMAT:
        raise RobotsError(f'world file must have "format": "{WORLD_FORMAT}"')
    if doc.get("version") != _WORLD_VERSION:
        raise RobotsError(f"world file version {doc.get('version')!r} is not supported (1 is)")
    try:
        document = WorldDocument.model_validate(doc)
    except ValidationError as exc:
        raise RobotsError(_message(doc, exc)) from None
    return _world(document)


def read_world(path: Path | str) -> World:
    """Read a world JSON file; see :func:`parse_world`."""
    try:
        return parse_world(Path(path).read_text(encoding="utf-8"))
    except RobotsError as exc:
        raise RobotsError(f"{path}: {exc}") from exc


def write_world(world: World, path: Path | str) -> None:
    """Write a vector world as JSON; see :func:`generate_world`."""
    Path(path).write_text(generate_world(world), encoding="utf-8")


def load_world(spec: str) -> World:
    """A shipped world by name, or a world file by path.

    Parameters
    ----------
    spec : str
        One of :data:`SHIPPED_WORLDS`, or a path to a ``.json`` world file or a ``.png``
        / ``.pgm`` floor plan (0.05 m per pixel, dark = wall).

    Returns
    -------
    World

    Raises
    ------
    RobotsError
        When ``spec`` is neither a shipped name nor a readable world file.
    """
    if spec in SHIPPED_WORLDS:
        text = resources.files("robots").joinpath("worlds", f"{spec}.json").read_text("utf-8")
        return parse_world(text)
    path = Path(spec)
    suffix = path.suffix.lower()
    if suffix not in {".json", ".png", ".pgm"}:
        raise RobotsError(
            f"unknown world {spec!r}: give one of {', '.join(SHIPPED_WORLDS)} "
            "or a path to a .json, .png or .pgm file"
        )
    if not path.is_file():
        raise RobotsError(f"world file {spec!r} does not exist")
    if suffix == ".json":
        return read_world(path)
    return world_from_floorplan(path.read_bytes(), name=path.stem)
