"""Junction types from a virtual rangefinder and fuzzy memberships (the CRS report, section C).

The CRS report ("Software for detecting intersections from occupancy grids") puts a virtual
rangefinder on the grid, splits the 180 degrees in front of it into 60 arcs, takes the
closest obstacle cell in each arc, averages the ranges ahead, to the left and to the right,
turns those averages into fuzzy memberships ("there is a wall ahead / left / right") and
combines them with fuzzy AND (min) and NOT (1 - x) into a confidence for each of nine
intersection types: R, L, S, Tr, Tl, T, X, D, B (the CRS report, Fig. 6). The paper gives no
membership breakpoints; the ones here are derived from corridor geometry (see
:func:`wall_memberships`) and the meaning of B, which the text does not spell out, is
taken to be "open area" (no walls near in any direction, wider than a corridor).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from merging.topology.errors import TopologyError
from schemas import NodeKind

__all__ = [
    "ARCS",
    "FIELD_OF_VIEW",
    "JUNCTION_TYPES",
    "TYPE_KINDS",
    "JunctionReading",
    "classify_junction",
    "junction_confidences",
    "type_exits",
    "virtual_rangefinder",
    "wall_memberships",
]

ARCS = 60
"""Arc regions of the virtual rangefinder (the CRS report)."""
FIELD_OF_VIEW = math.pi
"""The rangefinder covers the 180 degrees in front of it (the CRS report)."""

JUNCTION_TYPES: tuple[str, ...] = ("R", "L", "S", "Tr", "Tl", "T", "X", "D", "B")
"""The CRS report, Fig. 6, for a rangefinder facing into the junction from the corridor it came by:

- ``R`` / ``L``: the corridor turns right / left (walls ahead and on the other side);
- ``S``: straight corridor (walls left and right, open ahead);
- ``Tr``: T with its top (the bar) on the right: open ahead and left, wall right;
- ``Tl``: T with its top on the left: open ahead and right, wall left;
- ``T``: the corridor ends in a T: wall ahead, open left and right;
- ``X``: crossing, open ahead, left and right, with wall corners in the diagonals;
- ``D``: dead end, walls ahead, left and right;
- ``B``: open area (our reading of B): open everywhere, diagonals included.
"""

TYPE_KINDS: dict[str, NodeKind | None] = {
    "R": "corner",
    "L": "corner",
    "S": None,
    "Tr": "t_junction",
    "Tl": "t_junction",
    "T": "t_junction",
    "X": "x_junction",
    "D": "dead_end",
    "B": "opening",
}
"""The schemas' node kind for each type; a straight corridor (S) is no landmark."""

# Sector bounds relative to the heading, radians (left is counter-clockwise, REP 103).
_RIGHT = (-math.pi / 2, -math.pi / 6)
_FRONT = (-math.pi / 6, math.pi / 6)
_LEFT = (math.pi / 6, math.pi / 2)
_DIAGONALS = ((math.radians(35.0), math.radians(55.0)), (math.radians(-55.0), math.radians(-35.0)))

# Wall membership breakpoints on (sector mean range) / (corridor half-width). A wall at the
# half-width across a 60 degree sector gives a mean of about 1.05-1.3 half-widths; an open
# corridor seen from a junction's centre gives about 3 or more (geometry of a corridor of
# constant width, capped at _CAP half-widths).
_WALL_NEAR = 1.6
_WALL_FAR = 2.6
_CAP = 6.0


