import numpy as np

from robots.laser_grid import InverseLaserModel, LaserGrid
from robots.replay import laser_spec


def _grid_after(ranges, model=None):
    spec = laser_spec(180, 30.0)
    grid = LaserGrid(0.1, model)
    grid.integrate_scans(np.zeros((1, 3)), np.asarray(ranges, dtype=np.float64)[None, :], spec)
    return grid, grid.probability()


def test_a_beam_is_free_along_its_ray_and_occupied_at_its_end_point():
    z = np.full(180, np.nan)
    z[90] = 3.0  # straight ahead
    grid, p = _grid_after(z)
    for x in (0.5, 1.5, 2.5):
        i, j = grid.cell_of(x, 0.0)
        assert p[i, j] < 0.5
    i, j = grid.cell_of(3.05, 0.0)
    assert p[i, j] > 0.8
    i, j = grid.cell_of(3.5, 0.0)
    assert np.isnan(p[i, j])  # beyond the end point: never seen
    i, j = grid.cell_of(1.5, 0.5)
    assert np.isnan(p[i, j])  # beside a narrow beam: never seen


def test_no_return_clears_up_to_the_cap_and_marks_nothing():
    z = np.full(180, np.nan)
    z[90] = 30.0  # the laser's max range: no return
    grid, p = _grid_after(z, InverseLaserModel(no_return_range=4.0))
    i, j = grid.cell_of(3.8, 0.0)
    assert p[i, j] < 0.5
    i, j = grid.cell_of(4.5, 0.0)
    assert np.isnan(p[i, j])
    assert np.nanmax(p) < 0.5
