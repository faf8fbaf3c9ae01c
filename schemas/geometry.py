"""Planar rigid transforms: the one place for poses, angles, composition and pose errors.

Every package imports its pose maths from here (schemas/ imports nothing of the
project, so merging/, robots/, service/ and the command line all may). A pose is a
tuple ``(x, y, theta)``, metres and radians, ``p_parent = R(theta) p_child + (x, y)``
(ROS REP 103: x forward, y left, theta counter-clockwise), with angles in (-pi, pi].
Arrays of poses have shape (n, 3). :class:`schemas.Pose2D` is the wire form
(``Pose2D.of(pose)`` and ``pose2d.as_pose()`` convert).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "IDENTITY",
    "Pose",
    "PoseLike",
    "angle_diff",
    "circular_mean",
    "compose",
    "compose_many",
    "invert",
    "normalize_angle",
    "pose_error",
    "relative",
    "relative_many",
    "rotation_matrix",
    "transform_points",
    "wrap_angle",
]

Pose = tuple[float, float, float]
"""A planar rigid transform (x m, y m, theta rad): p_parent = R(theta) p_child + (x, y)."""

IDENTITY: Pose = (0.0, 0.0, 0.0)
"""The identity transform."""

FloatArray = NDArray[np.float64]
PoseLike = Pose | Sequence[float] | NDArray[np.float64]
"""A pose as a tuple, a list or an array of shape (3,)."""


def normalize_angle(angle: float) -> float:
    """Wrap one angle to (-pi, pi]: the scalar form of :func:`wrap_angle`.

    Parameters
    ----------
    angle : float
        Any finite angle, radians.

    Returns
    -------
    float
        The same direction, radians, in (-pi, pi].
    """
    if -math.pi < angle <= math.pi:  # the common case, and exactly what remainder gives
        return angle
    wrapped = math.remainder(angle, 2.0 * math.pi)  # in [-pi, pi]
    if wrapped <= -math.pi:
        wrapped += 2.0 * math.pi
    return wrapped


def wrap_angle(angle: ArrayLike) -> FloatArray:
    """Wrap angles to (-pi, pi].

    Parameters
    ----------
    angle : array_like of float
        Radians, any shape.

    Returns
    -------
    ndarray of float
        Same shape, radians in (-pi, pi].
    """
    a = np.asarray(angle, dtype=np.float64)
    wrapped = np.mod(a + np.pi, 2.0 * np.pi) - np.pi  # in [-pi, pi)
    return np.where(wrapped <= -np.pi, wrapped + 2.0 * np.pi, wrapped)


def angle_diff(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Signed smallest difference ``a - b`` wrapped to (-pi, pi], element-wise."""
    return wrap_angle(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))


def circular_mean(angles: ArrayLike, weights: ArrayLike | None = None) -> float:
    """Mean direction of angles (radians), optionally weighted; 0 for an empty input."""
    a = np.asarray(angles, dtype=np.float64).ravel()
    if a.size == 0:
        return 0.0
    w = np.ones_like(a) if weights is None else np.asarray(weights, dtype=np.float64).ravel()
    return float(math.atan2(float(np.sum(w * np.sin(a))), float(np.sum(w * np.cos(a)))))


def rotation_matrix(theta: float) -> FloatArray:
    """The 2x2 rotation matrix R(theta), counter-clockwise."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]], dtype=np.float64)


def transform_points(pose: PoseLike, points: ArrayLike) -> FloatArray:
    """Apply ``pose`` to points: ``R(theta) p + t``.

    Parameters
    ----------
    pose : (x, y, theta)
    points : array_like of shape (n, 2)
        Metres, in the child frame.

    Returns
    -------
    ndarray of shape (n, 2)
        Metres, in the parent frame.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    x, y, theta = (float(v) for v in pose)
    out: FloatArray = p @ rotation_matrix(theta).T + np.array([x, y])
    return out


def compose(a: PoseLike, b: PoseLike) -> Pose:
    """The transform ``a ∘ b`` (apply ``b`` first, then ``a``): b's frame in a's parent."""
    ax, ay, at = (float(v) for v in a)
    bx, by, bt = (float(v) for v in b)
    c, s = math.cos(at), math.sin(at)
    return (ax + c * bx - s * by, ay + s * bx + c * by, normalize_angle(at + bt))


def invert(a: PoseLike) -> Pose:
    """The inverse transform: ``compose(invert(a), a)`` is the identity."""
    x, y, theta = (float(v) for v in a)
    c, s = math.cos(theta), math.sin(theta)
    return (-(c * x + s * y), -(-s * x + c * y), normalize_angle(-theta))


def relative(a: PoseLike, b: PoseLike) -> Pose:
    """Pose of ``b`` in the frame of ``a``: ``compose(invert(a), b)``, so ``a ∘ rel = b``.

    Computed directly (``R(-theta_a) (p_b - p_a)``), not through :func:`invert`.
    """
    ax, ay, at = (float(v) for v in a)
    bx, by, bt = (float(v) for v in b)
    c, s = math.cos(at), math.sin(at)
    dx, dy = bx - ax, by - ay
    return (c * dx + s * dy, -s * dx + c * dy, normalize_angle(bt - at))


def compose_many(a: PoseLike, poses: ArrayLike) -> FloatArray:
    """``a ∘ p`` for every pose ``p`` of an array, vectorised.

    Parameters
    ----------
    a : (x, y, theta)
    poses : array_like of shape (n, 3)

    Returns
    -------
    ndarray of shape (n, 3)
    """
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    out = np.empty_like(p)
    out[:, :2] = transform_points(a, p[:, :2])
    out[:, 2] = wrap_angle(float(a[2]) + p[:, 2])
    return out


def relative_many(base: PoseLike, poses: ArrayLike) -> FloatArray:
    """Every pose of an array expressed in the frame of ``base``, vectorised.

    Parameters
    ----------
    base : (x, y, theta)
    poses : array_like of shape (n, 3)

    Returns
    -------
    ndarray of shape (n, 3)
        ``relative(base, p)`` for each row ``p``.
    """
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    bx, by, bt = (float(v) for v in base)
    c, s = math.cos(bt), math.sin(bt)
    dx, dy = p[:, 0] - bx, p[:, 1] - by
    out = np.empty_like(p)
    out[:, 0] = c * dx + s * dy
    out[:, 1] = -s * dx + c * dy
    out[:, 2] = wrap_angle(p[:, 2] - bt)
    return out


def pose_error(estimate: PoseLike, reference: PoseLike) -> tuple[float, float]:
    """Distance between two poses' origins (m) and their absolute rotation difference (rad)."""
    return (
        math.hypot(estimate[0] - reference[0], estimate[1] - reference[1]),
        abs(float(angle_diff(estimate[2], reference[2]))),
    )
