"""The local occupancy grid fed by a laser scanner: a narrow-beam inverse model along each ray."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robots.local_grid import InverseSonarModel, LocalGrid, LocalGridError, logodds
from robots.types import SonarRingSpec

__all__ = ["InverseLaserModel", "LaserGrid"]


@dataclass(frozen=True)
class InverseLaserModel:
    """Inverse model of a laser beam (Thrun, Burgard and Fox 2005, §9.2, the "inverse range
    sensor model" with a beam of zero width).

    Every cell the ray crosses short of the reading is free (``p_free``); the cell of the
    end point is occupied (``p_occupied``); cells beyond are unchanged. A beam without a
    return (at or beyond the laser's max range) clears its ray up to ``no_return_range``
    and marks nothing occupied. Readings are used up to ``max_range``: farther end points
    are kept as free rays of that length (the wall is too far to place within a cell).

    Attributes
    ----------
    p_occupied, p_free : float
        Inverse-model probabilities (our values: a laser end point is far more certain
        than a sonar echo, so more weight than the sonar's 0.7).
    max_range : float
        Metres.
    no_return_range : float
        Metres.
    clamp : float
        Log-odds bound.
    """

    p_occupied: float = 0.85
    p_free: float = 0.4
    max_range: float = 15.0
    no_return_range: float = 6.0
    clamp: float = 6.0

    def __post_init__(self) -> None:
        if not 0.5 < self.p_occupied < 1.0 or not 0.0 < self.p_free < 0.5:
            raise LocalGridError("p_occupied must be in (0.5, 1) and p_free in (0, 0.5)")
        if self.max_range <= 0 or self.no_return_range <= 0 or self.clamp <= 0:
            raise LocalGridError("max_range, no_return_range and clamp must be positive")

    @functools.cached_property
    def l_occ(self) -> float:
        """Log-odds added at an end point."""
        return logodds(self.p_occupied)

    @functools.cached_property
    def l_free(self) -> float:
        """Log-odds added along a ray (negative)."""
        return logodds(self.p_free)


class LaserGrid(LocalGrid):
    """A :class:`~robots.local_grid.LocalGrid` updated by laser rays instead of sonar cones.

    Parameters
    ----------
    resolution : float
        Cell edge, metres.
    model : InverseLaserModel, optional
    """

    def __init__(self, resolution: float = 0.1, model: InverseLaserModel | None = None) -> None:
        laser = model or InverseLaserModel()
        # the base class clamps every update to its model's bound: give it the laser's
        super().__init__(resolution, InverseSonarModel(clamp=laser.clamp))
        self.laser = laser

    def integrate_scans(
        self,
        poses: NDArray[np.float64],
        ranges: NDArray[np.float64],
        spec: SonarRingSpec,
    ) -> int:
        """Add a batch of laser scans (every beam a ray: free along it, occupied at its end).

        Parameters
        ----------
        poses : ndarray of shape (m, 3)
            Robot poses, map frame (metres, radians).
        ranges : ndarray of shape (m, n)
            Metres; NaN = no reading, ``spec.max_range`` = no return.
        spec : SonarRingSpec
            The laser: beam angles and offsets.

        Returns
        -------
        int
            Cell updates applied.
        """
        poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
        z = np.atleast_2d(np.asarray(ranges, dtype=np.float64))
        if poses.shape[1] != 3 or z.shape != (poses.shape[0], spec.count):
            raise LocalGridError(
                f"poses {poses.shape} and ranges {z.shape} do not fit a laser of {spec.count} beams"
            )
        m = self.laser
        res = self.resolution
        with np.errstate(invalid="ignore"):
            use = np.isfinite(z) & (z >= spec.min_range)
        f_idx, b_idx = np.nonzero(use)
        if f_idx.size == 0:
            return 0
        zz = z[f_idx, b_idx]
        echo = (zz < spec.max_range - 1e-6) & (zz <= m.max_range)
        free_len = np.where(
            echo, zz - 0.5 * res, np.minimum(np.minimum(zz, m.max_range), m.no_return_range)
        )
        th = poses[f_idx, 2]
        c, s = np.cos(th), np.sin(th)
        off = spec.offsets[b_idx]
        sx = poses[f_idx, 0] + c * off[:, 0] - s * off[:, 1]
        sy = poses[f_idx, 1] + s * off[:, 0] + c * off[:, 1]
        beam = th + spec.angles[b_idx]
        ux, uy = np.cos(beam), np.sin(beam)
        # free cells: samples every half cell along each ray, repeats along a ray dropped
        step = 0.5 * res
        counts = np.maximum(0, np.ceil(free_len / step)).astype(np.int64)
        owner = np.repeat(np.arange(zz.size), counts)
        first = np.cumsum(counts) - counts
        d = (np.arange(int(counts.sum())) - first[owner]) * step
        gi = np.floor((sy[owner] + uy[owner] * d) / res).astype(np.int64)
        gj = np.floor((sx[owner] + ux[owner] * d) / res).astype(np.int64)
        if gi.size:
            same = np.zeros(gi.size, dtype=bool)
            same[1:] = (gi[1:] == gi[:-1]) & (gj[1:] == gj[:-1]) & (owner[1:] == owner[:-1])
            gi, gj, owner = gi[~same], gj[~same], owner[~same]
        ei = np.floor((sy[echo] + uy[echo] * zz[echo]) / res).astype(np.int64)
        ej = np.floor((sx[echo] + ux[echo] * zz[echo]) / res).astype(np.int64)
        all_i = np.concatenate([gi, ei])
        all_j = np.concatenate([gj, ej])
        if all_i.size == 0:
            return 0
        delta = np.concatenate(
            [
                np.full(gi.size, m.l_free, dtype=np.float32),
                np.full(ei.size, m.l_occ, dtype=np.float32),
            ]
        )
        self._ensure(int(all_i.min()), int(all_i.max()), int(all_j.min()), int(all_j.max()))
        self._apply(all_i - self._i0, all_j - self._j0, delta)
        return int(all_i.size)
