"""Unicycle kinematics of a differential-drive robot (the CRS report, eqs. 10-15)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from schemas import normalize_angle

__all__ = ["accelerate", "arc_step", "unicycle_arc", "unicycle_step"]


def unicycle_step(pose: ArrayLike, v: float, omega: float, dt: float) -> NDArray[np.float64]:
    """One explicit Euler step of the unicycle model.

    The CRS report, eqs. 12-14 (state of eq. 10 without the speed, which eq. 15 / :func:`accelerate`
    handles)::

        x_{k+1}     = x_k + v_k cos(theta_k) dt        (12)
        y_{k+1}     = y_k + v_k sin(theta_k) dt        (13)
        theta_{k+1} = theta_k + u_{1,k+1} dt           (14), u_1 = omega

    Parameters
    ----------
    pose : array_like of shape (3,)
        ``x, y, theta`` (metres, radians).
    v : float
        Forward speed, m/s.
    omega : float
        Yaw rate, rad/s (counter-clockwise positive).
    dt : float
        Seconds.

    Returns
    -------
    ndarray of shape (3,)
        The new pose, theta wrapped to (-pi, pi].
    """
    x, y, theta = (float(c) for c in np.asarray(pose, dtype=np.float64))
    return np.array(
        [
            x + v * math.cos(theta) * dt,  # eq. 12
            y + v * math.sin(theta) * dt,  # eq. 13
            normalize_angle(theta + omega * dt),  # eq. 14
        ]
    )


def unicycle_arc(pose: ArrayLike, v: float, omega: float, dt: float) -> NDArray[np.float64]:
    """Exact integration of the unicycle over ``dt`` at constant ``v`` and ``omega``.

    The continuous model behind the CRS report eqs. 12-14 (x' = v cos theta, y' = v sin theta,
    theta' = omega) moves along a circular arc of radius v / omega; this is its closed
    form, so a long run of steps does not accumulate Euler error. Same parameters and
    return value as :func:`unicycle_step`.
    """
    x, y, theta = (float(c) for c in np.asarray(pose, dtype=np.float64))
    return np.array(arc_step(x, y, theta, v, omega, dt))


def arc_step(
    x: float, y: float, theta: float, v: float, omega: float, dt: float
) -> tuple[float, float, float]:
    """:func:`unicycle_arc` on plain floats (the simulator's inner loop)."""
    turn = omega * dt
    if abs(turn) < 1e-6:
        # second-order expansion of the arc (midpoint heading)
        mid = theta + 0.5 * turn
        dx, dy = v * dt * math.cos(mid), v * dt * math.sin(mid)
    else:
        radius = v / omega
        dx = radius * (math.sin(theta + turn) - math.sin(theta))
        dy = -radius * (math.cos(theta + turn) - math.cos(theta))
    return (x + dx, y + dy, normalize_angle(theta + turn))


def accelerate(v: float, v_command: float, max_accel: float, dt: float) -> float:
    """The CRS report eq. 15, ``v_{k+1} = v_k + u_2 dt``, with ``|u_2| <= max_accel``.

    Parameters
    ----------
    v : float
        Current speed, m/s.
    v_command : float
        Wanted speed, m/s.
    max_accel : float
        Largest acceleration, m/s^2.
    dt : float
        Seconds.

    Returns
    -------
    float
        The speed after ``dt``.
    """
    u2 = (v_command - v) / dt if dt > 0 else 0.0
    u2 = max(-max_accel, min(max_accel, u2))
    return v + u2 * dt  # eq. 15
