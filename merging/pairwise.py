"""Matching two robots' maps with unknown relative pose, and deciding whether to merge."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from merging.candidates import Candidates, find_candidates, layout_descriptors, rotation_seeds
from merging.config import MergeConfig
from merging.decision import accept_message, decide, message
from merging.features import MapFeatures, subset_features
from merging.grid_overlay import WallLayers, wall_agreement
from merging.verify import Alignment, local_support, pose_distance, seed_transforms, verify
from schemas import RefusalCode
from schemas.geometry import Pose, compose, invert

__all__ = [
    "PairMatch",
    "anchor_spread",
    "match_pair",
    "revalidate",
    "self_similarity",
    "verified_alignments",
]


@dataclass(frozen=True)
class PairMatch:
    """The outcome of matching map B against map A.

    Attributes
    ----------
    robot_a, robot_b : str
    refusal : RefusalCode or None
        The first decision rule that failed (:data:`merging.decision.RULES`); None when
        the evidence is strong enough to anchor B in A's frame.
    reason : str
        In words, why it was accepted or refused (:func:`merging.decision.message`).
    best : Alignment or None
        The best-supported transform (B into A) and its inliers, even when refused.
    second_evidence : float
        Evidence (nats, >= 0) of the best transform distinct from ``best``.
    self_similarity : float
        How well the matched landmarks of the larger map fit a shifted copy of that map,
        as a share of how well they fit themselves (0..1; high in a repetitive building;
        0 when the map's own walls refute the shift, or when the decision stopped before
        that rule). See :func:`self_similarity`.
    acceptance : float or None
        Wall agreement of the two grids under ``best`` (:func:`merging.grid_overlay.
        wall_agreement`, an acceptance index on occupied cells) when both maps carry grids.
    confidence : float
        0..1, see :func:`_confidence`.
    """

    robot_a: str
    robot_b: str
    refusal: RefusalCode | None
    reason: str
    best: Alignment | None
    second_evidence: float = 0.0
    self_similarity: float = 0.0
    acceptance: float | None = None
    confidence: float = 0.0

    @property
    def accepted(self) -> bool:
        """True when every decision rule passed."""
        return self.refusal is None and self.best is not None

    @property
    def pose(self) -> Pose | None:
        """Pose of B's frame in A's frame, when there is a best alignment."""
        return None if self.best is None else self.best.pose


def _confidence(best: float, second: float, scale: float) -> float:
    """``1 - exp(-(best - second) / scale)``: 0 when two transforms tie, near 1 far ahead.

    ``best`` and ``second`` are evidence in nats; ``scale`` is the evidence a merge needs.
    A score for people, not a calibrated probability.
    """
    return float(np.clip(1.0 - math.exp(-max(0.0, best - second) / max(scale, 1e-9)), 0.0, 1.0))


def anchor_spread(points: NDArray[np.float64]) -> float:
    """Standard deviation of anchor positions across their main direction, metres.

    The square root of the smaller eigenvalue of the positions' covariance: near the
    corridor's half width when every anchor lies in one straight corridor, several metres
    when they span two directions.
    """
    if points.shape[0] < 2:
        return 0.0
    cov = np.cov(points.T)
    return float(math.sqrt(max(0.0, float(np.linalg.eigvalsh(cov)[0]))))


def _distinct(p: Pose, q: Pose, points: NDArray[np.float64], config: MergeConfig) -> bool:
    """True when two transforms place ``points`` apart or differ in rotation."""
    shift, turn = pose_distance(p, q, points)
    vc = config.verification
    return shift >= vc.distinct_translation or turn >= vc.distinct_rotation


def _select_hypotheses(
    transforms: NDArray[np.float64],
    scores: NDArray[np.float64],
    reference: NDArray[np.float64],
    config: MergeConfig,
    exclude: Pose | None = None,
) -> list[int]:
    """Best-scoring hypotheses that are distinct from each other (greedy)."""
    order = np.argsort(-scores, kind="stable")
    order = order[scores[order] >= config.verification.min_local_support]
    chosen: list[int] = []
    picked: list[Pose] = []
    if exclude is not None:
        picked.append(exclude)
    for h in order.tolist():
        pose: Pose = (float(transforms[h, 0]), float(transforms[h, 1]), float(transforms[h, 2]))
        if not all(_distinct(pose, other, reference, config) for other in picked):
            continue
        picked.append(pose)
        chosen.append(h)
        if len(chosen) >= config.verification.hypotheses_verified:
            break
    return chosen


def _alignments(
    fa: MapFeatures,
    fb: MapFeatures,
    candidates: Candidates,
    config: MergeConfig,
    warm_start: Pose | None = None,
    exclude: Pose | None = None,
) -> list[Alignment]:
    """Verified, refined and de-duplicated alignments, best first."""
    seeds = rotation_seeds(fa, fb, candidates, config)
    transforms = seed_transforms(fa, fb, seeds)
    scores = local_support(fa, fb, seeds, transforms, config)
    centroid = fb.xy.mean(axis=0, keepdims=True)
    results: list[Alignment] = []
    if warm_start is not None:
        results.append(verify(fa, fb, warm_start, None, config))
    for h in _select_hypotheses(transforms, scores, centroid, config, exclude):
        pose: Pose = (float(transforms[h, 0]), float(transforms[h, 1]), float(transforms[h, 2]))
        results.append(verify(fa, fb, pose, int(seeds.b[h]), config))
    if fa.compass and fb.compass:
        results = [r for r in results if abs(r.pose[2]) <= config.candidates.compass_tolerance]
    if exclude is not None:
        results = [r for r in results if _distinct(r.pose, exclude, fb.xy, config)]
    results.sort(key=lambda r: r.ranking)
    unique: list[Alignment] = []
    for r in results:
        if not any(_same_alignment(r, u, fb, config) for u in unique):
            unique.append(r)
    return unique


def _strongest_rival(
    rivals: list[Alignment],
    grids: tuple[WallLayers, WallLayers] | None,
    best_agreement: float | None,
    config: MergeConfig,
) -> float:
    """Evidence (>= 0) of the strongest rival the grids do not refute.

    A rival transform whose walls land in the other robot's free space is contradicted
    by the grids and does not make the match ambiguous: its wall agreement is below
    ``min_acceptance``, or more than ``rival_agreement_margin`` below the best
    transform's. A rival the grids cannot judge (no grids, too little overlap) counts.
    """
    dc = config.decision
    floor = dc.min_acceptance
    if best_agreement is not None:
        floor = max(floor, best_agreement - dc.rival_agreement_margin)
    for rival in sorted(rivals, key=lambda r: -r.evidence):
        if rival.evidence <= 0:
            break
        if grids is not None:
            agreement = wall_agreement(grids[0], grids[1], rival.pose)
            if agreement is not None and agreement < floor:
                continue
        return rival.evidence
    return 0.0


def _same_alignment(r: Alignment, u: Alignment, fb: MapFeatures, config: MergeConfig) -> bool:
    """Two verified alignments are one when they share most correspondences.

    Comparing correspondences rather than poses keeps two refinements of the same
    match (which differ by a degree of drift across a large map) together, and keeps
    apart a shifted copy that merely happens to lie close.
    """
    if r.count and u.count:
        shared = len(
            set(zip(r.a.tolist(), r.b.tolist(), strict=True))
            & set(zip(u.a.tolist(), u.b.tolist(), strict=True))
        )
        if shared >= 0.5 * min(r.count, u.count):
            return True
        # Drift across a large overlap can split one match into two local fits: they put
        # each other's anchors within the match gate and turn by a few degrees only.
        shift, turn = pose_distance(r.pose, u.pose, fb.xy[r.b])
        vc = config.verification
        return shift < vc.max_match_radius and turn < vc.distinct_rotation
    return not _distinct(r.pose, u.pose, fb.xy, config)


def self_similarity(
    features: MapFeatures, nodes: NDArray[np.int64], config: MergeConfig
) -> tuple[float, Pose | None]:
    """How well the matched landmarks fit elsewhere in their own map, 0..1.

    The matched landmarks, as a pattern, are aligned with their own map: the identity
    fits them perfectly with evidence ``E_id``; the best transform distinct from the
    identity fits them with evidence ``E_s``. A regular grid of identical corridors fits
    itself shifted by one period almost as well as unshifted, so ``E_s / E_id`` is near
    one and the match could be off by one period; in an irregular building a shifted
    copy only fits by chance and the ratio is small.

    Parameters
    ----------
    features : MapFeatures
    nodes : ndarray of shape (k,), int64
        The matched nodes of this map.
    config : MergeConfig

    Returns
    -------
    ratio : float
        ``max(0, E_s) / E_id``, clipped to 0..1; 0 when fewer than two nodes.
    shift : (x, y, theta) or None
        The best non-identity self-transform (the map's "period"), if any.
    """
    dc = config.decision
    if nodes.size < 2:
        return 0.0, None
    if nodes.size > dc.self_similarity_pattern:
        # A period shows in any large enough piece: keep the landmarks nearest the centre.
        centre = features.xy[nodes].mean(axis=0)
        order = np.argsort(np.linalg.norm(features.xy[nodes] - centre, axis=1), kind="stable")
        nodes = nodes[order[: dc.self_similarity_pattern]]
    pattern = subset_features(features, np.sort(nodes))
    identity: Pose = (0.0, 0.0, 0.0)
    # A map against a copy of itself: no drift between the two, so one rigid transform
    # (local fits would score the copies with leave-one-out residuals, larger than the
    # identity's zero ones, and understate the period).
    rigid = replace(config, verification=replace(config.verification, bend_length=0.0))
    own = verify(features, pattern, identity, None, rigid).evidence
    if own <= 0:
        return 0.0, None
    quick = replace(
        rigid,
        candidates=replace(config.candidates, candidates_per_node=dc.self_similarity_candidates),
        verification=replace(rigid.verification, hypotheses_verified=dc.self_similarity_hypotheses),
    )
    cand = find_candidates(features, pattern, quick, both_ways=False)
    rivals = _alignments(features, pattern, cand, quick, exclude=identity)
    if not rivals:
        return 0.0, None
    return float(np.clip(rivals[0].evidence / own, 0.0, 1.0)), rivals[0].pose


class _Facts:
    """:class:`merging.decision.PairFacts` of one pair, each fact computed when first asked.

    Parameters
    ----------
    fa, fb : MapFeatures
    best : Alignment
    rivals : list of Alignment
        The other verified transforms (empty when re-validating).
    rival_floor : float
        Rival evidence known from before (the last full search's), nats.
    config : MergeConfig
    """

    def __init__(
        self,
        fa: MapFeatures,
        fb: MapFeatures,
        best: Alignment,
        rivals: list[Alignment],
        rival_floor: float,
        config: MergeConfig,
    ) -> None:
        self.fa, self.fb, self.config = fa, fb, config
        self._best, self._rivals, self._rival_floor = best, rivals, rival_floor
        self.grids = None if fa.walls is None or fb.walls is None else (fa.walls, fb.walls)

    @property
    def best(self) -> Alignment:
        return self._best

    @cached_property
    def anchors(self) -> int:
        return self._best.anchor_count(self.config.decision.anchor_kind_weight)

    @cached_property
    def spread(self) -> float:
        return anchor_spread(self.fa.xy[self._best.a])

    @cached_property
    def acceptance(self) -> float | None:
        return None if self.grids is None else wall_agreement(*self.grids, self._best.pose)

    @cached_property
    def verified_rival_evidence(self) -> float:
        """The strongest unrefuted rival among the verified transforms and the floor."""
        found = _strongest_rival(self._rivals, self.grids, self.acceptance, self.config)
        return max(found, self._rival_floor)

    @cached_property
    def _period(self) -> tuple[float, Pose | None]:
        """Self-similarity of the larger map at the anchors, and the best transform shifted
        by that map's period (the rival that matters most in a repetitive building)."""
        fa, fb, best, config = self.fa, self.fb, self._best, self.config
        # The larger map holds more of the building around the pattern, so a period shows
        # there first; testing one map halves the cost.
        if fa.size >= fb.size:
            similarity, period = self_similarity(fa, best.a, config)
            rival_pose = None if period is None else compose(period, best.pose)
            own = fa.walls
        else:
            similarity, period = self_similarity(fb, best.b, config)
            rival_pose = None if period is None else compose(best.pose, invert(period))
            own = fb.walls
        if period is not None and own is not None:
            # The landmarks repeat, but do the walls? A period the map's own grid refutes
            # (its walls shifted land in its free space) is no period of the building.
            agreement = wall_agreement(own, own, period)
            if agreement is not None and agreement < config.decision.min_period_agreement:
                similarity = 0.0
        return similarity, rival_pose

    @cached_property
    def rival_evidence(self) -> float:
        second = self.verified_rival_evidence
        rival_pose = self._period[1]
        if rival_pose is not None:
            shifted = verify(self.fa, self.fb, rival_pose, None, self.config)
            if not _same_alignment(shifted, self._best, self.fb, self.config):
                shifted_evidence = _strongest_rival(
                    [shifted], self.grids, self.acceptance, self.config
                )
                second = max(second, shifted_evidence)
        return second

    @cached_property
    def self_similarity(self) -> float:
        return self._period[0]


def _decided(facts: _Facts, note: str = "") -> PairMatch:
    """Evaluate :data:`merging.decision.RULES` on ``facts`` and record the outcome."""
    fa, fb, config = facts.fa, facts.fb, facts.config
    code = decide(facts, config.decision)
    # Facts the decision did not get to are reported as far as they are known cheaply.
    second = (
        facts.rival_evidence
        if "rival_evidence" in facts.__dict__
        else facts.verified_rival_evidence
    )
    similarity = facts.self_similarity if "_period" in facts.__dict__ else 0.0
    if code is not None:
        return PairMatch(
            fa.robot_id,
            fb.robot_id,
            code,
            message(code, facts, config.decision),
            facts.best,
            second,
            similarity,
            facts.acceptance,
        )
    return PairMatch(
        fa.robot_id,
        fb.robot_id,
        None,
        accept_message(facts, note),
        facts.best,
        second,
        similarity,
        facts.acceptance,
        _confidence(facts.best.evidence, second, config.decision.min_evidence),
    )


def verified_alignments(
    fa: MapFeatures,
    fb: MapFeatures,
    config: MergeConfig,
    *,
    warm_start: Pose | None = None,
) -> list[Alignment]:
    """The search of :func:`match_pair`: verified, distinct alignments of B into A, best first.

    Up to ``config.verification.hypotheses_verified`` hypotheses (plus ``warm_start``)
    are verified; the first is the best transform, the others its rivals. Empty when
    either map has no landmark.
    """
    if fa.size == 0 or fb.size == 0:
        return []
    cc = config.candidates
    hist_a = layout_descriptors(fa, cc.neighbour_radius, cc.histogram_bin)
    hist_b = layout_descriptors(fb, cc.neighbour_radius, cc.histogram_bin)
    cand = find_candidates(fa, fb, config, hist_a, hist_b)
    return _alignments(fa, fb, cand, config, warm_start=warm_start)


def match_pair(
    fa: MapFeatures,
    fb: MapFeatures,
    config: MergeConfig,
    *,
    warm_start: Pose | None = None,
) -> PairMatch:
    """Estimate the pose of B's frame in A's and decide whether the evidence suffices.

    Candidate correspondences come from node signatures (kind, exits, layout); each
    candidate and each rotation its exits allow is a transform hypothesis; the most
    locally supported distinct hypotheses are verified on the whole maps and refined by
    least squares (transform clustering and growing, after Huang and Beevers 2005). The
    best one is accepted when every rule of :data:`merging.decision.RULES` passes
    (enough anchors, enough evidence, anchors not along one corridor, no rival, grids not
    contradicting, no repetitive structure; docs/merging.md §4). The grids are the wall
    layers the features carry (``MapFeatures.walls``), when both robots sent one.

    Parameters
    ----------
    fa, fb : MapFeatures
    config : MergeConfig
    warm_start : (x, y, theta), optional
        The previous pose of B in A, verified first.

    Returns
    -------
    PairMatch
    """
    ra, rb = fa.robot_id, fb.robot_id
    if fa.size == 0 or fb.size == 0:
        code = RefusalCode.NO_LANDMARKS
        return PairMatch(ra, rb, code, "no landmarks to match yet", None)
    found = verified_alignments(fa, fb, config, warm_start=warm_start)
    if not found or found[0].count == 0:
        code = RefusalCode.NO_CORRESPONDENCES
        return PairMatch(ra, rb, code, "no consistent landmark correspondences", None)
    return _decided(_Facts(fa, fb, found[0], list(found[1:]), 0.0, config))


def revalidate(
    fa: MapFeatures, fb: MapFeatures, previous: PairMatch, config: MergeConfig
) -> PairMatch | None:
    """Re-check an accepted match on newer maps at its last pose, without a new search.

    The alignment is verified and refined from the previous pose and must pass every
    rule of :data:`merging.decision.RULES`, as in :func:`match_pair`: the rival is the
    strongest of the last full search's rival and the best transform shifted by the
    map's period, and the self-similarity is measured again on the newer maps. None when
    a rule fails: the caller then searches again.
    """
    if not previous.accepted or previous.best is None or fa.size == 0 or fb.size == 0:
        return None
    best = verify(fa, fb, previous.best.pose, None, config)
    facts = _Facts(fa, fb, best, [], previous.second_evidence, config)
    match = _decided(facts, "verified again at the last pose")
    return match if match.accepted else None
