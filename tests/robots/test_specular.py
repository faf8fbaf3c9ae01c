"""Specular reading rejection by acceptability and agreeability (the ConForM report §4.1.1)."""

from __future__ import annotations

import numpy as np
import pytest

from robots.specular import SpecularFilterError, neighbour_indices, specular_keep_mask
from robots.synthetic import cone_ranges, ring_spec

SPEC = ring_spec(16)
ROOM = [
    ((-1.2, -1.2), (1.2, -1.2)),
    ((1.2, -1.2), (1.2, 1.2)),
    ((1.2, 1.2), (-1.2, 1.2)),
    ((-1.2, 1.2), (-1.2, -1.2)),
]


def test_neighbours_wrap_around_the_ring() -> None:
    previous, following = neighbour_indices(SPEC)
    assert previous[0] == 15
    assert following[0] == 1
    assert previous[8] == 7
    assert following[15] == 0


def test_consistent_readings_in_a_room_are_kept() -> None:
    z = cone_ranges((0.0, 0.0, 0.0), ROOM, SPEC)
    assert specular_keep_mask(z, SPEC).all()


def test_a_specular_overlong_echo_is_rejected() -> None:
    z = cone_ranges((0.0, 0.0, 0.0), ROOM, SPEC)
    z[4] = 3.3  # beam bounced off the wall and came back from far away
    keep = specular_keep_mask(z, SPEC)
    assert not keep[4]
    assert keep[[3, 5]].all()


def test_a_lone_no_echo_is_rejected_but_agreeing_ones_are_kept() -> None:
    z = cone_ranges((0.0, 0.0, 0.0), ROOM, SPEC)
    z[2] = SPEC.max_range  # no echo, but its neighbours see the wall
    assert not specular_keep_mask(z, SPEC)[2]
    open_front = cone_ranges((0.0, 0.0, 0.0), [], SPEC)  # nothing anywhere
    assert specular_keep_mask(open_front, SPEC).all()


def test_dropouts_are_never_kept_and_batches_work() -> None:
    z = np.tile(cone_ranges((0.0, 0.0, 0.0), ROOM, SPEC), (3, 1))
    z[1, 7] = np.nan
    keep = specular_keep_mask(z, SPEC)
    assert keep.shape == (3, 16)
    assert not keep[1, 7]
    assert keep[0].all()


def test_wrong_reading_count_is_refused() -> None:
    with pytest.raises(SpecularFilterError, match="ring has 16"):
        specular_keep_mask(np.ones(5), SPEC)
