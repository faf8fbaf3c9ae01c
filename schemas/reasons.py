"""Reason codes: why a pair of maps was refused, and where a robot stands in the merge."""

from __future__ import annotations

from enum import StrEnum

__all__ = ["REFUSAL_CODES", "ReasonCode", "RefusalCode"]


class RefusalCode(StrEnum):
    """Why two robots' maps were not merged: the first decision rule that failed.

    The rules and their order are ``merging.decision.RULES`` (docs/merging.md, "The
    decision"); callers branch on these codes, never on the words of a message.
    """

    NO_LANDMARKS = "no_landmarks"
    """A map has no landmark to match yet."""
    NO_CORRESPONDENCES = "no_correspondences"
    """No transform put any landmark of one map on a compatible landmark of the other."""
    TOO_FEW_ANCHORS = "too_few_anchors"
    """Fewer same-kind anchors than ``min_anchors``."""
    WEAK_EVIDENCE = "weak_evidence"
    """The evidence for the best transform is below ``min_evidence`` nats."""
    ANCHORS_IN_ONE_CORRIDOR = "anchors_in_one_corridor"
    """The anchors all lie along one straight corridor; a parallel one could look alike."""
    AMBIGUOUS = "ambiguous"
    """A distinct rival transform is nearly as well supported (perceptual aliasing)."""
    GRIDS_DISAGREE = "grids_disagree"
    """The two grids contradict the landmark match: walls land in free space."""
    REPETITIVE = "repetitive"
    """The matched landmarks fit a shifted copy of their own map nearly as well."""
    CHAIN_INCONSISTENT = "chain_inconsistent"
    """Accepted alone, but the other matches of the robots place it elsewhere."""
    GRID_NO_OVERLAP = "grid_no_overlap"
    """Grid path: too few wall patches of one grid meet the other's known area."""
    GRID_WEAK_EVIDENCE = "grid_weak_evidence"
    """Grid path: the best transform's evidence against chance is below the bar."""
    GRID_AMBIGUOUS = "grid_ambiguous"
    """Grid path: a distinct rival transform comes within the margin (a periodic building)."""
    GRID_CONTRADICTED = "grid_contradicted"
    """Grid path: too many walls of one map land in the other's free space."""
    SOURCES_DISAGREE = "sources_disagree"
    """Landmarks and grids each support a transform, and the two are distinct."""


REFUSAL_CODES: tuple[str, ...] = tuple(code.value for code in RefusalCode)
"""Every refusal code's value, in rule order."""


class ReasonCode(StrEnum):
    """Where a robot stands in the merge, as ``RobotStatus.reason_code``.

    ``anchored``, ``root`` and ``alone`` describe a placed robot; any other value is the
    :class:`RefusalCode` of the best match the robot had, or ``left_out`` when its map
    could not be merged at all.
    """

    ANCHORED = "anchored"
    """Placed in its component through an accepted match (``anchored_to``)."""
    ROOT = "root"
    """Its frame is its component's frame; other robots are anchored to it."""
    ALONE = "alone"
    """The only robot so far, or no other robot to compare with."""
    LEFT_OUT = "left_out"
    """Its map made the merge fail and was left out; the other robots were merged."""
    NO_LANDMARKS = RefusalCode.NO_LANDMARKS.value
    NO_CORRESPONDENCES = RefusalCode.NO_CORRESPONDENCES.value
    TOO_FEW_ANCHORS = RefusalCode.TOO_FEW_ANCHORS.value
    WEAK_EVIDENCE = RefusalCode.WEAK_EVIDENCE.value
    ANCHORS_IN_ONE_CORRIDOR = RefusalCode.ANCHORS_IN_ONE_CORRIDOR.value
    AMBIGUOUS = RefusalCode.AMBIGUOUS.value
    GRIDS_DISAGREE = RefusalCode.GRIDS_DISAGREE.value
    REPETITIVE = RefusalCode.REPETITIVE.value
    CHAIN_INCONSISTENT = RefusalCode.CHAIN_INCONSISTENT.value
    GRID_NO_OVERLAP = RefusalCode.GRID_NO_OVERLAP.value
    GRID_WEAK_EVIDENCE = RefusalCode.GRID_WEAK_EVIDENCE.value
    GRID_AMBIGUOUS = RefusalCode.GRID_AMBIGUOUS.value
    GRID_CONTRADICTED = RefusalCode.GRID_CONTRADICTED.value
    SOURCES_DISAGREE = RefusalCode.SOURCES_DISAGREE.value

    @classmethod
    def of_refusal(cls, code: RefusalCode) -> ReasonCode:
        """The status code for a robot whose best match was refused with ``code``."""
        return cls(code.value)
