"""Pure map-merging algorithms: matching, anchoring, fusion, grid overlay, grid topology.

Imports :mod:`schemas` and numpy/scipy/networkx only; does no I/O.
"""

from merging.config import MergeConfig
from merging.errors import MergeDeadlineError, MergingError
from merging.merge import (
    CachedMatch,
    MatchCache,
    MergeResult,
    MergeState,
    merge_maps,
    with_derived_topology,
)

__all__ = [
    "CachedMatch",
    "MatchCache",
    "MergeConfig",
    "MergeDeadlineError",
    "MergeResult",
    "MergeState",
    "MergingError",
    "merge_maps",
    "with_derived_topology",
]
