"""Scoring the merge against ground truth: true relative poses and pose errors."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from schemas import Pose2D
from schemas.geometry import pose_error as planar_pose_error
from schemas.geometry import relative

__all__ = ["PoseError", "pose_array", "pose_error", "true_relative_pose"]


@dataclass(frozen=True)
class PoseError:
    """How far an estimated pose is from the true one.

    Attributes
    ----------
    estimated, true : ndarray of shape (3,)
        ``x, y, theta`` (metres, radians).
    translation : float
        Distance between the two positions, metres.
    rotation : float
        Absolute heading difference, radians in [0, pi].
    """

    estimated: NDArray[np.float64]
    true: NDArray[np.float64]
    translation: float
    rotation: float


def pose_array(pose: Pose2D) -> NDArray[np.float64]:
    """``x, y, theta`` of a wire pose, shape (3,)."""
    return np.array([pose.x, pose.y, pose.theta], dtype=np.float64)


def true_relative_pose(world_from_a: ArrayLike, world_from_b: ArrayLike) -> NDArray[np.float64]:
    """True pose of frame B in frame A, from both frames' true poses in the world.

    Parameters
    ----------
    world_from_a, world_from_b : array_like of shape (3,)
        ``x, y, theta`` of each robot's map frame in the world (``RobotMapper.truth``).

    Returns
    -------
    ndarray of shape (3,)
        ``inverse(world_from_a) (+) world_from_b``.
    """
    a = np.asarray(world_from_a, dtype=np.float64)
    b = np.asarray(world_from_b, dtype=np.float64)
    return np.array(relative(a, b), dtype=np.float64)


def pose_error(estimated: ArrayLike, true: ArrayLike) -> PoseError:
    """Translation and rotation error of an estimated pose.

    Parameters
    ----------
    estimated, true : array_like of shape (3,)
        ``x, y, theta`` in the same frame (metres, radians).
    """
    est = np.asarray(estimated, dtype=np.float64).reshape(3)
    tru = np.asarray(true, dtype=np.float64).reshape(3)
    translation, rotation = planar_pose_error(est, tru)
    return PoseError(estimated=est, true=tru, translation=translation, rotation=rotation)
