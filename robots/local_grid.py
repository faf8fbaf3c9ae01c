"""A growing log-odds occupancy grid fed by a sonar ring (the CRS report's inverse sonar model)."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import expit

from robots.errors import RobotsError
from robots.types import SonarRingSpec
from schemas import OccupancyGrid, Pose2D

__all__ = [
    "SEED003_SONAR",
    "InverseSonarModel",
    "LocalGrid",
    "LocalGridError",
    "logodds",
    "probability_from_logodds",
]


class LocalGridError(RobotsError):
    """Bad input to the local grid (the message says what is wrong)."""


def logodds(p: float) -> float:
    """log(p / (1 - p)) (the CRS report, eq. 5)."""
    return math.log(p / (1.0 - p))


def probability_from_logodds(values: NDArray[np.floating]) -> NDArray[np.float64]:
    """p = 1 - 1 / (1 + exp(l)) (the CRS report, eq. 9), element-wise."""
    return np.asarray(expit(np.asarray(values, dtype=np.float64)), dtype=np.float64)


@dataclass(frozen=True)
class InverseSonarModel:
    """Parameters of the inverse sonar model (the CRS report §III.C).

    For every cell inside the beam's cone at distance r from the transducer and a reading
    z: r < z - band_before is free (``l_free``); z - band_before <= r < z + thickness is
    occupied (``l_occ``, "the expected obstacle thickness t"); farther cells, and cells
    outside the cone, are unchanged (``l0`` = 0). A reading at max_range ("no echo") clears
    the cone up to max_range and marks nothing occupied.

    Attributes
    ----------
    cone_width, min_range, max_range : float or None
        Beam geometry, radians and metres. None takes the value of the ring's
        :class:`~robots.types.SonarRingSpec`; the CRS report §III.B states 50 degrees,
        0.03 m and 4 m for its sonar (:data:`SEED003_SONAR`).
    sigma : float
        Standard deviation of a range reading, metres (the CRS report §III.B: 0.01 m). The
        occupied band starts 2 sigma before the reading.
    thickness : float
        Expected obstacle thickness t beyond the reading, metres (the CRS report names t without a
        value; 0.1 m is our choice, one cell at the default resolution).
    p_occupied, p_free : float
        Inverse-model probabilities p(m_i | z, x) for the occupied band and the free cone;
        their log-odds are ``l_occ`` and ``l_free`` of the CRS report eq. 8 (values are ours:
        the CRS report does not give them).
    clamp : float
        Log-odds are kept within [-clamp, clamp] so that the grid can change its mind.
    no_echo_range : float or None
        How far a reading without echo clears its cone, metres; None = to max_range as in
        the CRS report. A beam reflected away from a wall (specular, the ConForM report §3) also
        gives no
        echo, so clearing the whole cone may erase walls.
    """

    cone_width: float | None = None
    min_range: float | None = None
    max_range: float | None = None
    sigma: float = 0.01
    thickness: float = 0.1
    p_occupied: float = 0.7
    p_free: float = 0.4
    clamp: float = 6.0
    no_echo_range: float | None = None

    def __post_init__(self) -> None:
        if not 0.5 < self.p_occupied < 1.0:
            raise LocalGridError(f"p_occupied must be in (0.5, 1), got {self.p_occupied}")
        if not 0.0 < self.p_free < 0.5:
            raise LocalGridError(f"p_free must be in (0, 0.5), got {self.p_free}")
        if self.sigma < 0 or self.thickness <= 0 or self.clamp <= 0:
            raise LocalGridError("sigma must be >= 0, thickness and clamp > 0")

    @functools.cached_property
    def l_occ(self) -> float:
        """Log-odds added to cells in the occupied band."""
        return logodds(self.p_occupied)

    @functools.cached_property
    def l_free(self) -> float:
        """Log-odds added to cells in the free part of the cone (negative)."""
        return logodds(self.p_free)


SEED003_SONAR = InverseSonarModel(
    cone_width=math.radians(50.0), min_range=0.03, max_range=4.0, sigma=0.01
)
"""The sonar of the CRS report §III.B: 50 degree cone, 0.03-4 m, sigma 0.01 m."""


_SUB = 2
"""Sensor positions are quantised to 1/_SUB of a cell for the precomputed cones."""
_STEP = 0.01
"""Range step of the stencils' lookup tables, metres."""
_SECTORS = 5
"""Slices of a cone that trait verification limits separately."""


