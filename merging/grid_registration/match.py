"""Registering two occupancy grids: hypotheses, search, refinement and the decision."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from merging.grid_registration.config import GridRegistrationConfig
from merging.grid_registration.evidence import (
    Background,
    PeakTail,
    background,
    log_likelihood_ratio,
    peak_tail,
    significance,
    uniqueness,
)
from merging.grid_registration.levels import GridLevel, PreparedGrid, prepare_grid
from merging.grid_registration.rotation import rotation_hypotheses
from merging.grid_registration.translation import (
    counts_at,
    counts_many,
    map_pose,
    peaks,
    refine,
    shift_counts,
)
from schemas import OccupancyGrid
from schemas.geometry import Pose, angle_diff, invert, transform_points, wrap_angle

__all__ = [
    "GridMatch",
    "GridRefusal",
    "grid_decision",
    "match_grids",
    "match_prepared",
    "reverify_prepared",
]


class GridRefusal(enum.Enum):
    """Why the grid path refused a pair (None on a :class:`GridMatch` that was accepted)."""

    NO_OVERLAP = "no_overlap"
    """A grid has no walls or free space, or too few wall patches meet the other's known area."""
    WEAK = "weak"
    """The best transform's evidence against chance is below the bar."""
    AMBIGUOUS = "ambiguous"
    """A distinct rival transform comes within the margin (a periodic building)."""
    CONTRADICTED = "contradicted"
    """Too many walls of one map land in the other's free space under the best transform."""


@dataclass(frozen=True)
class GridMatch:
    """The outcome of registering grid B against grid A.

    Attributes
    ----------
    accepted : bool
    pose : (x, y, theta) or None
        Pose of B's map frame in A's (``p_A = R(theta) p_B + (x, y)``, as
        :attr:`merging.pairwise.PairMatch.pose`); None when nothing could be searched.
    evidence : float
        Log-likelihood ratio of the best transform against chance, less the
        look-elsewhere discount ``log`` (independent transforms searched), nats.
    rival_evidence : float
        The same for the best transform distinct from it, nats (-inf when none).
    background : Background or None
        The chance model of this pair.
    overlap : float
        Share of the smaller map's walls that land in the other's known area (0..1).
    agree_share, free_share : float
        Shares of the tested wall cells meeting a wall, and landing in free space.
    patches : float
        Effective independent wall patches tested under the best transform.
    refusal : GridRefusal or None
    reason : str
    centre : (float, float) or None
        Centre of the overlap in A's frame, metres.
    significance : float
        How far the best transform stands out of this pair's own chance peaks, nats
        (:func:`merging.grid_registration.evidence.significance`); -inf when unknown.
    tail : PeakTail or None
        The tail of the pair's distinct peaks that ``significance`` is measured against.
    """

    accepted: bool
    pose: Pose | None
    evidence: float
    rival_evidence: float
    background: Background | None
    overlap: float
    agree_share: float
    free_share: float
    patches: float
    refusal: GridRefusal | None
    reason: str
    centre: tuple[float, float] | None = None
    significance: float = -math.inf
    tail: PeakTail | None = None


@dataclass(frozen=True)
class _Candidate:
    pose: Pose
    llr: float
    refined: bool


def _refuse(refusal: GridRefusal, reason: str) -> GridMatch:
    return GridMatch(False, None, 0.0, -math.inf, None, 0.0, 0.0, 0.0, 0.0, refusal, reason)


