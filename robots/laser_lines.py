"""Wall line segments of one laser scan by split-and-merge (iterative end-point fit)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robots.lines import LineSegment, angle_between_lines, fit_line
from robots.scan_matching import scan_points
from robots.types import SonarRingSpec

__all__ = ["LaserLinesConfig", "extract_lines", "scan_lines", "split_clusters"]


@dataclass(frozen=True)
class LaserLinesConfig:
    """Split-and-merge thresholds (our values, for a 1-degree laser indoors).

    Attributes
    ----------
    jump, jump_ratio : float
        Consecutive end points farther apart than ``jump + jump_ratio * range`` belong to
        different clusters (a range discontinuity), metres and metres per metre.
    split_distance : float
        A cluster is split at its point farthest from the chord between its end points
        while that point is farther than this, metres (Nguyen et al. 2005, split-and-merge).
    merge_angle : float
        Neighbouring segments of a cluster whose directions differ by less than this are
        merged when the merged fit stays within ``split_distance`` rms, radians.
    min_points : int
        Segments of fewer points are dropped.
    min_length : float
        Segments shorter than this are dropped, metres.
    max_range : float
        End points farther than this are not used, metres.
    """

    jump: float = 0.2
    jump_ratio: float = 0.05
    split_distance: float = 0.05
    merge_angle: float = math.radians(6.0)
    min_points: int = 5
    min_length: float = 0.4
    max_range: float = 15.0


def split_clusters(
    points: NDArray[np.float64],
    beams: NDArray[np.intp],
    config: LaserLinesConfig,
    wrap_beams: int | None = None,
) -> list[NDArray[np.intp]]:
    """Indices of runs of consecutive end points without a range jump or a missing beam.

    Parameters
    ----------
    points : ndarray of shape (k, 2)
        End points in scan order, metres.
    beams : ndarray of shape (k,), int
        Their beam indices.
    config : LaserLinesConfig
    wrap_beams : int, optional
        The laser's beam count when its scan closes on itself (a full circle): the run
        through the last and first beams is then one cluster.

    Returns
    -------
    list of ndarray of int
        Index arrays into ``points``, in scan order.
    """
    k = points.shape[0]
    if k == 0:
        return []
    gap = np.linalg.norm(np.diff(points, axis=0), axis=1)
    rng = np.linalg.norm(points, axis=1)
    limit = config.jump + config.jump_ratio * np.minimum(rng[:-1], rng[1:])
    breaks = np.nonzero((gap > limit) | (np.diff(beams) > 2))[0] + 1
    runs = np.split(np.arange(k), breaks)
    if wrap_beams is not None and len(runs) > 1:
        first, last = runs[0], runs[-1]
        seam = float(np.linalg.norm(points[first[0]] - points[last[-1]]))
        r = min(rng[first[0]], rng[last[-1]])
        wraps = beams[first[0]] + wrap_beams - beams[last[-1]] <= 2
        if wraps and seam <= config.jump + config.jump_ratio * r:
            runs = [np.concatenate([last, first]), *runs[1:-1]]
    return [idx for idx in runs if idx.size >= 2]


def _split(points: NDArray[np.float64], threshold: float) -> list[tuple[int, int]]:
    """Iterative end-point fit: [start, end) index ranges whose chords fit within threshold."""
    out: list[tuple[int, int]] = []
    stack = [(0, points.shape[0])]
    while stack:
        a, b = stack.pop()
        if b - a <= 2:
            out.append((a, b))
            continue
        p0, p1 = points[a], points[b - 1]
        d = p1 - p0
        norm = math.hypot(d[0], d[1])
        rel = points[a:b] - p0
        if norm < 1e-9:
            dist = np.hypot(rel[:, 0], rel[:, 1])
        else:
            dist = np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0]) / norm
        i = int(np.argmax(dist))
        if dist[i] > threshold and 0 < i < b - a - 1:
            stack.append((a + i, b))
            stack.append((a, a + i + 1))
        else:
            out.append((a, b))
    out.sort()
    return out


def extract_lines(
    points: NDArray[np.float64],
    beams: NDArray[np.intp],
    config: LaserLinesConfig | None = None,
    wrap_beams: int | None = None,
) -> list[LineSegment]:
    """Line segments of a scan's end points by split-and-merge.

    Clusters at range jumps (:func:`split_clusters`), splits each by iterative end-point
    fit, merges neighbours of similar direction, and fits each piece by total least
    squares (:func:`robots.lines.fit_line`).

    Parameters
    ----------
    points : ndarray of shape (k, 2)
        End points in scan order (robot or map frame), metres.
    beams : ndarray of shape (k,), int
        Their beam indices.
    config : LaserLinesConfig, optional
    wrap_beams : int, optional
        See :func:`split_clusters`.

    Returns
    -------
    list of LineSegment
        In scan order; each segment's ``count`` is its number of points and its ``t`` the
        index of its first point in ``points`` (for callers that need the points back).
    """
    cfg = config or LaserLinesConfig()
    segments: list[LineSegment] = []
    members: list[NDArray[np.intp]] = []
    for cluster in split_clusters(points, beams, cfg, wrap_beams):
        pts = points[cluster]
        pieces = _split(pts, cfg.split_distance)
        merged: list[tuple[int, int]] = []
        for a, b in pieces:
            if merged:
                pa, pb = merged[-1]
                if b - a >= 2 and pb - pa >= 2:
                    prev = fit_line(pts[pa:pb])
                    cur = fit_line(pts[a:b])
                    if angle_between_lines(prev.direction, cur.direction) < cfg.merge_angle:
                        both = fit_line(pts[pa:b])
                        if both.rms < cfg.split_distance:
                            merged[-1] = (pa, b)
                            continue
            merged.append((a, b))
        for a, b in merged:
            if b - a < cfg.min_points:
                continue
            seg = fit_line(pts[a:b], t=float(cluster[a]))
            if seg.length >= cfg.min_length:
                segments.append(seg)
                members.append(cluster[a:b])
    if wrap_beams is not None and len(segments) >= 3:
        # a full circle: the wall through the seam may have come out as two pieces
        joined = np.concatenate([members[-1], members[0]])
        gap = float(np.linalg.norm(points[members[-1][-1]] - points[members[0][0]]))
        if gap <= cfg.jump and (
            angle_between_lines(segments[-1].direction, segments[0].direction) < cfg.merge_angle
        ):
            seg = fit_line(points[joined], t=float(joined[0]))
            if seg.rms < cfg.split_distance:
                segments = [seg, *segments[1:-1]]
    return segments


def scan_lines(
    ranges: NDArray[np.float64], spec: SonarRingSpec, config: LaserLinesConfig | None = None
) -> list[LineSegment]:
    """Line segments of one scan in the robot frame (see :func:`extract_lines`).

    Parameters
    ----------
    ranges : ndarray of shape (n,)
        Metres; ``spec.max_range`` = no return.
    spec : SonarRingSpec
        The laser (any number of beams, any field of view).
    config : LaserLinesConfig, optional
    """
    cfg = config or LaserLinesConfig()
    pts, beams = scan_points(ranges, spec, min_range=spec.min_range, max_range=cfg.max_range)
    seam = math.remainder(float(spec.angles[0] - spec.angles[-1]), 2 * math.pi)
    spacing = abs(float(spec.angles[1] - spec.angles[0])) if spec.count > 1 else 0.0
    full_circle = spec.count > 2 and abs(abs(seam) - spacing) < 0.5 * spacing
    return extract_lines(pts, beams, cfg, spec.count if full_circle else None)
