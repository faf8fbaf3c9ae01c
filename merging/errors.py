"""The exception base class of :mod:`merging`."""

__all__ = ["MergeDeadlineError", "MergingError"]


class MergingError(ValueError):
    """Raised when inputs to a merging algorithm are unusable (the message says why)."""


class MergeDeadlineError(Exception):
    """:func:`merging.merge_maps` reached its ``deadline`` before every pair was matched.

    Nothing is merged; every pair matched before the deadline is in the caller's cache,
    so the next call with the same cache goes on from there instead of starting again.

    Attributes
    ----------
    done, total : int
        Pairs walked before the stop, and pairs of the merge.
    """

    def __init__(self, done: int, total: int) -> None:
        super().__init__(
            f"stopped at its deadline after {done} of {total} pairs (the pairs matched so far "
            "are kept in the cache)"
        )
        self.done = done
        self.total = total
