"""Landmarks from laser line segments (corners, T and X junctions, dead ends, doors), tracked.

Per scan, :func:`detect_landmarks` reads the wall segments of :mod:`robots.laser_lines`:

- a *corner* where two segments meet at 60-120 degrees (the meeting point within
  ``corner_reach`` of an end of each);
- a gap between two collinear segments of one wall that the laser sees through (the
  beams between the gap's ends reach beyond the wall): a *door* when it is 0.6-1.3 m
  wide, a side corridor when wider (up to 4 m), which makes a *T junction*, or an *X
  junction* when the opposite wall has a side corridor at the same place;
- a *dead end* where a wall across the robot's heading joins two parallel walls on
  either side of it (a corridor that comes to an end, Dedeoglu et al. 1999 §2.2.3).

:class:`LaserLandmarkTracker` places the detections in the map frame, clusters them, and
decides a landmark once it was seen in ``min_sightings`` scans, and again after the robot
went away (``revisit_distance``) and came back, so that the mapper can count revisits and
relocalize (Dedeoglu et al. 1999 §2.3.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from robots.landmark_tracker import LandmarkObservation
from robots.laser_lines import LaserLinesConfig, scan_lines
from robots.lines import LineSegment, angle_between_lines
from robots.relocalization import JUNCTION_KINDS
from robots.types import SonarRingSpec
from schemas import NodeKind, normalize_angle

__all__ = [
    "LaserDetection",
    "LaserLandmarkConfig",
    "LaserLandmarkTracker",
    "detect_landmarks",
]


@dataclass(frozen=True)
class LaserLandmarkConfig:
    """Detector and tracker thresholds (our values).

    Attributes
    ----------
    lines : LaserLinesConfig
    corner_angle : float
        Least angle between the two walls of a corner, radians (up to pi minus it).
    corner_reach : float
        The walls' meeting point lies within this of an end of each, metres.
    collinear_angle, collinear_offset : float
        Two segments are one wall when their directions differ by less than the angle and
        the second's ends lie within the offset of the first's line, radians and metres.
    door_width, opening_width : tuple of float
        Gap widths of a door and of a side corridor, metres.
    see_through : float
        A gap's beams must reach this far beyond the wall line, metres.
    corridor_width : tuple of float
        Distance between the two side walls of a dead end, metres.
    max_distance : float
        Detections farther from the robot are ignored, metres.
    cluster_radius : float
        Detections within this of a cluster's mean are the same landmark, metres.
    min_sightings : int
        Scans that must see a landmark before it is decided.
    revisit_distance : float
        After the robot went this far from a decided landmark, seeing it again decides it
        again (a revisit), metres.
    """

    lines: LaserLinesConfig = field(default_factory=LaserLinesConfig)
    corner_angle: float = math.radians(60.0)
    corner_reach: float = 0.3
    collinear_angle: float = math.radians(8.0)
    collinear_offset: float = 0.15
    door_width: tuple[float, float] = (0.6, 1.3)
    opening_width: tuple[float, float] = (1.3, 4.0)
    see_through: float = 0.5
    corridor_width: tuple[float, float] = (0.9, 3.5)
    max_distance: float = 6.0
    cluster_radius: float = 0.6
    min_sightings: int = 3
    revisit_distance: float = 8.0


@dataclass(frozen=True)
class LaserDetection:
    """One landmark seen in one scan, in the robot frame.

    Attributes
    ----------
    kind : str
    x, y : float
        Metres, robot frame.
    exits : tuple of float
        Headings of the ways out, radians, robot frame.
    width : float
        Gap or corridor width, metres (0 for corners).
    """

    kind: NodeKind
    x: float
    y: float
    exits: tuple[float, ...]
    width: float = 0.0


def _intersection(a: LineSegment, b: LineSegment) -> NDArray[np.float64] | None:
    da = np.array([math.cos(a.direction), math.sin(a.direction)])
    db = np.array([math.cos(b.direction), math.sin(b.direction)])
    den = da[0] * db[1] - da[1] * db[0]
    if abs(den) < 1e-9:
        return None
    w = b.start - a.start
    s = (w[0] * db[1] - w[1] * db[0]) / den
    out: NDArray[np.float64] = a.start + s * da
    return out


def _far_end(seg: LineSegment, p: NDArray[np.float64]) -> NDArray[np.float64]:
    ds = float(np.hypot(*(seg.start - p)))
    de = float(np.hypot(*(seg.end - p)))
    return seg.end if de >= ds else seg.start


def _near_dist(seg: LineSegment, p: NDArray[np.float64]) -> float:
    return min(float(np.hypot(*(seg.start - p))), float(np.hypot(*(seg.end - p))))


def _corners(segs: list[LineSegment], cfg: LaserLandmarkConfig) -> list[LaserDetection]:
    out: list[LaserDetection] = []
    for i in range(len(segs)):
        for j in range(i + 1, len(segs)):
            a, b = segs[i], segs[j]
            if angle_between_lines(a.direction, b.direction) < cfg.corner_angle:
                continue
            p = _intersection(a, b)
            if p is None:
                continue
            if _near_dist(a, p) > cfg.corner_reach or _near_dist(b, p) > cfg.corner_reach:
                continue
            fa, fb = _far_end(a, p) - p, _far_end(b, p) - p
            exits = (math.atan2(fa[1], fa[0]), math.atan2(fb[1], fb[0]))
            out.append(LaserDetection("corner", float(p[0]), float(p[1]), exits))
    return out


def _collinear(a: LineSegment, b: LineSegment, cfg: LaserLandmarkConfig) -> bool:
    if angle_between_lines(a.direction, b.direction) > cfg.collinear_angle:
        return False
    n = np.array([-math.sin(a.direction), math.cos(a.direction)])
    off = [abs(float(n @ (q - a.start))) for q in (b.start, b.end)]
    return max(off) <= cfg.collinear_offset


def _gaps(
    segs: list[LineSegment],
    points: NDArray[np.float64],
    cfg: LaserLandmarkConfig,
) -> list[tuple[LaserDetection, float, float]]:
    """Doors and side openings: (detection, wall offset, along-wall position) per gap."""
    out: list[tuple[LaserDetection, float, float]] = []
    ranges = np.hypot(points[:, 0], points[:, 1]) if points.size else np.zeros(0)
    bearings = np.arctan2(points[:, 1], points[:, 0]) if points.size else np.zeros(0)
    for i in range(len(segs)):
        for j in range(i + 1, len(segs)):
            a, b = segs[i], segs[j]
            if not _collinear(a, b, cfg):
                continue
            u = np.array([math.cos(a.direction), math.sin(a.direction)])
            # the facing ends along the wall
            ta = sorted(float(u @ q) for q in (a.start, a.end))
            tb = sorted(float(u @ q) for q in (b.start, b.end))
            if ta[1] <= tb[0]:
                lo, hi = ta[1], tb[0]
            elif tb[1] <= ta[0]:
                lo, hi = tb[1], ta[0]
            else:
                continue
            width = hi - lo
            if not cfg.door_width[0] <= width <= cfg.opening_width[1]:
                continue
            if width > cfg.door_width[1] and angle_between_lines(a.direction, 0.0) > math.radians(
                35.0
            ):
                # a side corridor opens in a wall along the robot's way, not across it
                # (the far walls of a crossing's two side corridors line up across it)
                continue
            n = np.array([-u[1], u[0]])
            offset = float(n @ a.start)  # signed distance of the wall from the robot
            mid = lo + 0.5 * width
            centre = u * mid + n * offset
            dist = math.hypot(centre[0], centre[1])
            if dist > cfg.max_distance or abs(offset) < 0.2:
                continue
            # the beams that cross the gap must reach beyond the wall line (see-through)
            e0, e1 = u * (lo + 0.1) + n * offset, u * (hi - 0.1) + n * offset
            b0, b1 = math.atan2(e0[1], e0[0]), math.atan2(e1[1], e1[0])
            span = math.remainder(b1 - b0, 2 * math.pi)
            rel = np.remainder(bearings - b0, 2 * math.pi)
            if span < 0:
                rel = np.remainder(b0 - bearings, 2 * math.pi)
            inside = rel <= abs(span)
            if not inside.any():
                continue  # no return at all through the gap: seen through to max range
            # distance along each beam to the wall line
            cosn = np.abs(np.cos(bearings[inside] - math.atan2(n[1], n[0])))
            to_wall = abs(offset) / np.maximum(cosn, 1e-6)
            if np.median(ranges[inside] - to_wall) < cfg.see_through:
                continue
            away = math.atan2(n[1], n[0]) if offset > 0 else math.atan2(-n[1], -n[0])
            if width <= cfg.door_width[1]:
                det = LaserDetection(
                    "door", float(centre[0]), float(centre[1]), (away, away + math.pi), width
                )
            else:
                exits = (math.atan2(u[1], u[0]), math.atan2(-u[1], -u[0]), away)
                det = LaserDetection("t_junction", float(centre[0]), float(centre[1]), exits, width)
            out.append((det, offset, mid))
    return out


def _dead_ends(segs: list[LineSegment], cfg: LaserLandmarkConfig) -> list[LaserDetection]:
    """A wall across the way ahead whose ends meet two parallel side walls."""
    out: list[LaserDetection] = []
    for k, end in enumerate(segs):
        mid = end.midpoint
        if mid[0] <= 0.5 or math.hypot(mid[0], mid[1]) > cfg.max_distance:
            continue
        # across the heading: the wall's direction within 30 degrees of the y axis
        if angle_between_lines(end.direction, math.pi / 2) > math.radians(30.0):
            continue
        sides = []
        for q in (end.start, end.end):
            for m, side in enumerate(segs):
                if m == k or angle_between_lines(side.direction, end.direction) < math.radians(
                    60.0
                ):
                    continue
                if _near_dist(side, q) <= cfg.corner_reach and side.length >= 1.0:
                    sides.append(side)
                    break
        if len(sides) != 2 or not cfg.corridor_width[0] <= end.length <= cfg.corridor_width[1]:
            continue
        back = math.atan2(-mid[1], -mid[0])
        out.append(LaserDetection("dead_end", float(mid[0]), float(mid[1]), (back,), end.length))
    return out


def detect_landmarks(
    ranges: NDArray[np.float64],
    spec: SonarRingSpec,
    config: LaserLandmarkConfig | None = None,
) -> list[LaserDetection]:
    """Landmarks of one laser scan, robot frame (see the module docstring).

    Parameters
    ----------
    ranges : ndarray of shape (n,)
        Metres; ``spec.max_range`` = no return.
    spec : SonarRingSpec
        The laser.
    config : LaserLandmarkConfig, optional

    Returns
    -------
    list of LaserDetection
    """
    cfg = config or LaserLandmarkConfig()
    segs = scan_lines(ranges, spec, cfg.lines)
    z = np.asarray(ranges, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(z)
    zz = np.where(ok, np.minimum(z, spec.max_range), spec.max_range)
    pts = np.column_stack(
        [
            spec.offsets[:, 0] + zz * np.cos(spec.angles),
            spec.offsets[:, 1] + zz * np.sin(spec.angles),
        ]
    )
    out: list[LaserDetection] = []
    gaps = _gaps(segs, pts, cfg)
    # a side corridor on both walls at the same place is a crossing (X junction)
    used: set[int] = set()
    for i, (da, off_a, _mid_a) in enumerate(gaps):
        if da.kind != "t_junction" or i in used:
            continue
        for j, (db, off_b, _mid_b) in enumerate(gaps):
            if j == i or db.kind != "t_junction" or j in used:
                continue
            across = math.hypot(da.x - db.x, da.y - db.y) < abs(off_a) + abs(off_b) + 0.5
            if off_a * off_b < 0 and across:
                x, y = 0.5 * (da.x + db.x), 0.5 * (da.y + db.y)
                exits = (*da.exits, normalize_angle(da.exits[2] + math.pi))
                out.append(LaserDetection("x_junction", x, y, exits, da.width))
                used |= {i, j}
                break
    out.extend(d for k, (d, _, _) in enumerate(gaps) if k not in used)
    taken = [(d.x, d.y) for d in out if d.kind in JUNCTION_KINDS]
    for c in _corners(segs, cfg):
        # the corners of a side corridor's mouth belong to its junction
        if math.hypot(c.x, c.y) > cfg.max_distance:
            continue
        if any(math.hypot(c.x - x, c.y - y) < 2.5 for x, y in taken):
            continue
        out.append(c)
    out.extend(_dead_ends(segs, cfg))
    return out


@dataclass
class _Cluster:
    kind: NodeKind
    sx: float
    sy: float
    n: int
    exits: list[float]
    width: float
    decided: bool = False
    away: bool = False
    fresh: int = 0  # sightings since the robot came back

    @property
    def xy(self) -> tuple[float, float]:
        return (self.sx / self.n, self.sy / self.n)


def _same_kind(a: str, b: str) -> bool:
    return a == b or (a in JUNCTION_KINDS and b in JUNCTION_KINDS and "corner" not in (a, b))


class LaserLandmarkTracker:
    """Clusters per-scan detections in the map frame and decides landmarks.

    Parameters
    ----------
    spec : SonarRingSpec
        The laser.
    config : LaserLandmarkConfig, optional
    """

    def __init__(self, spec: SonarRingSpec, config: LaserLandmarkConfig | None = None) -> None:
        self.spec = spec
        self.config = config or LaserLandmarkConfig()
        self.clusters: list[_Cluster] = []

    def shift(self, delta: NDArray[np.float64]) -> None:
        """The pose estimate moved by ``delta`` (x, y metres): move the clusters with it."""
        for c in self.clusters:
            c.sx += float(delta[0]) * c.n
            c.sy += float(delta[1]) * c.n

    def update(
        self, t: float, pose: NDArray[np.float64], ranges: NDArray[np.float64]
    ) -> list[LandmarkObservation]:
        """Consume one scan taken at ``pose`` (map frame); return the landmarks decided.

        Parameters
        ----------
        t : float
            Seconds.
        pose : ndarray of shape (3,)
            The robot's (matched) pose, map frame.
        ranges : ndarray of shape (n,)
            Metres.
        """
        cfg = self.config
        c, s = math.cos(pose[2]), math.sin(pose[2])
        px, py = float(pose[0]), float(pose[1])
        for cl in self.clusters:
            x, y = cl.xy
            if cl.decided and math.hypot(x - px, y - py) > cfg.revisit_distance:
                cl.away, cl.fresh = True, 0
        out: list[LandmarkObservation] = []
        for det in detect_landmarks(ranges, self.spec, cfg):
            x = px + c * det.x - s * det.y
            y = py + s * det.x + c * det.y
            exits = [normalize_angle(e + float(pose[2])) for e in det.exits]
            best: _Cluster | None = None
            best_d = cfg.cluster_radius
            for cl in self.clusters:
                if not _same_kind(cl.kind, det.kind):
                    continue
                cx, cy = cl.xy
                d = math.hypot(cx - x, cy - y)
                if d <= best_d:
                    best, best_d = cl, d
            if best is None:
                best = _Cluster(det.kind, x, y, 1, exits, det.width)
                self.clusters.append(best)
            else:
                best.sx += x
                best.sy += y
                best.n += 1
                if len(exits) > len(best.exits):
                    best.kind, best.exits = det.kind, exits
            best.fresh += 1
            due = (not best.decided and best.n >= cfg.min_sightings) or (
                best.decided and best.away and best.fresh >= cfg.min_sightings
            )
            if due:
                bx, by = best.xy
                if best.decided:
                    # a revisit: where it is seen now, so relocalization sees the drift
                    bx, by = x, y
                best.decided, best.away = True, False
                visited = best.kind != "door" and math.hypot(bx - px, by - py) < 2.5
                out.append(
                    LandmarkObservation(
                        kind=best.kind,
                        x=bx,
                        y=by,
                        exits=tuple(best.exits),
                        t=t,
                        visited=visited,
                        heading=float(pose[2]),
                        width=best.width,
                    )
                )
        return out
