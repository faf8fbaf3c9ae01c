"""One pair's final decision from the landmark match and the grid registration together."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from merging.grid_registration import GridMatch, GridRefusal, GridRegistrationConfig, match_grids
from merging.pairwise import PairMatch
from merging.verify import Alignment
from schemas import OccupancyGrid, RefusalCode
from schemas.geometry import Pose, angle_diff, invert, transform_points

__all__ = ["combine_match", "grid_alignment", "poses_agree"]

_GRID_CODES: dict[GridRefusal, RefusalCode] = {
    GridRefusal.NO_OVERLAP: RefusalCode.GRID_NO_OVERLAP,
    GridRefusal.WEAK: RefusalCode.GRID_WEAK_EVIDENCE,
    GridRefusal.AMBIGUOUS: RefusalCode.GRID_AMBIGUOUS,
    GridRefusal.CONTRADICTED: RefusalCode.GRID_CONTRADICTED,
}
"""The global code of each refusal of the grid path."""

_LANDMARKS_SILENT = frozenset(
    {RefusalCode.NO_LANDMARKS, RefusalCode.NO_CORRESPONDENCES, RefusalCode.TOO_FEW_ANCHORS}
)
"""Landmark refusals that say only that there was too little to compare."""


def poses_agree(
    p: Pose, q: Pose, centre_a: tuple[float, float] | None, config: GridRegistrationConfig
) -> bool:
    """Whether two transforms (B into A) are one: same rotation and same overlap centre.

    ``centre_a`` is the overlap centre in A's frame; the transforms agree when they turn
    by less than ``distinct_rotation`` and put that point of B less than
    ``distinct_translation`` apart.
    """
    if abs(float(angle_diff(p[2], q[2]))) > config.distinct_rotation:
        return False
    centre = np.asarray([centre_a if centre_a is not None else (p[0], p[1])], dtype=np.float64)
    in_b = transform_points(invert(p), centre)
    gap = transform_points(p, in_b) - transform_points(q, in_b)
    return float(np.hypot(gap[0, 0], gap[0, 1])) <= config.distinct_translation


def grid_alignment(grid: GridMatch) -> Alignment:
    """An :class:`merging.verify.Alignment` from a grid pose alone: no landmark anchors."""
    assert grid.pose is not None
    empty_i = np.zeros(0, dtype=np.int64)
    empty_f = np.zeros(0, dtype=np.float64)
    return Alignment(grid.pose, empty_i, empty_i, empty_f, empty_f, 0, max(grid.evidence, 0.0))


def _confidence(best: float, second: float, scale: float) -> float:
    """``1 - exp(-(best - second) / scale)``, as PairMatch's confidence (not a probability)."""
    return float(np.clip(1.0 - math.exp(-max(0.0, best - second) / max(scale, 1e-9)), 0.0, 1.0))


