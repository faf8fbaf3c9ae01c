"""The grid evidence models: fixed-rate multinomial (default) and over-dispersed H1."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from merging.grid_registration import GridRegistrationConfig, match_grids
from merging.grid_registration.evidence import (
    Background,
    log_likelihood_ratio,
    peak_tail,
    significance,
    uniqueness,
)

RES = 0.2
BG = Background(
    p_agree=0.3,
    p_free=0.4,
    design_effect=2.0,
    log_transforms=10.0,
    transforms=1000,
)


def _llr(config: GridRegistrationConfig, agree: float, free: float, tested: float) -> float:
    return float(log_likelihood_ratio([agree], [free], [tested], RES, BG, config)[0])


def test_the_default_evidence_is_the_fixed_rate_multinomial() -> None:
    config = GridRegistrationConfig()
    assert config.h1_concentration is None
    agree, free, tested = 300.0, 10.0, 320.0
    q0, e0 = BG.p_agree, BG.p_free
    q1, e1 = config.p_agree_true, config.p_free_true
    n = RES / (config.patch_length * BG.design_effect)
    expected = n * (
        agree * math.log(q1 / q0)
        + free * math.log(e1 / e0)
        + (tested - agree - free) * math.log((1 - q1 - e1) / (1 - q0 - e0))
    )
    assert math.isclose(_llr(config, agree, free, tested), expected, rel_tol=1e-9)


def test_the_dirichlet_multinomial_tends_to_the_multinomial_as_the_concentration_grows() -> None:
    fixed = GridRegistrationConfig()
    loose = replace(fixed, h1_concentration=1e7)
    for agree, free, tested in ((300.0, 10.0, 320.0), (200.0, 60.0, 300.0), (40.0, 0.0, 50.0)):
        a, b = _llr(fixed, agree, free, tested), _llr(loose, agree, free, tested)
        assert math.isclose(a, b, rel_tol=1e-3, abs_tol=1e-3), (a, b)


def test_an_over_dispersed_h1_penalises_walls_in_free_space_less() -> None:
    """A true pair with 15 % of its walls in free space (clutter, doors, people)."""
    fixed = GridRegistrationConfig()
    over = replace(fixed, h1_concentration=20.0)
    agree, free, tested = 800.0, 150.0, 1000.0
    assert _llr(over, agree, free, tested) > _llr(fixed, agree, free, tested)
    # ...and agreement still counts: a clean agreeing pair has positive evidence under both
    assert _llr(over, 950.0, 10.0, 1000.0) > 10.0


def test_both_models_find_the_same_pose_for_a_turned_room(room_grid, pose_error) -> None:
    a, b = room_grid(0.0), room_grid(math.radians(-58.0), shift=(1.3, -0.7))
    base = match_grids(a, b)
    over = match_grids(a, b, replace(GridRegistrationConfig(), h1_concentration=20.0))
    assert base.pose is not None
    assert over.pose is not None
    t_err, r_err = pose_error(over.pose, base.pose, (4.0, 2.0))
    assert t_err < 0.05
    assert r_err < 0.3
    assert math.isfinite(over.evidence)
    assert over.evidence > 0.0


def test_a_pair_with_too_few_distinct_peaks_has_no_tail() -> None:
    config = GridRegistrationConfig()
    assert peak_tail([1.0] * (config.tail_min_count - 1), config) is None
    assert significance(50.0, None) == -math.inf


def test_the_tail_scale_is_the_mean_excess_over_the_kth_peak() -> None:
    config = GridRegistrationConfig()
    values = [10.0 + 0.5 * i for i in range(30)]  # 10 .. 24.5
    tail = peak_tail(values, config)
    assert tail is not None
    top = sorted(values, reverse=True)[: config.tail_count]
    assert tail.count == config.tail_count
    assert tail.threshold == top[-1]
    assert math.isclose(tail.scale, sum(v - top[-1] for v in top[:-1]) / (len(top) - 1))
    # a scale below one nat is floored: the wall tests never count for more than they are
    flat = peak_tail([5.0 + 0.01 * i for i in range(30)], config)
    assert flat is not None
    assert flat.scale == 1.0


def test_the_significance_of_the_largest_chance_peak_is_calibrated() -> None:
    """Unrelated maps: the best is only the largest of the pair's chance peaks, whose
    excesses are exponential with a scale of 1-5 nats (the over-count of correlated wall
    tests); ``P(S > s)`` stays at or below ``exp(-s)`` (about, for 3000 pairs)."""
    config = GridRegistrationConfig()
    rng = np.random.default_rng(3)
    scores = []
    for _ in range(3000):
        peaks = rng.exponential(rng.uniform(1.0, 5.0), size=120) + rng.normal(0.0, 5.0)
        top = int(np.argmax(peaks))
        tail = peak_tail(np.delete(peaks, top).tolist(), config)
        scores.append(significance(float(peaks[top]), tail))
    s = np.asarray(scores)
    for level in (2.0, 3.0, 4.0):
        assert np.mean(s > level) <= 1.3 * math.exp(-level) + 0.003
    assert np.mean(s > 2.0) > 0.5 * math.exp(-2.0)  # not vacuous: near the bound


def test_a_peak_far_above_its_tail_is_significant() -> None:
    config = GridRegistrationConfig()
    tail = peak_tail([float(v) for v in range(20)], config)
    assert tail is not None
    low, high = significance(25.0, tail), significance(200.0, tail)
    assert low < config.min_significance < high
    assert significance(tail.threshold, tail) == -math.log(tail.count)


def test_the_uniqueness_of_the_lead_of_the_largest_chance_peak_is_calibrated() -> None:
    """Unrelated maps: the best and its rival are the two largest chance peaks; the
    p-value of the lead between them is exact under the exponential tail, so ``P(U > s)``
    is ``exp(-s)`` (within sampling error, 20000 pairs), and the best's own significance
    does not make a close rival's lead unique."""
    config = GridRegistrationConfig()
    rng = np.random.default_rng(5)
    scores = []
    for _ in range(20000):
        peaks = np.sort(rng.exponential(rng.uniform(1.5, 5.0), size=120))[::-1]
        tail = peak_tail(peaks[1:].tolist(), config)
        scores.append(uniqueness(float(peaks[0] - peaks[1]), tail))
    u = np.asarray(scores)
    for level in (2.0, 4.0, 6.0):
        expected = math.exp(-level)
        spread = 4.0 * math.sqrt(expected / u.size)  # four binomial standard errors
        assert abs(np.mean(u > level) - expected) <= spread
    assert uniqueness(5.0, None) == -math.inf
    assert uniqueness(-3.0, peak_tail([float(v) for v in range(20)], config)) == 0.0
    # a mirrored wing: the rival stands far out of the other peaks, the best just ahead
    wing = peak_tail([40.0] + [1.0] * 18 + [0.0], config)
    assert wing is not None
    assert significance(47.0, wing) > config.min_significance
    assert uniqueness(7.0, wing) < config.min_significance
