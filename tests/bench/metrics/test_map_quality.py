"""Map-quality measures on tiny grids whose scores are computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from topomerge.bench.metrics.map_quality import (
    QualityError,
    correlation,
    map_score,
    mean_squared_error,
    path_errors,
    probability_from_cells,
    resample_grid,
)

TRUTH = np.array([[True, False], [False, False]])


def test_certain_map_scores_one_and_a_blank_map_zero() -> None:
    assert map_score(TRUTH.astype(float), TRUTH) == pytest.approx(1.0 + math.log2(0.995))
    assert map_score(TRUTH.astype(float), TRUTH, floor=1e-9) == pytest.approx(1.0)
    assert map_score(np.full((2, 2), np.nan), TRUTH) == pytest.approx(0.0)


def test_map_score_by_hand() -> None:
    est = np.array([[0.8, 0.1], [0.5, np.nan]])
    # cells: occupied at 0.8 -> 1 + log2(0.8); free at 0.1 -> 1 + log2(0.9); 0.5 -> 0; NaN -> 0
    expected = (2.0 + math.log2(0.8) + math.log2(0.9)) / 4.0
    assert map_score(est, TRUTH) == pytest.approx(expected)
    assert map_score(est, TRUTH, occupied_only=True) == pytest.approx(1.0 + math.log2(0.8))
    mask = np.array([[False, True], [False, False]])
    assert map_score(est, TRUTH, mask=mask) == pytest.approx(1.0 + math.log2(0.9))
    # a confident error is punished far more than an unknown cell
    wrong = np.array([[0.01, 0.1], [0.1, 0.1]])
    assert map_score(wrong, TRUTH, mask=~mask & TRUTH) == pytest.approx(1.0 + math.log2(0.01))


def test_mean_squared_error_by_hand() -> None:
    est = np.array([[0.8, 0.1], [0.5, np.nan]])
    # squared errors: 0.04, 0.01, 0.25, 0.25 -> mean 0.1375
    assert mean_squared_error(est, TRUTH) == pytest.approx(0.1375)
    assert mean_squared_error(TRUTH.astype(float), TRUTH) == 0.0


def test_correlation_by_hand() -> None:
    est = np.array([[0.9, 0.1], [0.1, 0.1]])
    assert correlation(est, TRUTH) == pytest.approx(1.0)
    inverted = 1.0 - est
    assert correlation(inverted, TRUTH) == pytest.approx(-1.0)
    est2 = np.array([[1.0, 0.0], [1.0, 0.0]])
    # p = (1, 0, 1, 0), i = (1, 0, 0, 0): cov = 0.25 - ..., by hand r = 1/sqrt(3)
    assert correlation(est2, TRUTH) == pytest.approx(1.0 / math.sqrt(3.0))
    assert math.isnan(correlation(np.full((2, 2), 0.5), TRUTH))


def test_mismatched_shapes_are_refused() -> None:
    with pytest.raises(QualityError, match="equal shape"):
        map_score(np.zeros((3, 3)), TRUTH)


def test_cells_to_probability() -> None:
    p = probability_from_cells(np.array([[-1, 0], [50, 100]], dtype=np.int8))
    assert math.isnan(p[0, 0])
    np.testing.assert_allclose(p.ravel()[1:], [0.0, 0.5, 1.0])


def _corridor_world() -> np.ndarray:
    # 5 x 7: a wall along row 2 with a gap at column 6
    truth = np.zeros((5, 7), dtype=bool)
    truth[2, :6] = True
    return truth


def test_exact_map_has_no_path_errors() -> None:
    truth = _corridor_world()
    result = path_errors(truth.astype(float), truth, rng=1, sources=5, targets=5)
    assert result.false_positive_rate == 0.0
    assert result.false_negative_rate == 0.0
    assert result.planned == result.possible > 0


def test_map_missing_the_wall_gives_false_positives() -> None:
    truth = _corridor_world()
    est = np.zeros(truth.shape)  # all free: short cuts through the wall
    result = path_errors(est, truth, rng=3, sources=6, targets=6)
    assert result.false_negative_rate == 0.0
    assert result.false_positive_rate > 0.0


def test_map_closing_the_gap_gives_false_negatives() -> None:
    truth = _corridor_world()
    est = truth.astype(float)
    est[2, 6] = 1.0  # the map thinks the gap is a wall
    result = path_errors(est, truth, rng=5, sources=6, targets=6)
    assert result.false_positive_rate == 0.0
    # Pairs on opposite sides of the wall are now unreachable.
    assert 0.0 < result.false_negative_rate < 1.0


def test_unknown_cells_are_not_passable() -> None:
    truth = np.zeros((1, 5), dtype=bool)
    est = np.array([[0.0, 0.0, np.nan, 0.0, 0.0]])
    result = path_errors(est, truth, rng=0, sources=10, targets=10)
    assert result.false_negative_rate > 0.0


def test_resample_identity_and_translation() -> None:
    values = np.arange(6, dtype=float).reshape(2, 3)
    same = resample_grid(values, 1.0, (0.0, 0.0, 0.0), (2, 3), 1.0, (0.0, 0.0))
    np.testing.assert_array_equal(same, values)
    shifted = resample_grid(values, 1.0, (1.0, 0.0, 0.0), (2, 3), 1.0, (0.0, 0.0))
    assert math.isnan(shifted[0, 0])
    assert shifted[0, 1] == 0.0
    assert shifted[1, 2] == 4.0


def test_resample_rotation_by_quarter_turn() -> None:
    values = np.array([[1.0, 2.0]])  # cells at x in [0,1), [1,2), y in [0, 1)
    # Rotate the source by +90 degrees about the origin: source x axis -> target y axis.
    out = resample_grid(values, 1.0, (0.0, 0.0, math.pi / 2), (2, 2), 1.0, (-1.0, 0.0))
    # target cell centre (-0.5, 0.5) -> source (0.5, 0.5) -> 1; (-0.5, 1.5) -> (1.5, 0.5) -> 2
    assert out[0, 0] == 1.0
    assert out[1, 0] == 2.0
    assert math.isnan(out[0, 1])