@dataclass(frozen=True)
class _Stencil:
    """Cells inside a cone, precomputed per beam direction and sub-cell sensor position.

    Stencil ``k = (bin * _SUB + sub_row) * _SUB + sub_col`` holds, sorted by range, the
    offsets of the cells whose centres lie inside a cone pointing along direction bin
    ``bin`` from a sensor at that sub-cell position. ``table[k, m]`` is the number of its
    cells closer than ``m * _STEP``, so the free and occupied parts of a reading are two
    contiguous slices found without a search.
    """

    di: NDArray[np.int16]  # row offsets, all stencils concatenated
    dj: NDArray[np.int16]
    reach: NDArray[np.float32]  # range of each cell's centre from the sensor, metres
    bearing: NDArray[np.uint8]  # direction from the cell to the sensor, 256 steps per turn
    sector: NDArray[np.uint8]  # which of _SECTORS equal slices of the cone holds the cell
    start: NDArray[np.int64]  # (stencils + 1,) offsets into the flat arrays
    table: NDArray[np.int32]  # (stencils, steps)
    bins: int


@functools.lru_cache(maxsize=8)
def _build_stencil(resolution: float, half_cone: float, radius: float, bins: int) -> _Stencil:
    """Precompute the cone stencils of one grid resolution, cone width and reach."""
    n = math.ceil(radius / resolution) + 2
    jj, ii = np.meshgrid(np.arange(-n, n + 1), np.arange(-n, n + 1))
    steps = math.ceil(radius / _STEP) + 2
    marks = np.arange(steps) * _STEP
    di_parts: list[NDArray[np.int16]] = []
    dj_parts: list[NDArray[np.int16]] = []
    reach_parts: list[NDArray[np.float32]] = []
    bearing_parts: list[NDArray[np.uint8]] = []
    sector_parts: list[NDArray[np.uint8]] = []
    table = np.zeros((bins * _SUB * _SUB, steps), dtype=np.int32)
    counts = np.zeros(bins * _SUB * _SUB, dtype=np.int64)
    cos_half = math.cos(half_cone)
    for b in range(bins):
        beam = 2.0 * math.pi * b / bins
        ux, uy = math.cos(beam), math.sin(beam)
        for si in range(_SUB):
            for sj in range(_SUB):
                # cell centres relative to a sensor at this sub-cell position
                x = (jj + 0.5 - (sj + 0.5) / _SUB) * resolution
                y = (ii + 0.5 - (si + 0.5) / _SUB) * resolution
                r = np.hypot(x, y)
                sel = (r <= radius) & (x * ux + y * uy >= r * cos_half)
                order = np.argsort(r[sel], kind="stable")
                rs = r[sel][order]
                k = (b * _SUB + si) * _SUB + sj
                di_parts.append(ii[sel][order].astype(np.int16))
                dj_parts.append(jj[sel][order].astype(np.int16))
                reach_parts.append(rs.astype(np.float32))
                to_sensor = np.arctan2(-y[sel][order], -x[sel][order])
                bearing_parts.append(
                    (np.floor(np.mod(to_sensor, 2 * math.pi) / (2 * math.pi) * 256) % 256).astype(
                        np.uint8
                    )
                )
                rel = (
                    np.mod(np.arctan2(y[sel][order], x[sel][order]) - beam + math.pi, 2 * math.pi)
                    - math.pi
                )
                sector_parts.append(
                    np.clip(
                        np.floor((rel + half_cone) / (2 * half_cone) * _SECTORS), 0, _SECTORS - 1
                    ).astype(np.uint8)
                )
                table[k] = np.searchsorted(rs, marks, side="left")
                counts[k] = rs.size
    start = np.zeros(counts.size + 1, dtype=np.int64)
    start[1:] = np.cumsum(counts)
    st = _Stencil(
        di=np.concatenate(di_parts),
        dj=np.concatenate(dj_parts),
        reach=np.concatenate(reach_parts),
        bearing=np.concatenate(bearing_parts),
        sector=np.concatenate(sector_parts),
        start=start,
        table=table,
        bins=bins,
    )
    for arr in (st.di, st.dj, st.reach, st.bearing, st.sector, st.start, st.table):
        arr.setflags(write=False)
    return st