def virtual_rangefinder(
    obstacles: NDArray[np.bool_],
    position: Sequence[float],
    heading: float,
    max_range: float,
    *,
    arcs: int = ARCS,
    field_of_view: float = FIELD_OF_VIEW,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Closest obstacle in each arc region in front of a point (the CRS report).

    Parameters
    ----------
    obstacles : ndarray of shape (H, W), bool
        True where the cell is an obstacle; cells outside the grid count as obstacles.
        Only obstacle cells that border free space can be the closest in an arc, so
        passing just those gives the same ranges, faster.
    position : sequence of float
        (row, col) of the rangefinder, cells.
    heading : float
        Direction it faces in the grid's cell axes, ``atan2(d_row, d_col)``, radians.
    max_range : float
        Cells; an arc with no obstacle this close reports ``max_range``.
    arcs : int
        Number of arc regions (60 in the CRS report).
    field_of_view : float
        Radians (pi in the CRS report).

    Returns
    -------
    ranges : ndarray of shape (arcs,), float
        Distance to the edge of the closest obstacle cell in each arc, cells, from the
        rightmost arc to the leftmost.
    angles : ndarray of shape (arcs,), float
        Centre of each arc relative to the heading, radians.
    """
    if arcs < 3 or not 0 < field_of_view <= 2 * math.pi or not max_range > 0:
        raise TopologyError(
            f"rangefinder needs arcs >= 3, 0 < field_of_view <= 2 pi and max_range > 0, "
            f"got {arcs}, {field_of_view}, {max_range}"
        )
    around = _obstacles_around(obstacles, position, max_range)
    return _ranges(around, heading, max_range, arcs, field_of_view)


def _obstacles_around(
    obstacles: NDArray[np.bool_], position: Sequence[float], max_range: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Offsets (d_row, d_col) and centre distances of the obstacle cells around a point.

    Every obstacle cell whose centre lies within ``max_range + 0.5`` cells of ``position``
    (and the ring of cells just outside the grid, which count as obstacles), in raster
    order; arrays of shape (n,), cells. :func:`_ranges` with any range up to ``max_range``
    reads from them.
    """
    height, width = obstacles.shape
    pr, pc = float(position[0]), float(position[1])
    reach = math.ceil(max_range) + 1
    r0, c0 = math.floor(pr) - reach, math.floor(pc) - reach
    size = 2 * reach + 2
    # outside the grid is an obstacle: the ring of cells just outside it is the first met
    window = np.zeros((size, size), dtype=bool)
    rows = np.arange(r0, r0 + size)
    cols = np.arange(c0, c0 + size)
    ring_r = (rows == -1) | (rows == height)
    ring_c = (cols == -1) | (cols == width)
    in_r = (rows >= -1) & (rows <= height)
    in_c = (cols >= -1) & (cols <= width)
    window[np.ix_(ring_r, in_c)] = True
    window[np.ix_(in_r, ring_c)] = True
    rs, cs = max(0, r0), max(0, c0)
    re, ce = min(height, r0 + size), min(width, c0 + size)
    if rs < re and cs < ce:
        window[rs - r0 : re - r0, cs - c0 : ce - c0] = obstacles[rs:re, cs:ce]
    wr, wc = np.nonzero(window)
    dr = wr + r0 - pr
    dc = wc + c0 - pc
    centre = np.hypot(dr, dc)
    near = centre <= max_range + 0.5
    return dr[near], dc[near], centre[near]


def _ranges(
    around: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
    heading: float,
    max_range: float,
    arcs: int,
    field_of_view: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`virtual_rangefinder`'s ranges and arc centres from :func:`_obstacles_around`."""
    dr, dc, centre = around
    near = centre <= max_range + 0.5
    dr, dc, centre = dr[near], dc[near], centre[near]
    dist = np.maximum(centre - 0.5, 0.0)  # to the cell's edge rather than its centre
    rel = np.arctan2(dr, dc) - heading
    rel = (rel + math.pi) % (2 * math.pi) - math.pi
    # a cell covers the arcs its square spans as seen from the rangefinder, so that a
    # wall is seen in every arc it crosses however thin the arcs are
    half = np.arctan2(0.5, np.maximum(centre, 0.5))
    step = field_of_view / arcs
    lo = np.floor((rel - half + field_of_view / 2) / step).astype(np.intp)
    hi = np.floor((rel + half + field_of_view / 2) / step).astype(np.intp)
    lo, hi = np.maximum(lo, 0), np.minimum(hi, arcs - 1)
    keep = lo <= hi
    lo, hi, dist = lo[keep], hi[keep], dist[keep]
    span = hi - lo + 1
    owner = np.repeat(np.arange(lo.size), span)
    idx = lo[owner] + (np.arange(owner.size) - np.repeat(np.cumsum(span) - span, span))
    ranges = np.full(arcs, float(max_range))
    np.minimum.at(ranges, idx, np.minimum(dist[owner], max_range))
    angles = np.asarray(-field_of_view / 2 + step * (np.arange(arcs) + 0.5), dtype=np.float64)
    return ranges, angles


def _sector_mean(
    ranges: NDArray[np.float64], angles: NDArray[np.float64], bounds: tuple[float, float]
) -> float:
    inside = (angles >= bounds[0]) & (angles <= bounds[1])
    return float(ranges[inside].mean()) if inside.any() else float(ranges.mean())


def _wall(mean_range: float, half_width: float) -> float:
    """Membership of "a wall is near": 1 below _WALL_NEAR half-widths, 0 above _WALL_FAR."""
    ratio = mean_range / max(half_width, 1e-9)
    return min(max((_WALL_FAR - ratio) / (_WALL_FAR - _WALL_NEAR), 0.0), 1.0)


def wall_memberships(
    ranges: NDArray[np.float64], angles: NDArray[np.float64], half_width: float
) -> dict[str, float]:
    """Fuzzy memberships of walls ahead, left, right and in the front diagonals (the CRS report).

    The three sector means (right: -90 to -30 degrees, ahead: -30 to 30, left: 30 to 90)
    and the mean of the nearer front diagonal (35 to 55 degrees either side) are scaled by
    the corridor's half-width and mapped through a ramp: 1 (wall) at 1.6 half-widths or
    less, 0 (open) at 2.6 or more.

    Parameters
    ----------
    ranges, angles : ndarray of shape (n,), float
        From :func:`virtual_rangefinder` (cells, radians).
    half_width : float
        Half-width of the corridor the rangefinder came along, cells.

    Returns
    -------
    dict of str to float
        ``front``, ``left``, ``right``, ``diagonal`` in [0, 1].
    """
    capped = np.minimum(ranges, _CAP * half_width)
    diagonal = min(_sector_mean(capped, angles, b) for b in _DIAGONALS)
    return {
        "front": _wall(_sector_mean(capped, angles, _FRONT), half_width),
        "left": _wall(_sector_mean(capped, angles, _LEFT), half_width),
        "right": _wall(_sector_mean(capped, angles, _RIGHT), half_width),
        "diagonal": _wall(diagonal, half_width),
    }


def junction_confidences(walls: dict[str, float]) -> dict[str, float]:
    """Confidence of each intersection type by fuzzy AND (min) and NOT (1 - x) (the CRS report).

    The CRS report's example: D = wall ahead AND wall left AND wall right.

    Parameters
    ----------
    walls : dict of str to float
        From :func:`wall_memberships`.

    Returns
    -------
    dict of str to float
        One confidence in [0, 1] per name in :data:`JUNCTION_TYPES`.
    """
    f, left, right, diag = walls["front"], walls["left"], walls["right"], walls["diagonal"]
    nf, nl, nr = 1.0 - f, 1.0 - left, 1.0 - right
    return {
        "R": min(f, left, nr),
        "L": min(f, right, nl),
        "S": min(nf, left, right),
        "Tr": min(nf, nl, right),
        "Tl": min(nf, left, nr),
        "T": min(f, nl, nr),
        "X": min(nf, nl, nr, diag),
        "D": min(f, left, right),
        "B": min(nf, nl, nr, 1.0 - diag),
    }


def type_exits(junction_type: str, entry: float) -> list[float]:
    """The exits a junction type implies for a robot that came in along ``entry``.

    Parameters
    ----------
    junction_type : str
        One of :data:`JUNCTION_TYPES`.
    entry : float
        Heading from the junction back into the corridor the robot came by, radians.

    Returns
    -------
    list of float
        Headings, radians, the entry first (B gives just the entry).
    """
    ahead = entry + math.pi
    offsets = {
        "R": [-math.pi / 2],
        "L": [math.pi / 2],
        "S": [0.0],
        "Tr": [0.0, math.pi / 2],
        "Tl": [0.0, -math.pi / 2],
        "T": [math.pi / 2, -math.pi / 2],
        "X": [0.0, math.pi / 2, -math.pi / 2],
        "D": [],
        "B": [],
    }
    if junction_type not in offsets:
        raise TopologyError(f"unknown junction type {junction_type!r}; use one of {JUNCTION_TYPES}")
    return [entry] + [ahead + o for o in offsets[junction_type]]


@dataclass(frozen=True)
class JunctionReading:
    """The outcome of classifying one junction.

    Attributes
    ----------
    kind : str or None
        The schemas' node kind (:data:`TYPE_KINDS`); None for a straight corridor.
    junction_type : str
        The winning the CRS report type for the best entry.
    confidence : float
        Mean confidence of ``kind`` over the entries, in [0, 1].
    entry : float
        The entry (cell-axes heading, radians) whose reading supports ``kind`` most.
    confidences : dict of str to float
        Per type, the mean over entries.
    """

    kind: NodeKind | None
    junction_type: str
    confidence: float
    entry: float
    confidences: dict[str, float]


def classify_junction(
    obstacles: NDArray[np.bool_],
    position: Sequence[float],
    entries: Sequence[float],
    half_widths: Sequence[float],
) -> JunctionReading:
    """Classify a junction from every corridor that leads into it.

    For each entry the rangefinder stands at ``position`` facing into the junction (away
    from the entry); the type confidences of the CRS report are summed per node kind over the
    entries and the kind with the largest mean wins (a T seen from its stem reads T, from
    its bar Tr or Tl: all t_junction).

    Parameters
    ----------
    obstacles : ndarray of shape (H, W), bool
    position : sequence of float
        (row, col), cells.
    entries : sequence of float
        Headings from the junction into each corridor that leaves it, cell axes, radians.
    half_widths : sequence of float
        Half-width of each of those corridors, cells.

    Returns
    -------
    JunctionReading
    """
    if len(entries) == 0 or len(entries) != len(half_widths):
        raise TopologyError(
            f"classify_junction needs one half-width per entry and at least one entry, got "
            f"{len(entries)} entries and {len(half_widths)} half-widths"
        )
    # the obstacles around the junction are gathered once, for the longest range wanted
    around = _obstacles_around(obstacles, position, _CAP * max(max(h, 1.0) for h in half_widths))
    per_entry = []
    for entry, half in zip(entries, half_widths, strict=True):
        ranges, angles = _ranges(
            around, entry + math.pi, _CAP * max(half, 1.0), ARCS, FIELD_OF_VIEW
        )
        per_entry.append(junction_confidences(wall_memberships(ranges, angles, max(half, 1.0))))
    mean = {t: float(np.mean([c[t] for c in per_entry])) for t in JUNCTION_TYPES}
    kinds: dict[NodeKind | None, float] = {}
    for t, value in mean.items():
        kind = TYPE_KINDS[t]
        kinds[kind] = kinds.get(kind, 0.0) + value
    best_kind = max(kinds.items(), key=lambda kv: kv[1])[0]
    members = [t for t in JUNCTION_TYPES if TYPE_KINDS[t] == best_kind]
    best_entry, best_type, best_value = 0, members[0], -1.0
    for i, conf in enumerate(per_entry):
        for t in members:
            if conf[t] > best_value:
                best_entry, best_type, best_value = i, t, conf[t]
    return JunctionReading(
        kind=best_kind,
        junction_type=best_type,
        confidence=float(kinds[best_kind]),
        entry=float(entries[best_entry]),
        confidences=mean,
    )
