"""Topology from occupancy grids: regions, critical lines, junctions, planning (docs/topology.md).

Pure functions (no I/O) after Thrun and Bücken 1996 (Thrun: Voronoi diagram, critical lines, region
graph, planning), 002 (Bahrman et al.: filtering, Zhang-Suen skeleton, door hypotheses,
areas) and 003 (virtual rangefinder and fuzzy junction types).
"""

from merging.topology.config import TopologyConfig
from merging.topology.errors import NoPathError, TopologyError
from merging.topology.graph_from_grid import GridTopology, extract_topology, graph_from_grid
from merging.topology.overlay import region_colours, regions_overlay
from merging.topology.planning import PathPlanner, PlannedPath, plan_path
from merging.topology.regions import (
    Region,
    RegionLine,
    RegionSegmentation,
    WindowedSegmentation,
    segment_regions,
    segment_window,
)

__all__ = [
    "GridTopology",
    "NoPathError",
    "PathPlanner",
    "PlannedPath",
    "Region",
    "RegionLine",
    "RegionSegmentation",
    "TopologyConfig",
    "TopologyError",
    "WindowedSegmentation",
    "extract_topology",
    "graph_from_grid",
    "plan_path",
    "region_colours",
    "regions_overlay",
    "segment_regions",
    "segment_window",
]
