"""Room recall and precision against ground-truth rooms (BENCHMARKS.md's definition)."""

from __future__ import annotations

import numpy as np
import pytest

from merging.topology.errors import TopologyError
from topomerge.bench.metrics.rooms import ground_truth_rooms, room_scores


def _two_rooms() -> np.ndarray:
    truth = np.zeros((10, 20), dtype=np.int32)
    truth[:, :10] = 1
    truth[:, 10:] = 2
    return truth


def test_a_perfect_segmentation_scores_one() -> None:
    truth = _two_rooms()
    scores = room_scores(truth * 7, truth)  # ids need not agree
    assert (scores.recall, scores.precision) == (1.0, 1.0)
    assert (scores.rooms, scores.regions) == (2, 2)


def test_one_region_for_two_rooms_keeps_recall_and_halves_precision() -> None:
    truth = _two_rooms()
    scores = room_scores(np.ones_like(truth), truth)
    assert scores.recall == pytest.approx(1.0)
    assert scores.precision == pytest.approx(0.5)


def test_splitting_a_room_lowers_its_recall() -> None:
    truth = _two_rooms()
    found = truth.copy()
    found[:, 15:] = 3  # room 2 in two halves
    scores = room_scores(found, truth)
    assert scores.recall == pytest.approx((1.0 + 0.5) / 2)
    assert scores.precision == pytest.approx(1.0)


def test_area_weighted_scores_weigh_big_rooms_more() -> None:
    truth = np.zeros((10, 100), dtype=np.int32)
    truth[:, :90] = 1
    truth[:, 90:] = 2
    found = np.ones_like(truth)  # one region for both
    scores = room_scores(found, truth)
    assert scores.precision == pytest.approx(0.9)
    assert scores.precision_by_area == pytest.approx(0.9)
    found[:, 95:] = 2  # the small room in halves
    scores = room_scores(found, truth)
    assert scores.recall == pytest.approx((1.0 + 0.5) / 2)
    assert scores.recall_by_area == pytest.approx(0.95)


def test_ground_truth_rooms_are_four_connected_bright_regions_of_over_100_pixels() -> None:
    pixels = np.full((30, 30), 255, dtype=np.uint8)
    pixels[:, 15] = 0  # a wall splits the image
    np.fill_diagonal(pixels[:15, :15], 0)  # a one-pixel diagonal line closes a triangle
    pixels[20:25, 20:25] = 0
    pixels[21:24, 21:24] = 255  # a 9-pixel closet: ignored
    rooms = ground_truth_rooms(pixels)
    assert rooms.max() == 3
    assert rooms[22, 22] == 0
    assert rooms[0, 0] == 0  # the diagonal line itself


def test_scoring_refuses_mismatched_or_empty_inputs() -> None:
    truth = _two_rooms()
    with pytest.raises(TopologyError, match="shape"):
        room_scores(truth[:5], truth)
    with pytest.raises(TopologyError, match="no found region"):
        room_scores(np.zeros_like(truth), truth)
