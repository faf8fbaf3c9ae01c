"""Grid evidence calibrated against chance: a log-likelihood ratio of wall tests, in nats."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import gammaln

from merging.grid_registration.config import GridRegistrationConfig
from merging.grid_registration.translation import ShiftCounts

__all__ = [
    "Background",
    "PeakTail",
    "background",
    "log_likelihood_ratio",
    "peak_tail",
    "significance",
    "uniqueness",
]

_BACKGROUND_STRIDE = 7  # every 7th transform for the robust spread of the agreement rate


@dataclass(frozen=True)
class Background:
    """What chance looks like for one pair: the wall tests of every searched transform.

    Attributes
    ----------
    p_agree, p_free : float
        Under H0 (the maps are unrelated, or the transform is wrong): chance that a
        tested wall cell meets a wall, or lands in free space. Pooled over all searched
        transforms with overlap.
    design_effect : float
        Variance of the agreement rate across the searched transforms over the binomial
        variance of independent patches (>= 1): how much the patch tests of one
        transform are correlated (one long corridor agrees or not as a whole). The
        effective number of independent patches is the nominal one over this.
    log_transforms : float
        log of the number of independent transforms searched (translations with
        overlap over ``correlation_length`` squared, summed over rotations): the
        look-elsewhere discount, nats.
    transforms : int
        Searched transforms with at least ``min_patches`` patches tested.
    """

    p_agree: float
    p_free: float
    design_effect: float
    log_transforms: float
    transforms: int


def _h0_log_rates(
    p_agree: float, p_free: float, config: GridRegistrationConfig
) -> tuple[float, float, float]:
    """log of the three outcome probabilities under H0, agreement floored at min_chance_agree."""
    q0 = min(max(p_agree, config.min_chance_agree), 0.98)
    e0 = min(max(p_free, 1e-4), 0.98 - q0)
    return math.log(q0), math.log(e0), math.log(max(1.0 - q0 - e0, 1e-4))


def _weights(
    p_agree: float, p_free: float, config: GridRegistrationConfig
) -> tuple[float, float, float]:
    """Per-patch log-likelihood ratios of the three outcomes: agree, free, neither."""
    q1, e1 = config.p_agree_true, config.p_free_true
    la, lf, lo = _h0_log_rates(p_agree, p_free, config)
    return (
        math.log(q1) - la,
        math.log(e1) - lf,
        math.log(max(1.0 - q1 - e1, 1e-4)) - lo,
    )


def _dirichlet_multinomial_llr(
    agree: NDArray[np.float64],
    free: NDArray[np.float64],
    other: NDArray[np.float64],
    bg: Background,
    config: GridRegistrationConfig,
    concentration: float,
) -> NDArray[np.float64]:
    """LLR with an over-dispersed H1: the outcome rates of a true pair vary from pair to pair.

    Under H1 the three rates are drawn once per pair from a Dirichlet with mean
    ``(p_agree_true, p_free_true, rest)`` and concentration ``kappa``; the counts are then
    Dirichlet-multinomial (Polya), whose log-likelihood, without the multinomial
    coefficient (it cancels against H0's), is

        log P1 = lgamma(kappa) - lgamma(n + kappa)
                 + sum_k [lgamma(n_k + kappa m_k) - lgamma(kappa m_k)]

    (the Polya likelihood of Minka 2000). As ``kappa -> inf`` it becomes the fixed-rate
    multinomial of :func:`log_likelihood_ratio`. Counts are effective patches (non-integer).
    """
    q1, e1 = config.p_agree_true, config.p_free_true
    means = (q1, e1, max(1.0 - q1 - e1, 1e-4))
    k = concentration
    n = agree + free + other
    log_p1 = math.lgamma(k) - gammaln(n + k)
    for count, m in zip((agree, free, other), means, strict=True):
        log_p1 = log_p1 + gammaln(count + k * m) - math.lgamma(k * m)
    la, lf, lo = _h0_log_rates(bg.p_agree, bg.p_free, config)
    return np.asarray(log_p1 - (agree * la + free * lf + other * lo), dtype=np.float64)


def log_likelihood_ratio(
    agree: ArrayLike,
    free: ArrayLike,
    tested: ArrayLike,
    resolution: float,
    bg: Background,
    config: GridRegistrationConfig,
) -> NDArray[np.float64]:
    """Log-likelihood ratio of "this transform is right" against chance, nats.

    The wall cells one map lays in the other's known area are tests. Cells along one
    wall are not independent, so they are grouped into patches of ``patch_length``
    metres: ``n = cells * resolution / patch_length`` patches, and each patch has three
    outcomes, *agree* (a wall of the other map within ``wall_tolerance``), *free* (it
    lands in the other's free space) and *neither* (known but unclear cells). Under H1
    their probabilities are ``p_agree_true``, ``p_free_true`` and the rest; under H0
    the background rates of this pair (:func:`background`), the agreement rate floored
    at ``min_chance_agree``. The multinomial
    log-likelihood ratio is

        LLR = (n_agree log(q1/q0) + n_free log(e1/e0) + n_other log(r1/r0)) / D,

    where ``D`` (the design effect) shrinks the nominal patch count to the effective
    number of independent patches measured on the background. This is the grid's
    counterpart of the landmark evidence of :func:`merging.verify.evidence` (a sum of
    per-test log-likelihood ratios against chance, in nats), so the two add.

    With ``config.h1_concentration`` set, H1 is over-dispersed instead
    (:func:`_dirichlet_multinomial_llr`): the second evidence model docs/merging.md
    compares; it is not the default.

    Returns
    -------
    ndarray
        Same shape as the counts.
    """
    scale = resolution / (config.patch_length * bg.design_effect)
    agree_ = np.asarray(agree, dtype=np.float64)
    free_ = np.asarray(free, dtype=np.float64)
    other = np.maximum(np.asarray(tested, dtype=np.float64) - agree_ - free_, 0.0)
    if config.h1_concentration is not None:
        return _dirichlet_multinomial_llr(
            scale * agree_, scale * free_, scale * other, bg, config, config.h1_concentration
        )
    wa, wf, wo = _weights(bg.p_agree, bg.p_free, config)
    return np.asarray(scale * (wa * agree_ + wf * free_ + wo * other), dtype=np.float64)


def background(scores: list[ShiftCounts], config: GridRegistrationConfig) -> Background | None:
    """The chance model of one pair, from the wall tests of every searched transform.

    Nearly all searched transforms are wrong, so their pooled agreement and free-space
    rates are the H0 rates, and the spread of their agreement rates, against the binomial
    spread of independent patches, is the design effect (a robust variance: the median
    absolute deviation, so the few right transforms do not inflate it).

    Returns
    -------
    Background or None
        None when fewer than ``min_background_transforms`` transforms have overlap.
    """
    if not scores:
        return None
    r = scores[0].resolution
    per_patch = r / config.patch_length
    agree_sum = free_sum = tested_sum = inv_n_sum = 0.0
    # only every _BACKGROUND_STRIDE-th rate (in the order of all rotations' valid
    # transforms one after another) enters the median, and only the mean of 1 / n: both
    # are gathered rotation by rotation, so no array of every transform is held (for two
    # 80 m x 80 m maps that was 150 MB more than the count maps themselves)
    rates: list[NDArray[np.float64]] = []
    valid_count = 0
    for s in scores:
        valid = s.tested * per_patch >= config.min_patches
        n = int(valid.sum())
        if n == 0:
            continue
        t = s.tested[valid].astype(np.float64)
        first = -valid_count % _BACKGROUND_STRIDE  # this rotation's first kept index
        rates.append(s.agree[valid][first::_BACKGROUND_STRIDE] / t[first::_BACKGROUND_STRIDE])
        valid_count += n
        agree_sum += float(s.agree[valid].sum())
        free_sum += float(s.free[valid].sum())
        tested_sum += float(t.sum())
        inv_n_sum += float(np.sum(1.0 / (t * per_patch)))
    if valid_count < config.min_background_transforms or tested_sum <= 0:
        return None
    p_agree = agree_sum / tested_sum
    p_free = free_sum / tested_sum
    all_rates = np.concatenate(rates)
    mad = float(np.median(np.abs(all_rates - np.median(all_rates))))
    spread = (1.4826 * mad) ** 2
    binomial = max(p_agree * (1.0 - p_agree), 1e-6) * (inv_n_sum / valid_count)
    design = max(1.0, spread / binomial)
    searched = valid_count * (r / config.correlation_length) ** 2
    return Background(p_agree, p_free, design, math.log(max(searched, 1.0)), valid_count)


@dataclass(frozen=True)
class PeakTail:
    """The upper tail of one pair's distinct peaks: the chance peaks the best must stand out of.

    Nearly every distinct local maximum of the search's score is a wrong transform, so
    the largest of them are a sample of the pair's own null peaks. Above a threshold
    their excesses are modelled as exponential (a generalised Pareto tail of shape zero,
    the peaks-over-threshold model; Coles 2001, "An Introduction to Statistical Modeling
    of Extreme Values", sec. 4.3), whose maximum-likelihood scale is the mean excess.

    Attributes
    ----------
    threshold : float
        LLR of the ``count``-th best distinct peak, nats (the threshold ``u``).
    scale : float
        Mean excess over ``u`` of the peaks above it, nats, at least 1 (the scale
        ``beta``; a calibrated LLR's tail is no heavier than ``exp(-x)``, so a scale
        above 1 measures by how much the wall tests over-count).
    count : int
        Distinct peaks at or above the threshold (``k``), the best excluded.
    """

    threshold: float
    scale: float
    count: int


def peak_tail(values: Sequence[float], config: GridRegistrationConfig) -> PeakTail | None:
    """The tail of the best ``tail_count`` distinct peaks (the best transform excluded).

    Parameters
    ----------
    values : sequence of float
        LLRs (nats, before the look-elsewhere discount) of the search's peaks that are
        distinct from the best transform and from each other.
    config : GridRegistrationConfig

    Returns
    -------
    PeakTail or None
        None when fewer than ``tail_min_count`` distinct peaks were found (too few
        wrong transforms to say what chance reaches for this pair).
    """
    top = np.sort(np.asarray(values, dtype=np.float64))[::-1][: config.tail_count]
    if top.size < config.tail_min_count:
        return None
    u = float(top[-1])
    beta = max(float(np.mean(top[:-1] - u)), 1.0)
    return PeakTail(u, beta, int(top.size))


def significance(llr: float, tail: PeakTail | None) -> float:
    """How far the best transform stands out of the pair's own chance peaks, nats.

    Above the tail's threshold ``u`` the excesses of chance peaks are independent
    exponentials of scale ``beta`` (:class:`PeakTail`; the excesses over an order
    statistic of exponentials are again exponential), so under H0 (the best is just the
    largest chance peak) the best's excess ``y = LLR_best - u`` is one of ``k`` such draws
    and ``beta`` is estimated from the other ``k - 1``. With ``t = y / beta``, one draw
    exceeds ``t`` estimated scales with probability ``E[exp(-t beta_hat / beta)] =
    (1 + t / (k - 1))^-(k - 1)`` (``beta_hat`` is a Gamma(k - 1) mean), so by the union
    bound over the ``k`` draws the p-value is at most ``k (1 + t / (k - 1))^-(k - 1)``;
    the significance is minus its log,

        S = (k - 1) log(1 + t / (k - 1)) - log k,

    and for unrelated maps ``P(S > s) <= exp(-s)`` (a plug-in ``t - log k`` would be
    several times too bold with ``beta`` fitted on 19 peaks). Unlike the evidence (the
    model's LLR less the look-elsewhere discount) it needs no independence of the wall
    tests: how much they over-count shows in ``beta``, and a periodic building's good
    wrong transforms in ``u``.

    Returns
    -------
    float
        Nats; ``-inf`` without a tail.
    """
    if tail is None:
        return -math.inf
    t = max(llr - tail.threshold, 0.0) / tail.scale
    others = tail.count - 1
    return others * math.log1p(t / others) - math.log(tail.count)


def uniqueness(lead: float, tail: PeakTail | None) -> float:
    """How unlikely the best transform's lead over its best distinct rival is by chance, nats.

    Under H0 the best and its rival are the two largest of the pair's chance peaks. Above
    the threshold ``u`` of :class:`PeakTail` (the ``k``-th distinct peak other than the
    best) the excesses of the best and of the ``k - 1`` other peaks above ``u`` are ``k``
    ordered draws of an exponential of scale ``beta``; by Renyi's representation of
    exponential order statistics (Renyi 1953, "On the theory of order statistics") they
    are sums of independent spacings ``E_i / i``,
    ``E_i`` exponential of scale ``beta``. The lead (the top spacing) is ``E_1``; the
    tail's scale estimate, the mean excess of the ``k - 1`` peaks below the best and
    above ``u``, is ``sum_{i=2..k} E_i (i - 1) / i / (k - 1)``, independent of it. So
    with ``x = lead / ((k - 1) beta_hat)`` the p-value under that model (independent
    exponential peaks) is exactly ``prod_{i=2..k} (1 + x (i - 1) / i)^-1`` and

        U = sum_{i=2..k} log(1 + x (i - 1) / i)   nats,   P(U > s | H0) = exp(-s)

    (no union bound: it is one statistic of the top two peaks; the scale's floor of 1 nat
    only makes it smaller). In a search it is approximate: the best and the rival are
    refined transforms, the tail's peaks are not. ``U >= 6`` needs a lead of ``8.2 beta``
    for ``k = 20``: never less than 8.2 nats, more where this pair's chance peaks spread
    wide. Like a fixed lead it cannot tell a second structural peak (a mirrored wing) from
    chance, which is why it only relaxes, never replaces, the rules around it.

    Parameters
    ----------
    lead : float
        Best evidence less the best distinct rival's, nats (``inf`` without a rival).
    tail : PeakTail or None

    Returns
    -------
    float
        Nats; ``-inf`` without a tail, 0 for a lead of 0 or less.
    """
    if tail is None:
        return -math.inf
    if math.isinf(lead) and lead > 0:
        return math.inf
    ranks = np.arange(2, tail.count + 1, dtype=np.float64)
    x = max(lead, 0.0) / (tail.scale * (tail.count - 1))
    return float(np.sum(np.log1p(x * (ranks - 1.0) / ranks)))
