"""Least-squares line segments from sonar hits: the building block of the detectors.

The detectors are those of Dedeoglu et al. 1999 (§2.2.3)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robots.errors import RobotsError
from schemas import normalize_angle

__all__ = [
    "LineFitError",
    "LineSegment",
    "angle_between_lines",
    "fit_line",
    "line_heading",
]


class LineFitError(RobotsError):
    """The points given to :func:`fit_line` are unusable (the message says why)."""


@dataclass(frozen=True)
class LineSegment:
    """A wall segment fitted to hit points (Dedeoglu et al. 1999 §2.2.3).

    Attributes
    ----------
    start, end : ndarray of shape (2,), float
        End points in the frame of the hit points, metres: the extreme projections of
        the points on the fitted line, ``start`` first along ``direction``.
    direction : float
        Heading of the line from ``start`` to ``end``, radians in (-pi, pi].
    rms : float
        Root mean square orthogonal distance of the points from the line, metres: the
        "quantitative measure of the fit" of Dedeoglu et al. 1999.
    count : int
        Number of points the line was fitted to.
    t : float
        Time of the newest point, seconds (segments expire, Dedeoglu et al. 1999 §2.2.3).
    """

    start: NDArray[np.float64]
    end: NDArray[np.float64]
    direction: float
    rms: float
    count: int
    t: float = 0.0

    @property
    def length(self) -> float:
        """Distance from ``start`` to ``end``, metres."""
        return float(np.hypot(*(self.end - self.start)))

    @property
    def midpoint(self) -> NDArray[np.float64]:
        """Centre of the segment, metres, shape (2,)."""
        return (self.start + self.end) / 2.0

    def distance_to(self, point: NDArray[np.float64]) -> float:
        """Signed orthogonal distance of a point from the infinite line, metres.

        Positive on the left of ``direction``.
        """
        c, s = math.cos(self.direction), math.sin(self.direction)
        d = np.asarray(point, dtype=np.float64) - self.start
        return float(c * d[1] - s * d[0])

    def project(self, point: NDArray[np.float64], heading: float) -> float:
        """Coordinate of a point along an axis of the given heading through ``start``, metres."""
        d = np.asarray(point, dtype=np.float64) - self.start
        return float(math.cos(heading) * d[0] + math.sin(heading) * d[1])


def fit_line(
    points: NDArray[np.float64], *, t: float = 0.0, heading_hint: float | None = None
) -> LineSegment:
    """Fit a line to points by orthogonal (total) least squares.

    The line passes through the centroid along the principal eigenvector of the points'
    scatter matrix; the smaller eigenvalue is the mean squared orthogonal residual. This is
    the least-squares line fit of Dedeoglu et al. 1999 §2.2.3, made insensitive to the line's
    direction
    (ordinary least squares on y(x) fails for walls parallel to y).

    Parameters
    ----------
    points : ndarray of shape (n, 2), float
        Hit points, metres; n >= 2 and not all equal.
    t : float
        Time stamp given to the segment, seconds.
    heading_hint : float, optional
        Orient the segment so that its direction is within 90 degrees of this heading
        (e.g. the robot's heading, so that left and right walls point the same way).

    Returns
    -------
    LineSegment

    Raises
    ------
    LineFitError
        Fewer than two points, non-finite values, or all points equal.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise LineFitError(f"points must have shape (n, 2), got {pts.shape}")
    if pts.shape[0] < 2:
        raise LineFitError(f"a line needs at least 2 points, got {pts.shape[0]}")
    if not np.isfinite(pts).all():
        raise LineFitError("points contain NaN or infinite values")
    centroid = pts.mean(axis=0)
    centred = pts - centroid
    scatter = centred.T @ centred / pts.shape[0]
    eigenvalues, eigenvectors = np.linalg.eigh(scatter)  # ascending order
    if eigenvalues[1] <= 1e-18:
        raise LineFitError("all points are equal: no line direction")
    axis = eigenvectors[:, 1]
    if (
        heading_hint is not None
        and axis[0] * math.cos(heading_hint) + axis[1] * math.sin(heading_hint) < 0.0
    ):
        axis = -axis
    along = centred @ axis
    start = centroid + axis * along.min()
    end = centroid + axis * along.max()
    rms = math.sqrt(max(float(eigenvalues[0]), 0.0))
    return LineSegment(
        start=start,
        end=end,
        direction=normalize_angle(math.atan2(float(axis[1]), float(axis[0]))),
        rms=rms,
        count=int(pts.shape[0]),
        t=t,
    )


def line_heading(direction: float) -> float:
    """The undirected heading of a line, radians in [0, pi)."""
    return direction % math.pi


def angle_between_lines(a: float, b: float) -> float:
    """Smallest angle between two undirected lines of headings a and b, radians in [0, pi/2]."""
    d = abs((a - b) % math.pi)
    return min(d, math.pi - d)
