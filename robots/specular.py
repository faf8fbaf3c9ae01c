"""Rejection of specular sonar readings: acceptability and agreeability (ConForM report §4.1.1)."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robots.errors import RobotsError
from robots.types import SonarRingSpec

__all__ = ["SpecularFilterError", "neighbour_indices", "specular_keep_mask"]

# The CRS report §III.B: the sonar's measurement standard deviation, 0.01 m.
SEED003_SIGMA = 0.01
# How many standard deviations of range noise a neighbour's reading may differ from the
# bounds implied by a reading (the ConForM report: "taking cognisance of the natural error range of
# the sensor"; the seed gives no number, 3 sigma is our choice).
DEFAULT_SIGMAS = 3.0
# Cone-geometry slack added to the bounds, metres: hit points are only known to lie
# somewhere on the arc, and ring offsets make the arcs of neighbours differ slightly.
DEFAULT_SLACK = 0.05
# Steepest incidence on a wall that still returns an echo, radians (our choice: sonar echoes
# vanish at grazing incidence; the ConForM report gives no number).
DEFAULT_MAX_INCIDENCE = math.radians(60.0)
# A neighbour reports free space when its range is at least this fraction of max_range
# (the ConForM report gives no number; 0.95 treats "no echo" and near-maximal echoes alike).
FREE_FRACTION = 0.95


class SpecularFilterError(RobotsError):
    """The readings do not fit the sonar ring (the message says how)."""


def neighbour_indices(spec: SonarRingSpec) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The transducers on either side of each transducer around the ring.

    Parameters
    ----------
    spec : SonarRingSpec

    Returns
    -------
    previous, following : ndarray of shape (n,), int
        For transducer i, the index of the neighbour with the next smaller and the next
        larger pointing angle (the ring wraps around). -1 where the neighbour's cone does
        not overlap transducer i's cone, so that it cannot vouch for the reading.
    """
    angles = np.asarray(spec.angles, dtype=np.float64)
    n = angles.shape[0]
    order = np.argsort(np.mod(angles, 2.0 * math.pi))
    rank = np.empty(n, dtype=np.intp)
    rank[order] = np.arange(n)
    previous = order[(rank - 1) % n]
    following = order[(rank + 1) % n]

    def gap(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.abs(np.mod(a - b + math.pi, 2.0 * math.pi) - math.pi)

    overlap_prev = gap(angles, angles[previous]) < spec.cone_width
    overlap_next = gap(angles, angles[following]) < spec.cone_width
    if n < 3:
        overlap_prev[:] = False
        overlap_next[:] = False
    return np.where(overlap_prev, previous, -1), np.where(overlap_next, following, -1)


@dataclass(frozen=True)
class _PairProfile:
    """Precomputed factors predicting neighbour j's reading from reading i (planar walls)."""

    factor_i: NDArray[np.float64]  # (K,) perpendicular distance / reading i, per wall normal
    shift: NDArray[np.float64]  # (K,) how much nearer the wall is to j than to i, metres
    factor_j: NDArray[np.float64]  # (K,) perpendicular distance / reading j (0: no echo)


def _pair_profile(spec: SonarRingSpec, i: int, j: int, max_incidence: float) -> _PairProfile:
    """Wall hypotheses consistent with a reading of transducer i, seen from transducer j.

    A first echo at range z from a planar wall whose normal points along psi comes from
    the foot of the perpendicular when psi lies inside the cone (z = perpendicular
    distance d), and from the cone edge nearest to psi otherwise (z = d / cos(incidence),
    incidence = |psi - beam| - half cone). Sampling psi over every normal that still gives
    i an echo (incidence <= max_incidence) spans the readings j could report of the same wall.
    """
    half = spec.cone_width / 2.0
    ai, aj = float(spec.angles[i]), float(spec.angles[j])
    psi = ai + np.linspace(-(half + max_incidence), half + max_incidence, 41)
    inc_i = np.maximum(0.0, np.abs(psi - ai) - half)
    inc_j = np.maximum(0.0, np.abs(np.mod(psi - aj + math.pi, 2.0 * math.pi) - math.pi) - half)
    normal = np.column_stack([np.cos(psi), np.sin(psi)])
    delta = np.asarray(spec.offsets[j], dtype=np.float64) - np.asarray(
        spec.offsets[i], dtype=np.float64
    )
    return _PairProfile(
        factor_i=np.cos(inc_i),
        shift=normal @ delta,
        factor_j=np.where(inc_j <= max_incidence, np.cos(inc_j), 0.0),
    )


@dataclass(frozen=True)
class _SideProfiles:
    """The pair profiles of every transducer with its neighbour on one side, stacked."""

    neighbour: NDArray[np.intp]  # (n,), -1 where none overlaps
    factor_i: NDArray[np.float64]  # (n, K)
    shift: NDArray[np.float64]  # (n, K)
    factor_j: NDArray[np.float64]  # (n, K)


@functools.lru_cache(maxsize=32)
def _profiles(
    angles: bytes, offsets: bytes, cone_width: float, count: int, max_incidence: float
) -> tuple[_SideProfiles, _SideProfiles]:
    """Stacked profiles towards the previous and the following neighbour (cached per ring)."""
    spec = SonarRingSpec(
        angles=np.frombuffer(angles, dtype=np.float64),
        offsets=np.frombuffer(offsets, dtype=np.float64).reshape(count, 2),
        cone_width=cone_width,
        min_range=0.0,
        max_range=1.0,
    )
    sides = []
    for nb in neighbour_indices(spec):
        rows = []
        for i in range(count):
            j = int(nb[i]) if nb[i] >= 0 else i
            rows.append(_pair_profile(spec, i, j, max_incidence))
        sides.append(
            _SideProfiles(
                neighbour=nb,
                factor_i=np.array([r.factor_i for r in rows]),
                shift=np.array([r.shift for r in rows]),
                factor_j=np.array([r.factor_j for r in rows]),
            )
        )
    return sides[0], sides[1]


def _acceptable_to(
    side: _SideProfiles,
    flat: NDArray[np.float64],
    finite: NDArray[np.bool_],
    max_range: float,
    tol: float,
) -> NDArray[np.bool_]:
    """Whether each reading's neighbour on this side lies within its bound profile, (m, n)."""
    nb = side.neighbour
    has = nb >= 0
    zi = flat  # (m, n)
    zj = flat[:, np.where(has, nb, 0)]  # (m, n)
    perpendicular_j = zi[:, :, None] * side.factor_i[None] - side.shift[None]
    with np.errstate(divide="ignore", invalid="ignore"):
        predicted = np.where(
            (side.factor_j[None] > 0.0) & (perpendicular_j > 0.0),
            perpendicular_j / side.factor_j[None],
            max_range,
        )
    predicted = np.minimum(predicted, max_range)
    lo = predicted.min(axis=2)
    hi = predicted.max(axis=2)
    ok: NDArray[np.bool_] = (zj >= lo - tol) & (zj <= hi + tol)
    return ok & has[None, :] & finite[:, np.where(has, nb, 0)]


def specular_keep_mask(
    ranges: NDArray[np.float64],
    spec: SonarRingSpec,
    *,
    sigma: float = SEED003_SIGMA,
    sigmas: float = DEFAULT_SIGMAS,
    slack: float = DEFAULT_SLACK,
    free_fraction: float = FREE_FRACTION,
    max_incidence: float = DEFAULT_MAX_INCIDENCE,
) -> NDArray[np.bool_]:
    """Which readings survive acceptability (echoes) and agreeability (free space).

    The ConForM report §4.1.1. *Acceptability*: a reading that reports an obstacle at distance d is
    translated to each overlapping neighbour's position: assuming the echo came from a
    planar wall ("operating environments are formed from regular features"), every wall
    orientation that gives this reading predicts a reading for the neighbour, and the
    smallest and largest of these are the lower and upper bound profile. The neighbour's
    actual reading must lie within them, widened by ``sigmas`` standard deviations of range
    noise plus ``slack``. The reading is discarded only when *both* neighbours find it
    unacceptable. *Agreeability*: a
    reading that reports free space (no echo) is discarded when neither immediate
    neighbour also reports free space. Trait verification (§4.1.2) is not implemented:
    a reading that would go on to that stage is kept.

    Parameters
    ----------
    ranges : ndarray of shape (n,) or (m, n), float
        Ranges of one frame or of m frames, metres; ``spec.max_range`` = no echo, NaN =
        dropout (never kept, and never vouches for a neighbour).
    spec : SonarRingSpec
    sigma : float
        Range noise standard deviation, metres (the CRS report §III.B: 0.01 m).
    sigmas, slack : float
        Width of the acceptance band in standard deviations, plus metres.
    free_fraction : float
        A reading at or beyond this fraction of ``max_range`` reports free space.
    max_incidence : float
        Steepest angle between a beam and a wall's normal that still returns an echo,
        radians.

    Returns
    -------
    ndarray of bool, the shape of ``ranges``
        True for readings to integrate.

    Raises
    ------
    SpecularFilterError
        If the last axis of ``ranges`` is not the ring's transducer count.
    """
    z = np.asarray(ranges, dtype=np.float64)
    if z.shape[-1] != spec.count:
        raise SpecularFilterError(
            f"ranges has {z.shape[-1]} readings per frame but the ring has {spec.count}"
        )
    flat = z.reshape(-1, spec.count)
    previous, following = neighbour_indices(spec)
    finite = np.isfinite(flat)
    free = finite & (flat >= free_fraction * spec.max_range)
    echo = finite & ~free
    keep = np.zeros_like(finite)
    tol = sigmas * sigma + slack

    # Agreeability (free-space readings): at least one neighbour must also see free space.
    for nb in (previous, following):
        valid = nb >= 0
        nb_free = np.zeros_like(free)
        nb_free[:, valid] = free[:, nb[valid]]
        keep |= free & nb_free
    # A free reading without any overlapping neighbour cannot be checked: keep it.
    unchecked = (previous < 0) & (following < 0)
    keep[:, unchecked] |= free[:, unchecked]

    # Acceptability (echoes): acceptable to at least one neighbour.
    before, after = _profiles(
        spec.angles.tobytes(), spec.offsets.tobytes(), spec.cone_width, spec.count, max_incidence
    )
    safe = np.where(np.isfinite(flat), flat, spec.max_range)
    acceptable = _acceptable_to(before, safe, finite, spec.max_range, tol) | _acceptable_to(
        after, safe, finite, spec.max_range, tol
    )
    checked = (previous >= 0) | (following >= 0)
    acceptable[:, ~checked] = True
    keep |= echo & acceptable
    return keep.reshape(z.shape)
