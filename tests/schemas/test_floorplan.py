"""Floor-plan images to grids: grey levels, row order, a drawn plan and the real maps."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from schemas.floorplan import FloorplanError, parse_floorplan, read_floorplan

FLOORPLANS = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "floorplans"


def _png(pixels: np.ndarray, mode: str = "L") -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(pixels, mode=mode).save(buffer, format="PNG")
    return buffer.getvalue()


def test_dark_is_wall_light_is_free_grey_is_unknown_and_rows_flip() -> None:
    pixels = np.array([[0, 255], [205, 252]], dtype=np.uint8)  # top row first
    grid = parse_floorplan(_png(pixels), resolution=0.05)
    # grid row 0 is the bottom image row
    assert grid.to_array().tolist() == [[-1, 0], [100, 0]]
    assert grid.resolution == pytest.approx(0.05)


def test_grey_alpha_images_are_read_by_their_grey_channel() -> None:
    pixels = np.zeros((2, 2, 2), dtype=np.uint8)
    pixels[..., 0] = [[255, 0], [255, 255]]
    pixels[..., 1] = 255
    grid = parse_floorplan(_png(pixels, mode="LA"))
    assert grid.to_array().tolist() == [[0, 0], [0, 100]]


def test_garbage_is_refused() -> None:
    with pytest.raises(FloorplanError, match="cannot be decoded"):
        parse_floorplan(b"nope")


@pytest.mark.skipif(not FLOORPLANS.is_dir(), reason="../shared/data/floorplans is absent")
def test_real_floorplan_has_walls_and_free_space() -> None:
    grid = read_floorplan(FLOORPLANS / "lab_intel.png")
    cells = grid.to_array()
    assert (grid.width, grid.height) == (763, 708)
    assert (cells == 0).mean() > 0.5
    assert (cells == 100).sum() > 1000


def test_a_drawn_floorplan_file_has_walls_and_free_space(drawn_floorplans: Path) -> None:
    grid = read_floorplan(drawn_floorplans / "office_drawn.png")
    cells = grid.to_array()
    assert (grid.width, grid.height) == (400, 240)
    assert grid.resolution == pytest.approx(0.05)
    assert (cells == 0).mean() > 0.5
    assert (cells == 100).sum() > 1000
    assert not (cells == -1).any()
    # the corridor (image rows 100-139 from the top) is free from wall to wall
    assert (cells[240 - 140 : 240 - 100, 4:-4] == 0).all()