def combine_match(
    match: PairMatch,
    grid_a: OccupancyGrid | None,
    grid_b: OccupancyGrid | None,
    config: GridRegistrationConfig,
    *,
    compass: bool = False,
    grid_match: GridMatch | None = None,
    landmark_walls: tuple[float, float] | None = None,
) -> tuple[PairMatch, GridMatch | None]:
    """The final decision of one pair from its landmark match and its grids.

    - No grid on either side: the landmark match as it is.
    - Landmarks accepted, grid pose agrees: accepted, the grid evidence added to the
      landmark evidence (both are log-likelihood ratios against chance, in nats;
      the grid's is counted only when positive).
    - Landmarks accepted, the grid accepted a distinct transform: refused (the two
      sources disagree). A grid that refused keeps the landmark decision, unless the
      grid path's own wall tests at the landmark transform (``landmark_walls``, which
      :func:`merging.merge.merge_maps` passes for grid-only robots) put more than
      ``config.max_free_share`` of the walls in the other map's free space over at
      least ``config.min_patches`` patches: refused as contradicted (the landmark
      path's wall agreement in :func:`merging.pairwise.match_pair` is a looser test).
    - Landmarks refused, grid accepted: accepted on the grid pose with no landmark
      anchors (a refused landmark match vetoes nothing).
    - Both refused: the landmark refusal, with the grid's reason appended.

    Parameters
    ----------
    match : PairMatch
        From :func:`merging.pairwise.match_pair` (or ``revalidate``).
    grid_a, grid_b : OccupancyGrid or None
    config : GridRegistrationConfig
    compass : bool
        Both maps are compass-referenced.
    grid_match : GridMatch, optional
        A cached registration of these two grids; computed when omitted.
    landmark_walls : (float, float), optional
        The grid path's wall tests at the landmark match's transform
        (:func:`merging.grid_registration.walls_at`: free share 0..1, effective wall
        patches); None skips the check (:func:`merging.merge.merge_maps` passes them for
        two robots with ``topology_source == "grid"`` only).

    Returns
    -------
    (PairMatch, GridMatch or None)
        The final match and the registration (None without two grids).
    """
    if grid_a is None or grid_b is None:
        return match, None
    grid = (
        grid_match
        if grid_match is not None
        else match_grids(grid_a, grid_b, config, compass=compass)
    )
    if grid.pose is None:
        # nothing to compare: an accepted landmark match stands, a refused one says why
        # the grids could not help either
        return (match if match.accepted else _both_refused(match, grid)), grid
    landmark_pose = match.pose
    agree = landmark_pose is not None and poses_agree(grid.pose, landmark_pose, grid.centre, config)
    if match.accepted:
        assert match.best is not None
        if not grid.accepted and landmark_walls is not None:
            # before the agreement test: a registration that refused the very same
            # transform as contradicted must not add its evidence to it
            free_share, patches = landmark_walls
            if patches >= config.min_patches and free_share > config.max_free_share:
                return (
                    replace(
                        match,
                        refusal=RefusalCode.GRID_CONTRADICTED,
                        reason=f"{match.reason}; but the grids contradict it: "
                        f"{free_share:.0%} of {patches:.0f} wall patches land in the other "
                        f"map's free space ({config.max_free_share:.0%} at most)",
                        confidence=0.0,
                    ),
                    grid,
                )
        if agree:
            total = match.best.evidence + max(grid.evidence, 0.0)
            best = replace(match.best, evidence=total)
            return (
                replace(
                    match,
                    best=best,
                    reason=f"{match.reason}; grids agree (+{max(grid.evidence, 0.0):.1f} nats)",
                    confidence=_confidence(total, match.second_evidence, config.min_evidence),
                ),
                grid,
            )
        if grid.accepted:
            return (
                replace(
                    match,
                    refusal=RefusalCode.SOURCES_DISAGREE,
                    reason=f"landmarks and grids disagree: {match.reason}; but {grid.reason} "
                    "at a distinct transform",
                    confidence=0.0,
                ),
                grid,
            )
        return match, grid
    if grid.accepted:
        # A refused landmark match does not veto: its transform failed the landmark rules
        # (too few anchors, one corridor, a rival, walls in free space), and the two
        # evidences are not on one scale (against a calibrated LLR the landmark nats
        # over-count by a tail scale of 13-17, the grid's by 1.5-10: docs/merging.md
        # section 4 and "Significance"), so "more nats at a distinct transform" says
        # nothing about either.
        landmark_extra = match.best.evidence if match.best is not None and agree else 0.0
        best = grid_alignment(grid)
        if match.best is not None and agree:
            best = replace(match.best, pose=grid.pose, evidence=grid.evidence + landmark_extra)
        second = max(grid.rival_evidence, 0.0)
        return (
            PairMatch(
                match.robot_a,
                match.robot_b,
                None,
                f"grid registration: {grid.reason}"
                + (f"; landmarks agree (+{landmark_extra:.1f} nats)" if landmark_extra else ""),
                best,
                second,
                match.self_similarity,
                grid.agree_share,
                _confidence(best.evidence, second, config.min_evidence),
            ),
            grid,
        )
    return _both_refused(match, grid), grid


def _both_refused(match: PairMatch, grid: GridMatch) -> PairMatch:
    """The landmark refusal with the grid's reason appended (and its code, when the
    landmarks had little to say)."""
    code = match.refusal
    if code in _LANDMARKS_SILENT and grid.refusal is not None:
        # the landmarks had little to say (a grid-only robot's derived graph): the grid
        # path's refusal is the informative one
        code = _GRID_CODES[grid.refusal]
    return replace(match, refusal=code, reason=f"{match.reason}; grids: {grid.reason}")
