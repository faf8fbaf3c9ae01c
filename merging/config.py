"""MergeConfig: every tunable parameter of the merge, one small model per stage."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = [
    "AnchoringConfig",
    "CacheConfig",
    "CandidateConfig",
    "DecisionConfig",
    "FusionConfig",
    "MergeConfig",
    "VerificationConfig",
]


@dataclass(frozen=True)
class CandidateConfig:
    """Candidate partners and rotation hypotheses (merging/candidates.py).

    Attributes
    ----------
    compass_tolerance : float
        Largest relative rotation between two compass-referenced maps, radians (the
        compass of Dedeoglu et al. 1999 has 2 degree resolution; heading noise and drift
        add to it).
    exit_tolerance : float
        Largest angle between two exits that are taken to be the same corridor, radians.
    neighbour_radius : float
        Radius of the local layout used to rank and verify candidates, metres.
    candidates_per_node : int
        Candidate partners kept per landmark after ranking by local layout.
    histogram_bin : float
        Width of a bin of the rotation-invariant layout histogram, metres.
    min_kind_weight : float
        Weakest kind pairing (``merging.features.kind_compatibility``) allowed as a
        candidate; 0.5 admits corner/T and T/X, which sonar detectors confuse.
    """

    compass_tolerance: float = math.radians(8.0)
    exit_tolerance: float = math.radians(25.0)
    neighbour_radius: float = 15.0
    candidates_per_node: int = 5
    histogram_bin: float = 1.0
    min_kind_weight: float = 0.5


@dataclass(frozen=True)
class VerificationConfig:
    """Local support, whole-map inliers, refinement and the evidence (merging/verify.py).

    Attributes
    ----------
    local_neighbours : int
        Nearest neighbours of a hypothesis' seed checked by the local support test.
    min_local_support : float
        Least local support for a hypothesis to be verified on the whole maps: the seed
        plus at least one agreeing neighbour (or a strong seed).
    hypotheses_verified : int
        Distinct transform hypotheses verified on the whole maps.
    min_inlier_kind_weight : float
        Weakest kind pairing accepted as an inlier.
    refine_rounds : int
        Rounds of inlier search and rigid refit (an ICP with kind and exit gates).
    match_radius : float
        Base distance within which a transformed landmark may match, metres.
    drift_rate : float
        Growth of the match radius with distance from the matched area's centroid,
        metres per metre (odometry drift bends distances).
    max_match_radius : float
        Cap on the match radius, metres.
    match_sigma : float
        Expected misalignment of a true match near the matched area, metres (position
        noise of sonar landmarks plus the map's local distortion).
    sigma_rate : float
        Growth of that misalignment with distance from the matched area, m per m.
    detect_probability : float
        Chance that a landmark one robot saw where the other robot went is in the other
        robot's map too (Dedeoglu et al. 1999: 75-81 % detection, 20-23 % false alarms;
        0.6 allows for the other robot's viewpoint).
    shared_link_evidence : float
        Nats added for each link joining two matched landmarks in both maps.
    distinct_translation : float
        Two transforms are distinct when they place the matched landmarks this far apart
        on average, metres ...
    distinct_rotation : float
        ... or differ by this rotation, radians.
    bend_length : float
        Length scale, metres, of the local rigid fits that let the inliers follow a map
        bent by drift (merging/local_fit.py); 0 keeps one rigid transform per pair. A
        heading random walk of ``h`` rad per sqrt(m) turns a map by ``h sqrt(d)`` over
        ``d`` metres and shifts it sideways by about ``h d^1.5``; with the benchmarks'
        ``h`` = 0.5 degrees per sqrt(m) that reaches the landmarks' own position noise
        (about 0.3 m between two maps) at d = 10 m, the length over which a map is
        rigid to within its noise (docs/merging.md, "Maps that bend").
    bend_floor : float
        Weight every inlier keeps in a local fit however far away, relative to a near
        one, > 0: far from all inliers the fit tends to the one rigid transform.
    """

    local_neighbours: int = 8
    min_local_support: float = 1.5
    hypotheses_verified: int = 6
    min_inlier_kind_weight: float = 0.5
    refine_rounds: int = 4
    match_radius: float = 1.0
    drift_rate: float = 0.04
    max_match_radius: float = 2.5
    match_sigma: float = 0.4
    sigma_rate: float = 0.02
    detect_probability: float = 0.6
    shared_link_evidence: float = 1.5
    distinct_translation: float = 1.5
    distinct_rotation: float = math.radians(10.0)
    bend_length: float = 0.0
    bend_floor: float = 0.02


@dataclass(frozen=True)
class DecisionConfig:
    """The thresholds of the decision rules (merging/decision.py, docs/merging.md §4).

    Attributes
    ----------
    min_anchors : int
        Fewest anchors that can anchor two maps. Three non-collinear points fix a rigid
        transform, but in lattice-like buildings a square of four junctions recurs
        everywhere: a corridor_grid run anchored two robots 12 m apart on four. Five cost
        nothing on the synthetic tuning seeds (BENCHMARKS.md).
    anchor_kind_weight : float
        Least kind weight of an inlier that counts as an anchor: same-kind pairs (1.0)
        and door/opening (0.8, ``merging.features.DOOR_OPENING_WEIGHT``), not corner/T.
    min_anchor_spread : float
        Least spread of the anchors across their main direction, metres (standard
        deviation; a corridor 2 m wide with doors on both walls gives about 1 m): anchors
        along one straight corridor cannot tell it from a parallel one with the same doors.
    min_evidence : float
        Least log-likelihood ratio (nats) for a merge.
    ambiguity_ratio : float
        Refuse when a distinct second transform reaches this share of the best one's
        evidence (perceptual aliasing).
    min_margin : float
        Least lead in nats of the best transform over any distinct rival: exp(margin)
        is how many times likelier the best one must be (perceptual aliasing).
    min_acceptance : float
        Wall agreement of the two grids (an acceptance index on occupied cells, after Birk
        and Carpin 2006) below which a landmark match is refused when both robots sent
        grids. Low, because maps bent by odometry drift disagree on walls across a large
        overlap (0.63 for a right transform of two odometry-only office_loop maps sharing
        49 landmarks); right transforms of sonar maps measured 0.63-0.9 end to end.
    rival_agreement_margin : float
        A rival transform whose wall agreement is this much below the best one's (or below
        ``min_acceptance``) is refuted by the grids and does not count as a rival (rivals
        measured 0.3-0.56 against 0.82-0.87 in the maze).
    self_similarity_ratio : float
        Refuse when the matched landmarks of the larger map fit a non-trivial transform of
        their own map with at least this share of the evidence with which they fit
        themselves (a repetitive building: the match could be off by one period).
    min_period_agreement : float
        A landmark period (self-similarity) whose shift the map's own walls do not repeat
        at least this well is no period of the building.
    self_similarity_pattern : int
        Most matched landmarks (those nearest their centre) tested for self-similarity: a
        period shows in any large enough piece.
    self_similarity_candidates : int
        Partners per landmark when matching a map with itself.
    self_similarity_hypotheses : int
        Rival self-alignments verified (a period shows up at once).
    """

    min_anchors: int = 5
    anchor_kind_weight: float = 0.8
    min_anchor_spread: float = 2.0
    min_evidence: float = 16.0
    ambiguity_ratio: float = 0.45
    min_margin: float = 4.0
    min_acceptance: float = 0.45
    rival_agreement_margin: float = 0.2
    self_similarity_ratio: float = 0.5
    min_period_agreement: float = 0.65
    self_similarity_pattern: int = 24
    self_similarity_candidates: int = 4
    self_similarity_hypotheses: int = 4


@dataclass(frozen=True)
class AnchoringConfig:
    """Placing N robots from their accepted matches (merging/anchoring.py).

    Attributes
    ----------
    min_evidence_chained : float
        Least evidence with which a pair joined through other robots confirms its chained
        pose (a single hypothesis, so no allowance for having searched many), nats.
    max_edge_residual : float
        An accepted match that the joint poses violate by more than this (median anchor
        distance, metres) is dropped and the component recomputed.
    max_pruning_rounds : int
        Most rounds of dropping contradicted matches and solving again.
    """

    min_evidence_chained: float = 8.0
    max_edge_residual: float = 1.5
    max_pruning_rounds: int = 4


@dataclass(frozen=True)
class CacheConfig:
    """When a cached pairwise result is searched again (merging/merge.py, ``MatchCache``).

    Attributes
    ----------
    regrow_nodes : int
        A map must have grown by at least this many nodes since the pair's last full
        search ...
    regrow_share : float
        ... and by this share of its size then, for the pair to be searched again.
    """

    regrow_nodes: int = 4
    regrow_share: float = 0.25


@dataclass(frozen=True)
class FusionConfig:
    """Fusing graphs and grids (merging/fusion.py, merging/grid_overlay.py).

    Attributes
    ----------
    max_output_cells : int
        Largest merged grid, cells; the resolution is coarsened to fit.
    """

    max_output_cells: int = 16_000_000


@dataclass(frozen=True)
class MergeConfig:
    """Parameters of the merge, one group per stage (as kiss-icp composes its config).

    The defaults were chosen on ``topomerge bench merge-synthetic`` (tuning seeds apart
    from the reported ones) and are the ones BENCHMARKS.md reports. Change one value with
    ``dataclasses.replace``, e.g.
    ``replace(config, decision=replace(config.decision, min_anchors=6))``.

    Attributes
    ----------
    candidates : CandidateConfig
    verification : VerificationConfig
    decision : DecisionConfig
    anchoring : AnchoringConfig
    cache : CacheConfig
    fusion : FusionConfig
    """

    candidates: CandidateConfig = field(default_factory=CandidateConfig)
    verification: VerificationConfig = field(default_factory=VerificationConfig)
    decision: DecisionConfig = field(default_factory=DecisionConfig)
    anchoring: AnchoringConfig = field(default_factory=AnchoringConfig)
    cache: CacheConfig = field(default_factory=CacheConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
