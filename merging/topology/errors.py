"""The exception class of :mod:`merging.topology`."""

from merging.errors import MergingError

__all__ = ["NoPathError", "TopologyError"]


class TopologyError(MergingError):
    """A grid cannot be turned into topology (empty, malformed, or bad parameters)."""


class NoPathError(TopologyError):
    """Start and goal are both valid, but no path joins them."""
