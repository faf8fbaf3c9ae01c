"""Rotation hypotheses from the Hough spectra of two maps' walls (Carpin 2008)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from merging.grid_registration.config import GridRegistrationConfig
from schemas.geometry import wrap_angle

__all__ = ["hough_spectrum", "rotation_hypotheses"]


def hough_spectrum(
    points: NDArray[np.float64], resolution: float, bins: int
) -> NDArray[np.float64]:
    """Hough spectrum of a point set: for each line direction, how concentrated the walls are.

    Carpin 2008 (eq. 2): ``HS(theta) = sum_rho H(rho, theta)^2`` over the Hough transform
    ``H`` of the occupied cells, with ``rho = x cos(theta) + y sin(theta)`` binned at the
    grid's resolution. Long straight walls at direction ``theta + pi/2`` give a peak at
    ``theta``. The spectrum has period pi and does not depend on translation.

    Parameters
    ----------
    points : ndarray of shape (n, 2)
        Wall cell centres, metres.
    resolution : float
        Bin width of ``rho``, metres.
    bins : int
        Number of direction bins over [0, pi).

    Returns
    -------
    ndarray of shape (bins,)
        Normalised to unit maximum (zeros for no points).
    """
    spectrum = np.zeros(bins)
    if points.shape[0] == 0:
        return spectrum
    centred = points - points.mean(axis=0)
    theta = np.arange(bins) * (math.pi / bins)
    rho = centred @ np.vstack([np.cos(theta), np.sin(theta)])  # (n, bins)
    cells = np.floor(rho / resolution).astype(np.int64)
    cells -= cells.min()
    span = int(cells.max()) + 1
    flat = cells + span * np.arange(bins)[None, :]
    hist = np.bincount(flat.ravel(), minlength=span * bins).reshape(bins, span)
    spectrum = np.sum(hist.astype(np.float64) ** 2, axis=1)
    top = float(spectrum.max())
    return np.asarray(spectrum / top if top > 0 else spectrum, dtype=np.float64)


def _top_peaks(values: NDArray[np.float64], count: int, separation: int) -> NDArray[np.int64]:
    """Indices of the ``count`` highest circular local maxima at least ``separation`` apart."""
    n = values.shape[0]
    order = np.argsort(-values, kind="stable")
    chosen: list[int] = []
    for k in order.tolist():
        if all(min((k - c) % n, (c - k) % n) > separation for c in chosen):
            chosen.append(k)
            if len(chosen) >= count:
                break
    return np.asarray(chosen, dtype=np.int64)


def rotation_hypotheses(
    walls_a: NDArray[np.float64],
    walls_b: NDArray[np.float64],
    resolution: float,
    config: GridRegistrationConfig,
    *,
    compass: bool = False,
) -> NDArray[np.float64]:
    """Candidate rotations of map B into map A, radians, strongest first.

    The circular cross-correlation of the two Hough spectra (Carpin 2008, eq. 3) peaks at
    the rotation that lays B's wall directions on A's, modulo pi. Each of the
    ``rotation_peaks`` strongest local maxima gives two hypotheses, theta and theta + pi;
    in an orthogonal building the spectrum repeats every pi/2, so the 90-degree
    alternatives appear as peaks of their own and are kept as separate hypotheses (the
    translation search tells them apart). ``rotation_neighbours`` bins either side of each
    peak are added to absorb the bin width. Compass maps (``compass``) differ by a small
    rotation only: the hypotheses are the bins within ``compass_tolerance`` of zero.

    Parameters
    ----------
    walls_a, walls_b : ndarray of shape (n, 2)
        Wall points of the two maps in their own frames, metres.
    resolution : float
        Bin width of ``rho`` for the spectra, metres.
    config : GridRegistrationConfig
    compass : bool
        Both maps are compass-referenced.

    Returns
    -------
    ndarray of shape (m,)
        Rotations in (-pi, pi], without duplicates.
    """
    step = config.rotation_step
    if compass:
        half = math.floor(config.compass_tolerance / step)
        return np.asarray(wrap_angle(step * np.arange(-half, half + 1)), dtype=np.float64)
    bins = max(4, round(math.pi / step))
    hs_a = hough_spectrum(walls_a, resolution, bins)
    hs_b = hough_spectrum(walls_b, resolution, bins)
    # cc[k] = sum_j HS_B(j) HS_A(j + k): B's direction j lands on A's j + k.
    cc = np.real(np.fft.ifft(np.fft.fft(hs_a) * np.conj(np.fft.fft(hs_b))))
    # The cross-correlation is broad when the views are partial and bent; the differences
    # of the two spectra's dominant wall directions are sharp. Both are kept.
    lags = _top_peaks(cc, config.rotation_peaks, bins // 12)
    dom_a = _top_peaks(hs_a, config.rotation_peaks, bins // 12)
    dom_b = _top_peaks(hs_b, config.rotation_peaks, bins // 12)
    lags = np.concatenate([lags, ((dom_a[:, None] - dom_b[None, :]) % bins).ravel()])
    kept: list[int] = []
    for k in lags.tolist():  # lags closer than the neighbourhood are one hypothesis
        if all(min((k - c) % bins, (c - k) % bins) > config.rotation_neighbours for c in kept):
            kept.append(k)
    out: list[float] = []
    for k in kept:
        for d in range(-config.rotation_neighbours, config.rotation_neighbours + 1):
            base = (k + d) * math.pi / bins
            out.extend([base, base + math.pi])
    angles = np.asarray(wrap_angle(np.asarray(out)), dtype=np.float64)
    _, first = np.unique(np.round(angles / (step / 4)), return_index=True)
    return angles[np.sort(first)]
