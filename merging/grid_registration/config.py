"""Every constant of the grid registration path, named and documented in one frozen config."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["GridRegistrationConfig"]


@dataclass(frozen=True)
class GridRegistrationConfig:
    """Settings of :func:`merging.grid_registration.match_grids`.

    Attributes
    ----------
    coarse_resolution : float
        Cell size of the level on which every rotation and translation is scored, metres.
    fine_resolution : float
        Cell size of the level on which the pose is refined, metres (grids finer than this
        are pooled to it; coarser ones are used as they are).
    occupied_above, free_below : int
        Occupancy percentages above which a cell is a wall and below which it is free.
    min_wall_cells : int
        8-connected blobs of fewer wall cells than this (at the grid's own resolution) are
        speckle and dropped.
    wall_tolerance : float
        A wall cell of one map *agrees* when the other map has a wall within this distance,
        metres (a few decimetres: bends, wall thickness, the coarse level's cells).
    rotation_step : float
        Bin width of the Hough spectrum, radians.
    rotation_peaks : int
        Peaks of the spectra's circular cross-correlation kept; each gives two rotation
        hypotheses, theta and theta + pi (Carpin 2008's spectrum has period pi).
    rotation_neighbours : int
        Extra hypotheses either side of each peak, one ``rotation_step`` apart.
    compass_tolerance : float
        Compass maps keep only rotations within this of zero, radians.
    peaks_per_rotation : int
        Local maxima of each rotation's translation score kept as candidates.
    tail_peaks_per_rotation : int
        Local maxima of each rotation's translation score whose wall tests are counted
        for the pair's tail of chance peaks (:class:`~merging.grid_registration.evidence.
        PeakTail`); the first ``peaks_per_rotation`` of them are the search's candidates.
    tail_count : int
        Best distinct peaks (the best transform excluded) the tail is fitted on.
    tail_min_count : int
        Fewer distinct peaks than this and the pair has no tail: its significance is
        ``-inf``, so it cannot take the lower evidence bar and needs the full
        ``min_evidence``.
    candidates_refined : int
        Best candidates (over all rotations) refined on the fine level.
    distinct_translation : float
        Two transforms whose overlap centres land farther apart than this are distinct
        peaks (a few corridor widths), metres.
    distinct_rotation : float
        Two transforms turning by more than this are distinct peaks, radians.
    refine_iterations : int
        Gauss-Newton steps per refinement stage.
    refine_truncation : (float, float)
        Distances beyond which a wall point is left out of the Gauss-Newton fit, metres,
        one per stage (coarse level, then fine level).
    refine_points : int
        Most wall points of B used by the refinement.
    max_wall_points : int
        Most wall points per map used for the Hough spectrum and evidence.
    patch_length : float
        Length of wall treated as one independent test, metres: wall cells closer than
        this are correlated (one wall seen once). ``n = cells * resolution / patch_length``.
    correlation_length : float
        Distance over which neighbouring translations' scores are correlated, metres; the
        number of independent transforms searched is the area of translations with
        overlap over its square, times the rotation hypotheses.
    p_agree_true, p_free_true : float
        Under H1 (the transform is right): chance that a wall patch of one map landing in
        the other's known area meets a wall there, and that it lands in free space
        (missed walls, clutter that moved, bends). Measured on true pairs (benchmark
        ``merge-grids``, seed 11, see docs/merging.md).
    min_chance_agree : float
        Floor on the H0 agreement rate. The search picks transforms that lay walls along
        walls, so chance agreement is never as low as a sparse map's wall density says
        (a sonar map with 5 % walls would make every agreeing patch worth 3 nats):
        the per-patch reward is at most ``log(p_agree_true / min_chance_agree)``.
    min_background_transforms : int
        Fewer transforms with overlap than this and the background is not trusted.
    min_patches : int
        Fewer wall patches tested under the best transform is NO_OVERLAP.
    min_evidence : float
        Evidence (nats, against chance, after the look-elsewhere discount) a merge needs.
    min_significance, min_evidence_significant : float
        A transform that stands out of the pair's own chance peaks by ``min_significance``
        (nats, :func:`~merging.grid_registration.evidence.significance`; for unrelated
        maps ``P(S > s) <= exp(-s)``) needs only ``min_evidence_significant`` nats of
        evidence instead of ``min_evidence``; when its walls meet the other map's free
        space and its lead over the rival is as unlikely by chance (uniqueness, nats,
        :func:`~merging.grid_registration.evidence.uniqueness`, at least
        ``min_significance``), no ``contested_margin``. Chosen on tuning seeds 11-14
        (``scripts/grid_evidence_calibration.py``, docs/merging.md "Calibration").
    min_margin : float
        Evidence by which the best must beat the best distinct rival, nats.
    max_free_share : float
        Share of tested wall patches landing in the other map's free space above which
        the transform is CONTRADICTED: about the 99th percentile of true pairs at the
        right pose (tuning seeds 11-12: 95th 16 %, 99th 19 %; clutter one robot saw,
        doors, people, laser rays through glass).
    clean_free_share : float
        Share below which walls in free space need no special care; above it the match
        is *contested* and must beat its best distinct rival by ``contested_margin``
        (unless both it and that lead stand out of its chance peaks by
        ``min_significance`` and its evidence is at least ``min_evidence_significant``).
    contested_margin : float
        Lead over the best distinct rival, nats, that a contested match needs: the
        largest lead of a disjoint tuning pair in the contested band (19.8 nats, a split
        half of a periodic lab) plus ``min_margin``.
    max_cells : int
        Cropped grids with more known cells than this at the fine level are refined on a
        coarser level (keeps memory bounded).
    h1_concentration : float or None
        None (the default): H1's outcome rates are fixed, a multinomial. A number kappa:
        they vary from true pair to true pair as a Dirichlet of that concentration (the
        Dirichlet-multinomial of ``evidence._dirichlet_multinomial_llr``), the second
        evidence model compared in docs/merging.md ("A second evidence model"): it
        tolerates real maps' contradictions but lets mirrored and split halves in, so it
        is off.
    """

    coarse_resolution: float = 0.2
    fine_resolution: float = 0.05
    occupied_above: int = 65
    free_below: int = 35
    min_wall_cells: int = 4
    wall_tolerance: float = 0.2
    rotation_step: float = math.radians(1.5)
    rotation_peaks: int = 2
    rotation_neighbours: int = 2
    compass_tolerance: float = math.radians(8.0)
    peaks_per_rotation: int = 3
    tail_peaks_per_rotation: int = 10
    tail_count: int = 20
    tail_min_count: int = 10
    candidates_refined: int = 6
    distinct_translation: float = 2.0
    distinct_rotation: float = math.radians(10.0)
    refine_iterations: int = 8
    refine_truncation: tuple[float, float] = (0.6, 0.2)
    refine_points: int = 3000
    max_wall_points: int = 20_000
    patch_length: float = 0.5
    correlation_length: float = 1.0
    p_agree_true: float = 0.95
    p_free_true: float = 0.03
    min_chance_agree: float = 0.25
    min_background_transforms: int = 50
    min_patches: int = 20
    min_evidence: float = 20.0
    min_significance: float = 6.0
    min_evidence_significant: float = 10.0
    min_margin: float = 6.0
    max_free_share: float = 0.2
    clean_free_share: float = 0.08
    contested_margin: float = 26.0
    max_cells: int = 4_000_000
    h1_concentration: float | None = None
