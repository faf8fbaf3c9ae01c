"""Fixtures every test folder may use: a floor plan the tests draw themselves, in the
format of ../shared/data/floorplans, so that the floor-plan code paths run on a fresh
clone too."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

DRAWN_RESOLUTION = 0.05
"""Metres per pixel of the drawn floor plan (as the real ones)."""
DRAWN_ROOMS = 9
"""Rooms of the drawn floor plan: a corridor and four offices either side of it."""
DRAWN_SIZE_PX = (400, 240)
"""Width and height of the drawn floor plan, pixels (20 m x 12 m)."""


def _m(metres: float) -> int:
    return round(metres / DRAWN_RESOLUTION)


def draw_office() -> tuple[np.ndarray, np.ndarray]:
    """An office floor drawn as the real plans are: 0 wall, 255 free, image row 0 at the top.

    A 2 m corridor runs east-west across a 20 m x 12 m floor, with four 4.8 m offices on
    each side, each opening onto the corridor through a 0.9 m door in a 0.2 m wall.

    Returns
    -------
    plan : ndarray of shape (240, 400), uint8
    truth : ndarray of shape (240, 400), uint8
        The same plan with every door closed by a one-pixel line (every connected free
        area is one ground-truth room, as in the ``NAME_gt_segmentation.png`` files).
    """
    width, height = DRAWN_SIZE_PX
    plan = np.zeros((height, width), dtype=np.uint8)
    wall = _m(0.2)
    corridor = (_m(5.0), _m(7.0))  # image rows (from the top) of the corridor
    plan[corridor[0] : corridor[1], wall:-wall] = 255
    truth = plan.copy()
    room_width = (width - 2 * wall - 3 * wall) // 4
    for k in range(4):
        c0 = wall + k * (room_width + wall)
        c1 = c0 + room_width
        door = slice((c0 + c1) // 2 - _m(0.45), (c0 + c1) // 2 + _m(0.45))
        for r0, r1, door_rows in (
            (wall, corridor[0] - wall, slice(corridor[0] - wall, corridor[0])),  # north
            (corridor[1] + wall, height - wall, slice(corridor[1], corridor[1] + wall)),
        ):
            for image in (plan, truth):
                image[r0:r1, c0:c1] = 255
            plan[door_rows, door] = 255
            truth[door_rows, door] = 255
            truth[door_rows.start, door] = 0  # the drawn line that closes the room off
    return plan, truth


def write_office(folder: Path, name: str = "office_drawn") -> Path:
    """Write ``NAME.png`` and ``NAME_gt_segmentation.png`` into ``folder``; returns it."""
    plan, truth = draw_office()
    folder.mkdir(parents=True, exist_ok=True)
    Image.fromarray(plan).save(folder / f"{name}.png")
    Image.fromarray(truth).save(folder / f"{name}_gt_segmentation.png")
    return folder


@pytest.fixture(scope="session")
def drawn_floorplans(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder like ../shared/data/floorplans holding one drawn plan, ``office_drawn``."""
    return write_office(tmp_path_factory.mktemp("floorplans"))
