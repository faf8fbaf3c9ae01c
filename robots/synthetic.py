"""Hand-made sensor frames from walls given as line segments, for unit tests of the mapping side.

The ranges are analytic: each transducer reports the nearest wall point inside its cone
(the first echo of an ideal, non-specular sonar), which is what the inverse sonar model
of the CRS report assumes. No noise, no specular reflection: tests add those where they need them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from robots.types import SensorFrame, SonarRingSpec

__all__ = ["cone_ranges", "frames_along", "ring_spec"]

Wall = tuple[tuple[float, float], tuple[float, float]]


def ring_spec(
    count: int = 16,
    radius: float = 0.2,
    cone_width: float = math.radians(50.0),
    min_range: float = 0.03,
    max_range: float = 4.0,
) -> SonarRingSpec:
    """An evenly spaced ring, transducer 0 facing forward (the CRS report's sonar by default).

    Parameters
    ----------
    count : int
        Number of transducers.
    radius : float
        Distance of each transducer from the robot's centre, metres.
    cone_width, min_range, max_range : float
        Beam geometry (radians, metres); defaults from the CRS report §III.B.

    Returns
    -------
    SonarRingSpec
    """
    angles = np.array(
        [math.remainder(2.0 * math.pi * k / count, 2.0 * math.pi) for k in range(count)]
    )
    offsets = radius * np.column_stack([np.cos(angles), np.sin(angles)])
    return SonarRingSpec(
        angles=angles,
        offsets=offsets,
        cone_width=cone_width,
        min_range=min_range,
        max_range=max_range,
    )


def _nearest_in_cone(sx: float, sy: float, beam: float, half: float, wall: Wall) -> float:
    """Distance from (sx, sy) to the nearest point of a wall segment inside a cone, or inf.

    The nearest point of a segment inside a convex cone is the foot of the perpendicular,
    an end point, or where an edge ray of the cone crosses the segment: check all of them.
    """
    (ax, ay), (bx, by) = wall
    ax, ay, bx, by = ax - sx, ay - sy, bx - sx, by - sy
    cos_half = math.cos(half)
    ux, uy = math.cos(beam), math.sin(beam)

    def inside(px: float, py: float) -> bool:
        r = math.hypot(px, py)
        return r > 1e-12 and (px * ux + py * uy) >= r * cos_half - 1e-12

    best = math.inf
    for px, py in ((ax, ay), (bx, by)):
        if inside(px, py):
            best = min(best, math.hypot(px, py))
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    if length2 > 0:
        u = -(ax * dx + ay * dy) / length2
        if 0.0 <= u <= 1.0:
            fx, fy = ax + u * dx, ay + u * dy
            if inside(fx, fy):
                best = min(best, math.hypot(fx, fy))
    for edge in (beam - half, beam + half):
        ex, ey = math.cos(edge), math.sin(edge)
        # solve a + t (b - a) = r e for t in [0, 1], r > 0
        det = dx * ey - dy * ex
        if abs(det) < 1e-12:
            continue
        t = (ay * ex - ax * ey) / det
        r = (dx * ay - dy * ax) / det
        if 0.0 <= t <= 1.0 and r > 0.0:
            best = min(best, r)
    return best


def cone_ranges(
    pose: Sequence[float], walls: Sequence[Wall], spec: SonarRingSpec
) -> NDArray[np.float64]:
    """Ideal first-echo ranges of a ring at a pose among walls.

    Parameters
    ----------
    pose : sequence of 3 floats
        (x, y, theta) of the robot, metres and radians.
    walls : sequence of ((x0, y0), (x1, y1))
        Wall segments, metres.
    spec : SonarRingSpec

    Returns
    -------
    ndarray of shape (n,), float
        Ranges clipped to [min_range, max_range]; max_range means no echo.
    """
    x, y, th = (float(v) for v in pose)
    c, s = math.cos(th), math.sin(th)
    half = spec.cone_width / 2.0
    out = np.empty(spec.count)
    for k in range(spec.count):
        ox, oy = spec.offsets[k]
        sx, sy = x + c * ox - s * oy, y + s * ox + c * oy
        beam = th + float(spec.angles[k])
        best = min((_nearest_in_cone(sx, sy, beam, half, w) for w in walls), default=math.inf)
        out[k] = min(max(best, spec.min_range), spec.max_range)
    return out


def frames_along(
    poses: NDArray[np.float64],
    walls: Sequence[Wall],
    spec: SonarRingSpec,
    *,
    dt: float = 0.1,
    odom_poses: NDArray[np.float64] | None = None,
) -> list[SensorFrame]:
    """Frames for a robot following given true poses among walls.

    Parameters
    ----------
    poses : ndarray of shape (m, 3), float
        True poses, world frame.
    walls : sequence of wall segments
    spec : SonarRingSpec
    dt : float
        Time between frames, seconds.
    odom_poses : ndarray of shape (m, 3), optional
        Dead-reckoned poses; the true poses when omitted.

    Returns
    -------
    list of SensorFrame
    """
    odom = poses if odom_poses is None else odom_poses
    return [
        SensorFrame(
            t=k * dt,
            odom_pose=np.asarray(odom[k], dtype=np.float64),
            ranges=cone_ranges(poses[k], walls, spec),
            sonar=spec,
            compass=None,
            true_pose=np.asarray(poses[k], dtype=np.float64),
        )
        for k in range(poses.shape[0])
    ]
