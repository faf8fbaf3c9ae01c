"""Grid registration: merging two occupancy grids on their walls alone, with calibrated evidence.

Pure numpy/scipy; no I/O. :func:`match_grids` is the entry point.
"""

from merging.grid_registration.config import GridRegistrationConfig
from merging.grid_registration.evidence import Background
from merging.grid_registration.levels import PreparedGrid, prepare_grid
from merging.grid_registration.match import (
    GridMatch,
    GridRefusal,
    grid_decision,
    match_grids,
    match_prepared,
    reverify_prepared,
    walls_at,
)

__all__ = [
    "Background",
    "GridMatch",
    "GridRefusal",
    "GridRegistrationConfig",
    "PreparedGrid",
    "grid_decision",
    "match_grids",
    "match_prepared",
    "prepare_grid",
    "reverify_prepared",
    "walls_at",
]
