"""Parameters of the grid-to-topology pipeline, in metres so that they hold at any resolution."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from merging.topology.errors import TopologyError

__all__ = ["TopologyConfig"]


@dataclass(frozen=True)
class TopologyConfig:
    """Every tunable of :mod:`merging.topology`; one set of values serves all maps.

    Lengths are metres and areas square metres; they are turned into cells with the grid's
    resolution. The defaults are the single parameter set measured by
    ``topomerge bench topology`` (BENCHMARKS.md, "Grid topology").
    """

    # --- binarisation (Bahrman et al., "Filtering and Dilating") ---
    free_threshold: int = 45
    """A known cell is free when its occupancy (percent) is below this; Bahrman et al. thresholds
    "slightly below uncertainty" (50). Unknown cells (-1) are never free."""
    gap_closing_radius: float = 0.1
    """Radius of the occupied-space closing (dilate, then erode) that closes wall gaps, m."""
    min_obstacle_area: float = 0.1
    """Occupied 8-connected blobs smaller than this are removed (chair legs; Bahrman et al.), m²."""
    robot_radius: float = 0.2
    """Obstacles are dilated by this for the skeleton and for planning (Bahrman et al.), m."""

    # --- critical points and lines (Thrun and Bücken 1996, "Topological maps", steps 3-4) ---
    critical_neighbourhood: float = 1.0
    """Radius of the epsilon-neighbourhood in which a critical point's clearance must be
    minimal (Thrun and Bücken 1996, step 3), m."""
    max_critical_width: float = 2.5
    """Critical lines wider than this (free width, wall to wall) are not drawn, m."""
    min_basis_angle: float = math.radians(110.0)
    """Least angle between the directions to the two basis points; Thrun and Bücken 1996 want
    the two basis points to lie on opposite sides, which this makes quantitative, radians."""

    # --- regions ---
    min_region_area: float = 1.5
    """Regions smaller than this are merged into the neighbour they share most border with, m²."""
    narrowness_ratio: float = 0.7
    """A critical line is kept as a region border only when its width is at most this
    fraction of the widest point of the narrower region on either side."""

    # --- skeleton and junctions (Bahrman et al. and the CRS report) ---
    spur_length: float = 1.0
    """Skeleton branches that end free within this distance beyond the clearance disc of
    their junction are spurs and are pruned, m."""
    door_max_width: float = 1.3
    """Critical lines at most this wide become ``door`` nodes, m."""
    corridor_max_width: float = 3.0
    """Links whose median free width exceeds this are ``open_space`` rather than
    ``corridor``; junctions wider than this are open areas (type B), m."""
    junction_merge_distance: float = 0.6
    """Skeleton junction cells closer than this (plus their clearance) are one junction, m."""
    corridor_elongation: float = 4.0
    """A region whose area is below this times its typical width squared is a room (a corridor is
    long for its width); :func:`graph_from_grid` keeps no skeleton junctions inside rooms,
    whose skeleton follows their corners and furniture rather than any corridor."""
    wall_snap_angle: float = math.radians(15.0)
    """Exits within this of the building's dominant wall directions are snapped onto them
    (Thrun and Bücken's (1996) wall orientation); 0 turns snapping off, radians."""
    wall_snap_strength: float = 0.5
    """Snapping applies only when the walls are this rectilinear (mean resultant length of
    the quadrupled boundary directions, 0..1)."""
    room_nodes: bool = False
    """Whether :func:`graph_from_grid` adds a ``room`` node per region (Bahrman et al. centres)."""

    def __post_init__(self) -> None:
        for item in fields(self):
            value = getattr(self, item.name)
            if isinstance(value, bool):
                continue
            if not math.isfinite(float(value)) or value < 0:
                raise TopologyError(
                    f"TopologyConfig.{item.name} must be a finite number >= 0, got {value!r}"
                )
        if not 0 < self.free_threshold <= 100:
            raise TopologyError(
                "TopologyConfig.free_threshold must be in 1..100 percent, "
                f"got {self.free_threshold}"
            )
        if self.min_basis_angle > math.pi:
            raise TopologyError(
                f"TopologyConfig.min_basis_angle must be at most pi, got {self.min_basis_angle}"
            )