class LocalGrid:
    """A log-odds occupancy grid that grows as the robot explores.

    Cells are square, ``resolution`` metres; cell (row i, col j) of the grid covers
    x in [j * resolution, (j + 1) * resolution) and y likewise, in the robot's map frame,
    and the array kept internally covers a rectangle of such cells that grows in chunks.
    Updates follow the CRS report eq. 8 (add the inverse model's log-odds to the cell's), with the
    inverse sonar model of :class:`InverseSonarModel`, vectorised over all beams of a batch
    of frames through precomputed cone stencils.

    Parameters
    ----------
    resolution : float
        Cell edge, metres.
    model : InverseSonarModel, optional
        Inverse model parameters; :data:`SEED003_SONAR` values where the ring gives none.
    pose_buckets : bool
        Ignore redundant readings (Konolige 1997, the ConForM report §4.2): each cell accepts at
        most
        one reading per pose bucket, a bucket being the sector of the direction from the
        cell to the transducer (``bucket_sectors`` sectors) crossed with a bin of the
        distance between them (``bucket_ranges`` bins up to max_range).
    bucket_sectors, bucket_ranges : int
        Pose bucket layout; their product must not exceed 64.
    redundant_distance, redundant_angle, redundant_range : float
        With ``pose_buckets``, a reading is dropped as redundant when its transducer moved
        less than ``redundant_distance`` metres and turned less than ``redundant_angle``
        radians since its last used reading and the range changed by less than
        ``redundant_range`` metres (our values: a fraction of a cell, a degree or two).
    trait_verification : bool
        Trim readings that pass through walls the grid already holds (the ConForM report §4.1.2;
        see :meth:`_verify_traits`).
    trait_logodds, trait_margin : float
        A cell with log-odds above ``trait_logodds`` is a known wall; it contradicts a
        reading that goes more than ``trait_margin`` metres beyond it (our values).
    direction_bins : int
        Number of precomputed beam directions of the cone stencil.
    chunk : int
        Cells added on a side when the grid grows.
    """

    def __init__(
        self,
        resolution: float = 0.1,
        model: InverseSonarModel | None = None,
        *,
        pose_buckets: bool = False,
        bucket_sectors: int = 16,
        bucket_ranges: int = 4,
        direction_bins: int = 360,
        chunk: int = 128,
        redundant_distance: float = 0.1,
        redundant_angle: float = math.radians(3.0),
        redundant_range: float = 0.05,
        trait_verification: bool = False,
        trait_logodds: float = 1.0,
        trait_margin: float = 0.25,
    ) -> None:
        if not (resolution > 0 and math.isfinite(resolution)):
            raise LocalGridError(f"resolution must be a positive number, got {resolution}")
        if bucket_sectors * bucket_ranges > 64 or bucket_sectors < 1 or bucket_ranges < 1:
            raise LocalGridError(
                f"pose buckets: {bucket_sectors} sectors x {bucket_ranges} ranges must be "
                "between 1 and 64"
            )
        self.resolution = float(resolution)
        self.model = model if model is not None else InverseSonarModel()
        self.pose_buckets = pose_buckets
        self.bucket_sectors = bucket_sectors
        self.bucket_ranges = bucket_ranges
        self.direction_bins = direction_bins
        self.chunk = chunk
        self._logodds = np.zeros((0, 0), dtype=np.float32)
        self._seen = np.zeros((0, 0), dtype=bool)
        self._buckets = np.zeros((0, 0), dtype=np.uint64)
        self._i0 = 0  # global row index of array row 0
        self._j0 = 0
        self.redundant_distance = redundant_distance
        self.redundant_angle = redundant_angle
        self.redundant_range = redundant_range
        self.trait_verification = trait_verification
        self.trait_logodds = trait_logodds
        self.trait_margin = trait_margin
        self.trimmed_readings = 0
        """Readings shortened by trait verification."""
        self._last_reading: NDArray[np.float64] | None = None
        self._scratch = np.empty(0, dtype=np.int64)
        self.updates = 0
        """Cell updates applied so far (after pose-bucket filtering)."""
        self.skipped = 0
        """Cell updates skipped by pose buckets."""
        self.redundant_readings = 0
        """Readings dropped as repeats from the same transducer pose."""

    # ------------------------------------------------------------------ geometry
    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the array currently held."""
        return (int(self._logodds.shape[0]), int(self._logodds.shape[1]))

    @property
    def origin(self) -> tuple[float, float]:
        """(x, y) of the corner of array cell (0, 0) in the map frame, metres."""
        return (self._j0 * self.resolution, self._i0 * self.resolution)

    def _ring_params(self, spec: SonarRingSpec) -> tuple[float, float, float]:
        m = self.model
        cone = m.cone_width if m.cone_width is not None else spec.cone_width
        rmin = m.min_range if m.min_range is not None else spec.min_range
        rmax = m.max_range if m.max_range is not None else spec.max_range
        return float(cone), float(rmin), float(rmax)

    def _stencil(self, half_cone: float, radius: float) -> _Stencil:
        """The cached cone stencils for this grid (radius rounded up to 0.1 m)."""
        radius = math.ceil(radius * 10.0) / 10.0
        return _build_stencil(
            self.resolution, round(half_cone, 9), round(radius, 9), self.direction_bins
        )

    def _ensure(self, i_min: int, i_max: int, j_min: int, j_max: int) -> None:
        """Grow the arrays so that global rows i_min..i_max and cols j_min..j_max exist."""
        h, w = self.shape
        if h == 0:
            c = self.chunk
            self._i0, self._j0 = i_min - c // 2, j_min - c // 2
            h_new = (i_max - i_min + 1) + c
            w_new = (j_max - j_min + 1) + c
            self._logodds = np.zeros((h_new, w_new), dtype=np.float32)
            self._seen = np.zeros((h_new, w_new), dtype=bool)
            self._buckets = np.zeros((h_new, w_new), dtype=np.uint64)
            return
        top = max(0, self._i0 - i_min)
        bottom = max(0, i_max - (self._i0 + h - 1))
        left = max(0, self._j0 - j_min)
        right = max(0, j_max - (self._j0 + w - 1))
        if not (top or bottom or left or right):
            return
        c = self.chunk
        top, bottom, left, right = (v + c if v else 0 for v in (top, bottom, left, right))
        pad = ((top, bottom), (left, right))
        self._logodds = np.pad(self._logodds, pad)
        self._seen = np.pad(self._seen, pad)
        self._buckets = np.pad(self._buckets, pad)
        self._i0 -= top
        self._j0 -= left

    # ------------------------------------------------------------------ updates
    def integrate(
        self,
        poses: NDArray[np.float64],
        ranges: NDArray[np.float64],
        spec: SonarRingSpec,
        keep: NDArray[np.bool_] | None = None,
    ) -> int:
        """Add a batch of sonar frames to the grid (the CRS report, eq. 8).

        Parameters
        ----------
        poses : ndarray of shape (m, 3), float
            Robot pose (x, y, theta) of each frame in the map frame, metres and radians.
        ranges : ndarray of shape (m, n), float
            Readings of each frame, metres; NaN = dropout (ignored).
        spec : SonarRingSpec
            The ring (n transducers).
        keep : ndarray of shape (m, n), bool, optional
            Readings to use (e.g. from :func:`robots.specular.specular_keep_mask`).

        Returns
        -------
        int
            Number of cell updates applied.
        """
        poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
        z = np.atleast_2d(np.asarray(ranges, dtype=np.float64))
        if poses.shape[1] != 3 or z.shape[0] != poses.shape[0] or z.shape[1] != spec.count:
            raise LocalGridError(
                f"poses {poses.shape} and ranges {z.shape} do not fit a ring of "
                f"{spec.count} transducers (want (m, 3) and (m, {spec.count}))"
            )
        use = np.isfinite(z)
        if keep is not None:
            if keep.shape != z.shape:
                raise LocalGridError(f"keep has shape {keep.shape}, ranges {z.shape}")
            use &= keep
        cone, rmin, rmax = self._ring_params(spec)
        m = self.model
        before = 2.0 * m.sigma
        stencil = self._stencil(cone / 2.0, rmax + m.thickness)
        res = self.resolution

        # Transducer poses of every reading, shape (m, n).
        c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
        off = np.asarray(spec.offsets, dtype=np.float64)
        all_sx = poses[:, 0:1] + c * off[None, :, 0] - s * off[None, :, 1]
        all_sy = poses[:, 1:2] + s * off[None, :, 0] + c * off[None, :, 1]
        all_beam = poses[:, 2:3] + np.asarray(spec.angles, dtype=np.float64)[None, :]
        if self.pose_buckets:
            use &= self._novel(all_sx, all_sy, all_beam, z, use)
        frame_idx, beam_idx = np.nonzero(use)
        if frame_idx.size == 0:
            return 0
        sx = all_sx[frame_idx, beam_idx]
        sy = all_sy[frame_idx, beam_idx]
        beam = all_beam[frame_idx, beam_idx]
        zz = np.clip(z[frame_idx, beam_idx], rmin, rmax)
        echo = zz < rmax
        if m.no_echo_range is not None:
            zz = np.where(echo, zz, min(m.no_echo_range, rmax))
        limits: NDArray[np.float64] | None = None
        if self.trait_verification and self._logodds.size:
            limits = self._verify_traits(sx, sy, beam, zz, cone / 2.0)

        # Which stencil: direction bin and the sensor's sub-cell position.
        fy, fx = sy / res, sx / res
        ci, cj = np.floor(fy).astype(np.int64), np.floor(fx).astype(np.int64)
        si = np.minimum(((fy - ci) * _SUB).astype(np.int64), _SUB - 1)
        sj = np.minimum(((fx - cj) * _SUB).astype(np.int64), _SUB - 1)
        bins = np.mod(np.rint(beam / (2.0 * math.pi) * stencil.bins), stencil.bins).astype(np.int64)
        k = (bins * _SUB + si) * _SUB + sj
        last = stencil.table.shape[1] - 1
        # The CRS report §III.C: free short of the reading, occupied within the thickness t
        # beyond it (starting 2 sigma early for range noise), unchanged farther on.
        free_to = np.where(echo, zz - before, zz)
        occ_to = np.where(echo, zz + m.thickness, zz)
        n_free = stencil.table[k, np.clip((free_to / _STEP).astype(np.int64), 0, last)]
        n_end = stencil.table[k, np.clip((occ_to / _STEP).astype(np.int64), 0, last)]
        n_end = np.maximum(n_end, n_free)
        total = int(n_end.sum())
        if total == 0:
            return 0
        owner = np.repeat(np.arange(k.size), n_end)
        first = np.cumsum(n_end) - n_end
        pos = np.arange(total) - first[owner]
        idx = stencil.start[k][owner] + pos
        occ = pos >= n_free[owner]
        if limits is not None:
            # trait verification: nothing beyond a known wall in each slice of the cone
            seen = stencil.reach[idx] < limits[owner, stencil.sector[idx]]
            owner, idx, occ = owner[seen], idx[seen], occ[seen]
            if idx.size == 0:
                return 0
        gi = ci[owner] + stencil.di[idx]
        gj = cj[owner] + stencil.dj[idx]
        delta = np.where(occ, np.float32(m.l_occ), np.float32(m.l_free))
        self._ensure(int(gi.min()), int(gi.max()), int(gj.min()), int(gj.max()))
        li = gi - self._i0
        lj = gj - self._j0
        if self.pose_buckets:
            keep_idx = self._bucket_filter(li, lj, stencil.bearing[idx], stencil.reach[idx], rmax)
            li, lj, delta = li[keep_idx], lj[keep_idx], delta[keep_idx]
        self._apply(li, lj, delta)
        return int(li.size)

    def _verify_traits(
        self,
        sx: NDArray[np.float64],
        sy: NDArray[np.float64],
        beam: NDArray[np.float64],
        z: NDArray[np.float64],
        half_cone: float,
    ) -> NDArray[np.float64]:
        """How far each slice of each cone may be updated (trait verification, ConForM §4.1.2).

        Trait verification weighs a reading against the perceived state of the environment.
        Here the perceived state is the grid itself: a ray along the middle of each of
        :data:`_SECTORS` slices of the cone is walked up to the reading, and the first cell
        believed occupied (log-odds above ``trait_logodds``) more than ``trait_margin`` short
        of the reading is a known wall that the sound cannot have passed: that slice was
        reflected away (specular reflection, or a multipath echo that came back late). The
        slice is updated only up to the wall; the other slices as usual.

        Returns
        -------
        ndarray of shape (k, _SECTORS), float
            Range limit of each slice, metres (inf where nothing contradicts the reading).
        """
        res = self.resolution
        step = res
        n_steps = int(np.ceil(float(z.max()) / step)) + 1
        d = (np.arange(n_steps) + 1) * step  # (s,)
        offsets = ((np.arange(_SECTORS) + 0.5) / _SECTORS * 2.0 - 1.0) * half_cone
        ang = beam[:, None] + offsets[None, :]  # (k, S)
        x = sx[:, None, None] + np.cos(ang)[:, :, None] * d[None, None, :]
        y = sy[:, None, None] + np.sin(ang)[:, :, None] * d[None, None, :]
        i = np.floor(y / res).astype(np.int64) - self._i0
        j = np.floor(x / res).astype(np.int64) - self._j0
        h, w = self._logodds.shape
        inside = (i >= 0) & (i < h) & (j >= 0) & (j < w)
        lo = np.where(inside, self._logodds[np.clip(i, 0, h - 1), np.clip(j, 0, w - 1)], 0.0)
        wall = (lo > self.trait_logodds) & (d[None, None, :] < z[:, None, None] - self.trait_margin)
        wall &= d[None, None, :] > 1.5 * res  # never the transducer's own cell
        hit: NDArray[np.bool_] = np.any(wall, axis=2)
        first = np.argmax(wall, axis=2)
        limit: NDArray[np.float64] = np.where(hit, d[first] - 0.5 * res, np.inf)
        self.trimmed_readings += int(np.any(hit, axis=1).sum())
        return limit

    def _novel(
        self,
        sx: NDArray[np.float64],
        sy: NDArray[np.float64],
        beam: NDArray[np.float64],
        z: NDArray[np.float64],
        use: NDArray[np.bool_],
    ) -> NDArray[np.bool_]:
        """Readings that do not repeat the transducer's last used reading from the same pose.

        The ConForM report §3: redundant information arises when the robot stays in one pose and its
        sensors report the same readings again. A reading is redundant when its transducer
        is within ``redundant_distance`` and ``redundant_angle`` of where it was for the
        last reading used and reports the same range within ``redundant_range``. This drops
        whole readings before any cell is touched; the per-cell pose buckets then handle
        readings from poses that differ but fall into the same bucket.
        """
        novel = np.zeros_like(use)
        last = self._last_reading
        if last is None or last.shape[0] != z.shape[1]:
            last = np.full((z.shape[1], 4), np.nan)
        for f in range(z.shape[0]):
            d = np.hypot(sx[f] - last[:, 0], sy[f] - last[:, 1])
            da = np.abs(np.mod(beam[f] - last[:, 2] + math.pi, 2 * math.pi) - math.pi)
            dz = np.abs(z[f] - last[:, 3])
            same = (d < self.redundant_distance) & (da < self.redundant_angle)
            same &= dz < self.redundant_range
            fresh = use[f] & ~same
            novel[f] = fresh
            self.redundant_readings += int((use[f] & same).sum())
            last[fresh] = np.column_stack([sx[f], sy[f], beam[f], z[f]])[fresh]
        self._last_reading = last
        return novel

    def _bucket_filter(
        self,
        li: NDArray[np.int64],
        lj: NDArray[np.int64],
        bearing: NDArray[np.uint8],
        r: NDArray[np.float32],
        rmax: float,
    ) -> NDArray[np.intp]:
        """Indices of the updates whose (cell, pose bucket) is new (the ConForM report §4.2).

        A pose bucket is the sector of the direction from the cell to the transducer and
        the bin of their distance; the first reading of each bucket counts, later ones from
        the same bucket are redundant.
        """
        sector = (bearing.astype(np.int64) * self.bucket_sectors) >> 8
        rbin = np.minimum(
            (r * (self.bucket_ranges / rmax)).astype(np.int64), self.bucket_ranges - 1
        )
        bucket = sector * self.bucket_ranges + rbin
        w = self._logodds.shape[1]
        cell = li * w + lj
        # First update of each (cell, bucket) within this batch: write the update indices
        # in reverse order into a scratch array keyed by (cell, bucket) of the batch's
        # window, so that the earliest index is written last and survives.
        i_lo, j_lo = int(li.min()), int(lj.min())
        ww = int(lj.max()) - j_lo + 1
        local = ((li - i_lo) * ww + (lj - j_lo)) * 64 + bucket
        order = np.arange(local.size)
        need = int(local.max()) + 1
        if self._scratch.size < need:
            self._scratch = np.empty(max(need, 2 * self._scratch.size), dtype=np.int64)
        scratch = self._scratch  # reused: no fresh pages to fault in on every batch
        scratch[local[::-1]] = order[::-1]
        first = order[scratch[local] == order]
        bits = np.left_shift(np.uint64(1), bucket[first].astype(np.uint64))
        flat_buckets = self._buckets.reshape(-1)
        # ... and only if no earlier batch used that bucket of the cell.
        fresh = (flat_buckets[cell[first]] & bits) == 0
        chosen = first[fresh]
        np.bitwise_or.at(flat_buckets, cell[chosen], bits[fresh])
        self.skipped += int(li.size - chosen.size)
        return np.asarray(chosen, dtype=np.intp)

    def _apply(
        self, li: NDArray[np.int64], lj: NDArray[np.int64], delta: NDArray[np.float32]
    ) -> None:
        if li.size == 0:
            return
        i_lo, i_hi = int(li.min()), int(li.max()) + 1
        j_lo, j_hi = int(lj.min()), int(lj.max()) + 1
        w = j_hi - j_lo
        flat = (li - i_lo) * w + (lj - j_lo)
        window = np.bincount(flat, weights=delta, minlength=(i_hi - i_lo) * w)
        window = window.reshape(i_hi - i_lo, w).astype(np.float32)
        touched = np.bincount(flat, minlength=(i_hi - i_lo) * w).reshape(i_hi - i_lo, w) > 0
        view = self._logodds[i_lo:i_hi, j_lo:j_hi]
        view += window
        np.clip(view, -self.model.clamp, self.model.clamp, out=view)
        self._seen[i_lo:i_hi, j_lo:j_hi] |= touched
        self.updates += int(li.size)

    # ------------------------------------------------------------------ read-out
    def logodds_array(self) -> NDArray[np.float32]:
        """The log-odds of the array currently held, shape (rows, cols); 0 where unseen."""
        return self._logodds

    def seen_array(self) -> NDArray[np.bool_]:
        """True where at least one reading updated the cell, shape (rows, cols)."""
        return self._seen

    def probability(self) -> NDArray[np.float64]:
        """Occupancy probability per cell (the CRS report eq. 9), NaN where never observed."""
        p = probability_from_logodds(self._logodds)
        p[~self._seen] = np.nan
        return p

    def _crop(self, margin: int) -> tuple[int, int, int, int]:
        rows = np.nonzero(self._seen.any(axis=1))[0]
        cols = np.nonzero(self._seen.any(axis=0))[0]
        if rows.size == 0:
            return (0, 0, 0, 0)
        h, w = self.shape
        return (
            max(0, int(rows[0]) - margin),
            min(h, int(rows[-1]) + 1 + margin),
            max(0, int(cols[0]) - margin),
            min(w, int(cols[-1]) + 1 + margin),
        )

    def to_occupancy_grid(self, *, margin: int = 1) -> OccupancyGrid | None:
        """Export as nav_msgs-style :class:`schemas.OccupancyGrid` cropped to observed cells.

        Parameters
        ----------
        margin : int
            Unknown cells kept around the observed area.

        Returns
        -------
        OccupancyGrid or None
            -1 for never-observed cells, else round(100 p); None before any update.
        """
        i_lo, i_hi, j_lo, j_hi = self._crop(margin)
        if i_hi <= i_lo:
            return None
        p = probability_from_logodds(self._logodds[i_lo:i_hi, j_lo:j_hi])
        cells = np.rint(p * 100.0).astype(np.int8)
        cells[~self._seen[i_lo:i_hi, j_lo:j_hi]] = -1
        origin = Pose2D(
            x=(self._j0 + j_lo) * self.resolution, y=(self._i0 + i_lo) * self.resolution
        )
        return OccupancyGrid.from_array(cells, self.resolution, origin)

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) in the current array of the cell containing map point (x, y)."""
        return (
            math.floor(y / self.resolution) - self._i0,
            math.floor(x / self.resolution) - self._j0,
        )