def _moved_centres(
    poses: NDArray[np.float64], centre_b: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Where each transform (rows of ``(x, y, theta)``) puts B's overlap centre, shape (n, 2)."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    x, y = float(centre_b[0]), float(centre_b[1])
    return np.column_stack([c * x - s * y + poses[:, 0], s * x + c * y + poses[:, 1]])


def _apart(
    theta: float | NDArray[np.float64],
    at: NDArray[np.float64],
    ref_theta: float | NDArray[np.float64],
    ref_at: NDArray[np.float64],
    config: GridRegistrationConfig,
) -> NDArray[np.bool_]:
    """Whether transforms are distinct: they turn apart by more than ``distinct_rotation``
    or put B's overlap centre (``at``, ``ref_at``: from :func:`_moved_centres`) more than
    ``distinct_translation`` apart. Broadcasts like numpy."""
    turn = np.abs(np.asarray(angle_diff(theta, ref_theta), dtype=np.float64))
    shift = np.hypot(*np.moveaxis(at - ref_at, -1, 0))
    return np.asarray(
        (turn > config.distinct_rotation) | (shift > config.distinct_translation), dtype=bool
    )


def _distinct_peaks(
    poses: NDArray[np.float64],
    values: NDArray[np.float64],
    best: Pose,
    centre_b: NDArray[np.float64],
    config: GridRegistrationConfig,
) -> list[float]:
    """LLRs of the peaks (rows of ``poses``) distinct from ``best`` and from each other,
    best first (greedy, by :func:`_apart`)."""
    at = _moved_centres(poses, centre_b)
    best_at = _moved_centres(np.asarray([best], dtype=np.float64), centre_b)[0]
    kept: list[int] = []
    for i in np.argsort(-values, kind="stable").tolist():
        if not _apart(poses[i, 2], at[i], best[2], best_at, config):
            continue
        if kept and not np.all(_apart(poses[i, 2], at[i], poses[kept, 2], at[kept], config)):
            continue
        kept.append(i)
        if len(kept) >= config.tail_count:
            break
    return [float(values[i]) for i in kept]


def match_prepared(
    a: PreparedGrid,
    b: PreparedGrid,
    config: GridRegistrationConfig,
    *,
    compass: bool = False,
) -> GridMatch:
    """:func:`match_grids` on grids already prepared with :func:`prepare_grid`."""
    ca, cb = a.coarse, b.coarse
    rotations = rotation_hypotheses(
        a.fine.walls, b.fine.walls, a.fine.resolution, config, compass=compass
    )
    if compass:
        # level frames may be turned against the map frames: compass maps' map frames agree
        rotations = np.asarray(wrap_angle(rotations + cb.frame[2] - ca.frame[2]), dtype=np.float64)
    counts = shift_counts(ca, cb, rotations)
    bg = background(counts, config)
    if bg is None:
        return _refuse(GridRefusal.NO_OVERLAP, "the grids overlap nowhere enough to compare walls")
    per_patch = ca.resolution / config.patch_length
    radius = max(1, round(config.distinct_translation / ca.resolution))

    poses: list[Pose] = []  # every rotation's peaks, for the tail of chance peaks
    searched: list[int] = []  # the first peaks_per_rotation of each: the candidates
    per_rotation = max(config.peaks_per_rotation, config.tail_peaks_per_rotation)
    for s in counts:
        llr = log_likelihood_ratio(s.agree, s.free, s.tested, ca.resolution, bg, config)
        valid = s.tested * per_patch >= config.min_patches
        rows, cols = peaks(llr, valid, radius, per_rotation)
        for k, (tx, ty) in enumerate(s.translation(rows, cols).tolist()):
            if k < config.peaks_per_rotation:
                searched.append(len(poses))
            poses.append(map_pose(ca, cb, (tx, ty, s.theta)))
    # every peak's wall tests at once: the same floats as evaluate() one by one
    values = log_likelihood_ratio(*counts_many(ca, cb, poses), ca.resolution, bg, config)
    found = [_Candidate(poses[i], float(values[i]), False) for i in searched]
    if not found:
        return _refuse(GridRefusal.NO_OVERLAP, "no transform tests enough walls")
    found.sort(key=lambda c: -c.llr)
    for i, cand in enumerate(found[: config.candidates_refined]):
        pose = refine(ca, cb, cand.pose, config.refine_truncation[0], config)
        pose = refine(a.fine, b.fine, pose, config.refine_truncation[1], config)
        value = _evaluate(ca, cb, pose, bg, config)[0]
        if value > cand.llr:
            found[i] = _Candidate(pose, value, True)
    best = max(found, key=lambda c: c.llr)
    counted = _evaluate(ca, cb, best.pose, bg, config)
    centre = counted[4]
    if not np.all(np.isfinite(centre)):
        return _refuse(GridRefusal.NO_OVERLAP, "the best transform tests no wall")
    centre_b = transform_points(invert(best.pose), centre[None, :])[0]
    # the best distinct rival among the candidates, and the tail among all peaks
    tried = np.asarray([c.pose for c in found], dtype=np.float64)
    best_at = _moved_centres(np.asarray([best.pose], dtype=np.float64), centre_b)[0]
    apart = _apart(tried[:, 2], _moved_centres(tried, centre_b), best.pose[2], best_at, config)
    rival = max(
        (c.llr for c, far in zip(found, apart.tolist(), strict=True) if far and c is not best),
        default=-math.inf,
    )
    peak_poses = np.asarray(poses, dtype=np.float64)
    tail = peak_tail(_distinct_peaks(peak_poses, values, best.pose, centre_b, config), config)
    return _decided(a, b, best.pose, counted, bg, rival - bg.log_transforms, tail, config)


_Counted = tuple[float, float, float, float, NDArray[np.float64]]
"""(LLR, agreeing, free, tested wall cells, overlap centre) of one transform."""


def _evaluate(
    ca: GridLevel, cb: GridLevel, pose: Pose, bg: Background, config: GridRegistrationConfig
) -> _Counted:
    """The wall tests of B's coarse level under ``pose`` in A's, and their LLR."""
    agree, free, tested, centre = counts_at(ca, cb, pose)
    value = float(log_likelihood_ratio(agree, free, tested, ca.resolution, bg, config))
    return value, agree, free, tested, centre


def _decided(
    a: PreparedGrid,
    b: PreparedGrid,
    pose: Pose,
    counted: _Counted,
    bg: Background,
    rival_evidence: float,
    tail: PeakTail | None,
    config: GridRegistrationConfig,
    note: str = "",
) -> GridMatch:
    """The match at ``pose`` with its evidence against chance and the rules applied."""
    value, agree, free, tested, centre = counted
    evidence = value - bg.log_transforms
    standout = significance(value, tail)
    patches = tested * a.coarse.resolution / (config.patch_length * bg.design_effect)
    agree_share = agree / tested if tested > 0 else 0.0
    free_share = free / tested if tested > 0 else 0.0
    refusal, reason = grid_decision(
        patches,
        free_share,
        evidence,
        rival_evidence,
        config,
        significance=standout,
        uniqueness=uniqueness(evidence - rival_evidence, tail),
    )
    if refusal is None:
        reason = (
            f"{reason}{note}: {evidence:.1f} nats against chance, "
            f"{_standing(standout, 'its')}, "
            f"rival {max(rival_evidence, 0.0):.1f}, {agree_share:.0%} of "
            f"{patches:.0f} wall patches meet walls"
        )
    return GridMatch(
        refusal is None,
        pose,
        evidence,
        rival_evidence,
        bg,
        _overlap(a, b, pose),
        agree_share,
        free_share,
        patches,
        refusal,
        reason,
        (float(centre[0]), float(centre[1])),
        standout,
        tail,
    )


def reverify_prepared(
    a: PreparedGrid,
    b: PreparedGrid,
    previous: GridMatch,
    config: GridRegistrationConfig,
) -> GridMatch | None:
    """Re-check an accepted grid match on newer grids at its last pose, without a search.

    The pose is refined from ``previous.pose`` (coarse then fine level, as after the
    search of :func:`match_prepared`) and its wall tests counted again on the new grids;
    the background (chance rates, design effect, transforms tried), the best distinct
    rival and the tail of chance peaks are those of the last full search, as
    :func:`merging.pairwise.revalidate` does for landmarks. Every rule of
    :func:`grid_decision` is applied to the new counts.

    Parameters
    ----------
    a, b : PreparedGrid
        The two grids now.
    previous : GridMatch
        The pair's last grid match (a full search's, or an earlier re-check's).
    config : GridRegistrationConfig

    Returns
    -------
    GridMatch or None
        The accepted match at the refined pose; None when ``previous`` was not accepted
        or a rule fails now (the caller then searches again).
    """
    bg = previous.background
    if not previous.accepted or previous.pose is None or bg is None:
        return None
    ca, cb = a.coarse, b.coarse
    pose = refine(ca, cb, previous.pose, config.refine_truncation[0], config)
    pose = refine(a.fine, b.fine, pose, config.refine_truncation[1], config)
    counted = _evaluate(ca, cb, pose, bg, config)
    if counted[3] <= 0 or not np.all(np.isfinite(counted[4])):
        return None
    again = _decided(
        a,
        b,
        pose,
        counted,
        bg,
        previous.rival_evidence,
        previous.tail,
        config,
        " (checked again at the last pose)",
    )
    return again if again.accepted else None


def walls_at(
    a: PreparedGrid,
    b: PreparedGrid,
    pose: Pose,
    background: Background,
    config: GridRegistrationConfig,
) -> tuple[float, float]:
    """The grid path's wall tests of another path's transform: free share and patches.

    Parameters
    ----------
    a, b : PreparedGrid
    pose : (x, y, theta)
        B's map frame in A's (metres, radians), e.g. a landmark match's.
    background : Background
        This pair's chance model (its design effect turns tested cells into patches).
    config : GridRegistrationConfig

    Returns
    -------
    (float, float)
        Share of the tested wall cells (both directions, coarse level) that land in the
        other map's free space, 0..1 (0 when none is tested), and the effective
        independent wall patches tested.
    """
    _, free, tested, _ = counts_at(a.coarse, b.coarse, pose)
    per_patch = a.coarse.resolution / (config.patch_length * background.design_effect)
    return (free / tested if tested > 0 else 0.0), tested * per_patch


def _standing(significance: float, whose: str) -> str:
    """How far a transform stands out of ``whose`` chance peaks, in words for a reason."""
    if math.isfinite(significance):
        return f"{significance:.1f} above {whose} chance peaks"
    return "too few distinct chance peaks to compare with"


def _nats(value: float) -> str:
    """A significance for a reason: its value, or what is missing."""
    return f"{value:.1f}" if math.isfinite(value) else "no tail of chance peaks"


def grid_decision(
    patches: float,
    free_share: float,
    evidence: float,
    rival_evidence: float,
    config: GridRegistrationConfig,
    *,
    significance: float,
    uniqueness: float = -math.inf,
) -> tuple[GridRefusal | None, str]:
    """The grid path's rules, in order, on the facts of the best transform.

    1. ``NO_OVERLAP``: fewer than ``min_patches`` effective wall patches tested;
    2. ``CONTRADICTED``: more than ``max_free_share`` of the tested walls land in the other
       map's free space (beyond what true pairs show: clutter, doors, people);
    3. ``WEAK``: evidence below ``min_evidence``, unless the best transform also stands
       out of the pair's own chance peaks (significance at least ``min_significance``)
       and its evidence is at least ``min_evidence_significant``: two calibrations
       against chance, the model's (its LLR less the look-elsewhere discount) and the
       pair's own peaks' (which needs no independence of the wall tests), and a
       transform that passes both needs less of either;
    4. ``CONTRADICTED``: more than ``clean_free_share`` land in free space and the best
       distinct rival is within ``contested_margin``: a contested transform must be
       unique in the building (mirrored and repeated wings agree this well too, but
       always with a close rival). A transform that stands out of its chance peaks as in
       rule 3 and whose lead is itself unlikely for the top two of them (``uniqueness``
       at least ``min_significance``) is not asked for that empirical lead;
    5. ``AMBIGUOUS``: the best distinct rival within ``min_margin``.

    Parameters
    ----------
    patches : float
        Effective independent wall patches tested.
    free_share : float
        Share of tested wall cells landing in free space, 0..1.
    evidence, rival_evidence : float
        Nats against chance, after the look-elsewhere discount.
    config : GridRegistrationConfig
    significance : float
        Nats above the pair's chance peaks
        (:func:`merging.grid_registration.evidence.significance`).
    uniqueness : float
        Nats by which the lead over the best distinct rival is unlikely for the pair's
        two largest chance peaks (:func:`merging.grid_registration.evidence.uniqueness`);
        the default, -inf, never relaxes the contested rule.

    Returns
    -------
    (GridRefusal or None, str)
        The refusal (None: accepted) and its reason in words ("grids agree" when accepted).
    """
    margin = evidence - rival_evidence
    if patches < config.min_patches:
        return (
            GridRefusal.NO_OVERLAP,
            f"only {patches:.1f} independent wall patches overlap; {config.min_patches} needed",
        )
    if free_share > config.max_free_share:
        return (
            GridRefusal.CONTRADICTED,
            f"{free_share:.0%} of the overlapping walls land in the other map's free space",
        )
    standing_out = (
        significance >= config.min_significance and evidence >= config.min_evidence_significant
    )
    if evidence < config.min_evidence and not standing_out:
        standing = _standing(significance, "this pair's")
        return (
            GridRefusal.WEAK,
            f"weak grid evidence: {evidence:.1f} nats against chance, {standing}; "
            f"{config.min_evidence:.0f} needed, or "
            f"{config.min_evidence_significant:.0f} with {config.min_significance:.0f} above "
            "the chance peaks",
        )
    contested = free_share > config.clean_free_share and margin < config.contested_margin
    if contested and not (standing_out and uniqueness >= config.min_significance):
        return (
            GridRefusal.CONTRADICTED,
            f"{free_share:.0%} of the overlapping walls land in the other map's free space "
            f"and a distinct transform comes within {margin:.1f} nats "
            f"({config.contested_margin:.0f} needed when more than "
            f"{config.clean_free_share:.0%} contradict, or a transform and a lead each "
            f"{config.min_significance:.0f} above the chance peaks: "
            f"{_nats(significance)} and {_nats(uniqueness)})",
        )
    if margin < config.min_margin:
        return (
            GridRefusal.AMBIGUOUS,
            f"ambiguous grids: a distinct transform has {rival_evidence:.1f} nats against "
            f"{evidence:.1f} (a repetitive building)",
        )
    return None, "grids agree"


def _overlap(a: PreparedGrid, b: PreparedGrid, pose: Pose) -> float:
    """Share of the smaller map's walls (coarse) inside the other's known area."""
    shares = []
    for src, dst, transform in ((b, a, pose), (a, b, invert(pose))):
        pts = transform_points(src.coarse.frame, src.coarse.walls)
        local = transform_points(invert(dst.coarse.frame), transform_points(transform, pts))
        col = np.rint(local[:, 0] / dst.coarse.resolution).astype(np.int64)
        row = np.rint(local[:, 1] / dst.coarse.resolution).astype(np.int64)
        h, w = dst.coarse.shape
        inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        hit = np.zeros(pts.shape[0], dtype=bool)
        hit[inside] = dst.coarse.known[row[inside], col[inside]]
        shares.append((src.coarse.wall_count, float(hit.mean()) if hit.size else 0.0))
    return min(shares)[1]


def match_grids(
    grid_a: OccupancyGrid,
    grid_b: OccupancyGrid,
    config: GridRegistrationConfig | None = None,
    *,
    compass: bool = False,
) -> GridMatch:
    """Register grid B against grid A and decide whether the grids alone support a merge.

    Rotation hypotheses come from the two Hough spectra (Carpin 2008); for each, every
    translation is scored at once by FFT cross-correlation of wall and free-space layers
    on the coarse level; the best local maxima are refined by Gauss-Newton on the distance
    fields, coarse then fine (Olson 2009). The evidence of each is a log-likelihood ratio
    of its wall tests against the chance rates of this pair, discounted by the number of
    independent transforms searched (:mod:`merging.grid_registration.evidence`). The best
    is accepted by the rules of :func:`grid_decision` (enough wall patches, few walls in
    free space, evidence above the bar, no close distinct rival).

    Parameters
    ----------
    grid_a, grid_b : OccupancyGrid
    config : GridRegistrationConfig, optional
    compass : bool
        Both maps are compass-referenced: only rotations near zero are searched.

    Returns
    -------
    GridMatch
    """
    config = config or GridRegistrationConfig()
    a = prepare_grid(grid_a, config)
    b = prepare_grid(grid_b, config)
    if a is None or b is None:
        return _refuse(GridRefusal.NO_OVERLAP, "a grid has no walls or no free space yet")
    return match_prepared(a, b, config, compass=compass)
