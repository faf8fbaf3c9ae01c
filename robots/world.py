"""Simulation worlds: wall segments, doors, start poses and true landmarks, and their queries.

A world is a set of wall segments a sonar can see (closed doors included), plus where
its free space is. Vector worlds come from JSON (:mod:`robots.world_json`, docs/worlds.md);
bitmap worlds from any floor-plan image (:mod:`robots.world_bitmap`), whose free-space
boundary is traced into segments so both kinds share one ray caster.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from robots.errors import RobotsError
from robots.raycast import SegmentIndex, as_segments
from robots.types import GroundTruthLandmark
from schemas import NODE_KINDS, OccupancyGrid, Pose2D, normalize_angle

__all__ = [
    "Door",
    "World",
]

_FREE_RESOLUTION = 0.05
"""Cell size of the free-space raster behind ``is_free`` and ``random_free_pose``, metres."""
_CLEARANCE_REACH = 1.5
"""Clearance queries look this far for walls, metres (farther reads as this value)."""
_BODY_CLEARANCE = 0.35
"""A robot needs this much room around its centre to pass, metres (0.25 m radius plus
margin): regions joined only by narrower gaps count as separate for pose sampling."""


@dataclass(frozen=True)
class Door:
    """A door: an opening in a wall that is either open (a gap) or closed (a wall).

    Attributes
    ----------
    id : str
        Unique within the world.
    segment : tuple of 4 float
        ``x0, y0, x1, y1`` of the door leaf across the opening, metres.
    open : bool
        An open door is a gap a sonar looks through; a closed door reflects like a wall.
    """

    id: str
    segment: tuple[float, float, float, float]
    open: bool = True

    @property
    def centre(self) -> tuple[float, float]:
        """Middle of the opening, metres."""
        x0, y0, x1, y1 = self.segment
        return (0.5 * (x0 + x1), 0.5 * (y0 + y1))

    @property
    def width(self) -> float:
        """Width of the opening, metres."""
        x0, y0, x1, y1 = self.segment
        return math.hypot(x1 - x0, y1 - y0)


class _FreeSpace:
    """Raster of a world's free space and its clearance, for sampling and membership."""

    def __init__(
        self,
        inside: NDArray[np.bool_],
        drivable: NDArray[np.bool_],
        origin: NDArray[np.float64],
        resolution: float,
    ) -> None:
        self.inside = inside
        self.origin = origin
        self.resolution = resolution
        # distance from each drivable cell's centre to the nearest other cell's centre
        self.distance = ndimage.distance_transform_edt(drivable) * resolution
        # the main area: the largest region a robot of BODY_CLEARANCE radius can drive
        # around in (narrow gaps do not connect regions)
        labels, count = ndimage.label(self.distance >= _BODY_CLEARANCE)
        if count == 0:
            self.main = np.zeros_like(inside)
        else:
            sizes = np.bincount(labels.ravel())
            sizes[0] = 0
            self.main = labels == int(np.argmax(sizes))
        self._candidates: dict[float, NDArray[np.intp]] = {}

    def cells(self, points: NDArray[np.float64]) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
        idx = np.floor((points - self.origin) / self.resolution).astype(np.intp)
        h, w = self.inside.shape
        ok = (idx[:, 0] >= 0) & (idx[:, 1] >= 0) & (idx[:, 0] < w) & (idx[:, 1] < h)
        flat = np.where(ok, idx[:, 1] * w + idx[:, 0], 0)
        return flat, ok

    def candidates(self, clearance: float) -> NDArray[np.intp]:
        key = round(clearance, 3)
        found = self._candidates.get(key)
        if found is None:
            # margin of one and a half cells: the raster distance is between cell centres
            good = self.main & (self.distance >= clearance + 1.5 * self.resolution)
            found = np.flatnonzero(good.ravel())
            self._candidates[key] = found
        return found


class World:
    """A building the simulated robots drive in.

    Parameters
    ----------
    walls : array_like of shape (m, 4)
        Wall segments ``x0, y0, x1, y1``, metres. For a vector world the outer walls must
        close: free space is what the walls enclose.
    doors : sequence of Door
        Open doors are gaps; closed doors act as walls.
    start_poses : mapping of str to (x, y, theta)
        Named start poses, metres and radians.
    landmarks : sequence of GroundTruthLandmark
        True landmarks for scoring (docs/worlds.md gives the conventions).
    name : str
        Short name.
    description : str
        One or two sentences.
    metadata : mapping
        Free-form facts (corridor width, source); JSON numbers and strings.
    grid : OccupancyGrid, optional
        For bitmap worlds: the floor plan. Its free cells (0) are the free space; ``walls``
        are then the traced boundary of that free space.

    Notes
    -----
    Ray casting and clearance use exact segment geometry. Free-space membership
    (:meth:`is_free`) and pose sampling use a 0.05 m raster of the free space.
    """

    def __init__(
        self,
        walls: ArrayLike,
        doors: Sequence[Door] = (),
        start_poses: Mapping[str, ArrayLike] | None = None,
        landmarks: Sequence[GroundTruthLandmark] = (),
        name: str = "world",
        description: str = "",
        metadata: Mapping[str, Any] | None = None,
        grid: OccupancyGrid | None = None,
    ) -> None:
        self.walls = as_segments(walls)
        self.doors = tuple(doors)
        ids = [d.id for d in self.doors]
        if len(set(ids)) != len(ids):
            raise RobotsError(f"door ids must be unique, got {ids}")
        self.start_poses: dict[str, NDArray[np.float64]] = {}
        for key, pose in (start_poses or {}).items():
            arr = np.asarray(pose, dtype=np.float64)
            if arr.shape != (3,) or not np.isfinite(arr).all():
                raise RobotsError(f"start pose {key!r} must be three finite numbers (x, y, theta)")
            arr = arr.copy()
            arr[2] = normalize_angle(float(arr[2]))
            self.start_poses[str(key)] = arr
        self.landmarks = tuple(landmarks)
        lids = [lm.id for lm in self.landmarks]
        if len(set(lids)) != len(lids):
            raise RobotsError("landmark ids must be unique")
        for lm in self.landmarks:
            if lm.kind not in NODE_KINDS:
                raise RobotsError(
                    f"landmark {lm.id!r} has kind {lm.kind!r}; expected one of {NODE_KINDS}"
                )
        self.name = name
        self.description = description
        self.metadata = dict(metadata or {})
        self.grid = grid
        closed = [d.segment for d in self.doors if not d.open]
        self.obstacles = (
            np.vstack([self.walls, as_segments(closed)]) if closed else self.walls.copy()
        )
        if self.obstacles.shape[0] == 0:
            raise RobotsError(f"world {name!r} has no walls")
        self._indexes: dict[tuple[float, float], SegmentIndex] = {}
        self._free: _FreeSpace | None = None

    # ------------------------------------------------------------------ geometry
    @property
    def is_bitmap(self) -> bool:
        """True for a world traced from a floor-plan image."""
        return self.grid is not None

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of everything solid, metres."""
        if self.grid is not None:
            g = self.grid
            return (
                g.origin.x,
                g.origin.y,
                g.origin.x + g.width * g.resolution,
                g.origin.y + g.height * g.resolution,
            )
        pts = self.obstacles.reshape(-1, 2)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))

    def _index(self, reach: float, cell: float) -> SegmentIndex:
        key = (reach, cell)
        index = self._indexes.get(key)
        if index is None:
            index = SegmentIndex(self.obstacles, reach=reach, cell=cell)
            self._indexes[key] = index
        return index

    def raycast(
        self, origins: ArrayLike, angles: ArrayLike, max_range: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Distance from each origin along its angle to the first wall or closed door.

        Parameters
        ----------
        origins : array_like of shape (n, 2)
            Metres, world frame.
        angles : array_like of shape (n,)
            Radians, world frame.
        max_range : float
            Metres; hits beyond it are not reported.

        Returns
        -------
        ranges : ndarray of shape (n,)
            Metres; ``inf`` where nothing is hit within ``max_range``.
        incidence : ndarray of shape (n,)
            Angle between the ray and the surface normal, radians in [0, pi/2] (0 = head
            on); NaN where nothing is hit.
        """
        # one index per whole metre of range; 1 m of slack for the spread of the origins
        reach = float(math.ceil(max_range + 1.0))
        return self._index(reach, 2.0).raycast(origins, angles, max_range)

    def raycast_normals(
        self, origins: ArrayLike, angles: ArrayLike, max_range: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Like :meth:`raycast`, but returns each hit wall's unit normal, shape (n, 2).

        The normal's sign is arbitrary; NaN where nothing is hit. Used to mirror
        specular reflections.
        """
        reach = float(math.ceil(max_range + 1.0))
        return self._index(reach, 2.0).raycast_normals(origins, angles, max_range)

    def cast(
        self,
        origins: NDArray[np.float64],
        directions: NDArray[np.float64],
        max_range: float,
        centre: tuple[float, float],
        normals: bool = False,
        spread: float = 1.0,
    ) -> tuple[NDArray[np.float64], ...]:
        """Unchecked fast path of :meth:`raycast` for a sensor ring (used by the sonar).

        Parameters
        ----------
        origins : ndarray of shape (n, 2), float64
            Every origin within ``spread`` of ``centre``.
        directions : ndarray of shape (n, 2), float64
            Unit vectors.
        max_range : float
            Metres.
        centre : (x, y)
            The robot's position, metres.
        normals : bool
            Also return each hit wall's unit normal, shape (n, 2) (either sign).
        spread : float
            How far origins may be from ``centre``, metres.

        Returns
        -------
        tuple of ndarray
            ``ranges`` (inf where no hit), ``cos_incidence`` (cosine of the angle between
            ray and wall normal, meaningless where no hit) and with ``normals`` the (n, 2)
            unit normals of the walls hit (either sign, NaN where none).
        """
        reach = float(math.ceil(max_range + spread))
        return self._index(reach, 2.0).cast(origins, directions, max_range, centre, normals)

    def cast_rays(
        self,
        rays: NDArray[np.float64],
        max_range: float,
        centre: tuple[float, float],
        normals: bool = False,
        spread: float = 1.0,
    ) -> tuple[NDArray[np.float64], ...]:
        """:meth:`cast` with the n origins stacked over the n directions, shape (2n, 2)."""
        reach = float(math.ceil(max_range + spread))
        return self._index(reach, 2.0).cast_rays(rays, max_range, centre, normals)

    def clearance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Distance from each point to the nearest wall or closed door.

        Parameters
        ----------
        points : array_like of shape (n, 2)
            Metres.

        Returns
        -------
        ndarray of shape (n,)
            Metres, capped at 1.5 m (anything farther reads 1.5).
        """
        return self._index(_CLEARANCE_REACH, 1.0).clearance(points, limit=_CLEARANCE_REACH)

    # ---------------------------------------------------------------- free space
    def _free_space(self) -> _FreeSpace:
        if self._free is None:
            if self.grid is not None:
                inside, origin, res = _grid_free(self.grid)
                drivable = inside
            else:
                res = _FREE_RESOLUTION
                inside, drivable, origin = _building_space(
                    self.walls, self._closed_doors(), self._seeds(), res
                )
            self._free = _FreeSpace(inside, drivable, origin, res)
        return self._free

    def _closed_doors(self) -> NDArray[np.float64]:
        return as_segments([d.segment for d in self.doors if not d.open])

    def _seeds(self) -> NDArray[np.float64]:
        if not self.start_poses:
            return np.zeros((0, 2))
        return np.array([pose[:2] for pose in self.start_poses.values()])

    def is_free(self, points: ArrayLike, clearance: float = 0.0) -> NDArray[np.bool_]:
        """Whether each point is in the building's free space, at least ``clearance`` from walls.

        Parameters
        ----------
        points : array_like of shape (n, 2)
            Metres.
        clearance : float
            Required distance to the nearest wall, metres (at most 1.5).

        Returns
        -------
        ndarray of shape (n,), bool
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        free = self._free_space()
        flat, ok = free.cells(pts)
        inside = ok & free.inside.ravel()[flat]
        if not inside.any():
            return inside
        dist = self.clearance(pts)
        result: NDArray[np.bool_] = inside & (dist > max(clearance, 1e-9))
        return result

    def random_free_pose(
        self,
        rng: np.random.Generator | int | None = None,
        clearance: float = 0.6,
        near: ArrayLike | None = None,
        radius: float = 3.0,
    ) -> NDArray[np.float64]:
        """Draw a pose well inside the main free area.

        Positions are drawn uniformly from the largest free area a robot can drive
        around in (points 0.35 m or more from walls, connected; so a robot is never shut
        in a closed room or behind a gap it cannot pass), among points at least
        ``clearance`` from every wall; headings uniformly. Deterministic for a seeded
        ``rng``.

        Parameters
        ----------
        rng : Generator, int or None
            Random source.
        clearance : float
            Minimum distance to any wall, metres (at most 1.4).
        near : array_like of shape (2,), optional
            Only positions within ``radius`` of this point.
        radius : float
            Metres, with ``near``.

        Returns
        -------
        ndarray of shape (3,)
            ``x, y, theta`` (metres, radians).

        Raises
        ------
        RobotsError
            When no position satisfies the constraints.
        """
        if not 0.0 <= clearance <= _CLEARANCE_REACH - 0.1:
            raise RobotsError(
                f"clearance must be in [0, {_CLEARANCE_REACH - 0.1}] metres, got {clearance}"
            )
        gen = np.random.default_rng(rng)
        free = self._free_space()
        cand = free.candidates(clearance)
        w = free.inside.shape[1]
        if near is not None:
            centre = np.asarray(near, dtype=np.float64).reshape(2)
            cx = free.origin[0] + (cand % w + 0.5) * free.resolution
            cy = free.origin[1] + (cand // w + 0.5) * free.resolution
            cand = cand[np.hypot(cx - centre[0], cy - centre[1]) <= radius]
        if cand.size == 0:
            where = "" if near is None else f" within {radius} m of {tuple(near)}"  # type: ignore[arg-type]
            raise RobotsError(
                f"world {self.name!r} has no free position{where} with {clearance} m clearance"
            )
        for _ in range(64):
            cell = int(cand[gen.integers(cand.size)])
            xy = free.origin + (np.array([cell % w, cell // w]) + gen.random(2)) * free.resolution
            if self.is_free(xy[None, :], clearance)[0]:
                theta = normalize_angle(float(gen.uniform(-math.pi, math.pi)))
                return np.array([xy[0], xy[1], theta])
        raise RobotsError(  # pragma: no cover - candidates are already clear of walls
            f"could not place a pose in world {self.name!r} with {clearance} m clearance"
        )

    def free_pose_near(
        self,
        point: ArrayLike,
        rng: np.random.Generator | int | None = None,
        radius: float = 2.0,
        clearance: float = 0.6,
    ) -> NDArray[np.float64]:
        """A free pose within ``radius`` of ``point``; see :meth:`random_free_pose`."""
        return self.random_free_pose(rng, clearance=clearance, near=point, radius=radius)

    def start_pose(self, name: str) -> NDArray[np.float64]:
        """The named start pose ``(x, y, theta)``; a RobotsError naming the choices if unknown."""
        try:
            return self.start_poses[name].copy()
        except KeyError:
            known = ", ".join(sorted(self.start_poses)) or "none"
            raise RobotsError(
                f"world {self.name!r} has no start pose {name!r}; it has: {known}"
            ) from None

    def true_occupancy(self, resolution: float = 0.05) -> OccupancyGrid:
        """The true map, for scoring grids.

        Cells a wall or closed door passes through are occupied (100); the building's
        free space is free (0): everything reachable from a start pose if all doors were
        open, so closed rooms count (without start poses: everything the walls enclose).
        Everything else (outside, solid blocks between walls) is unknown (-1). Bitmap
        worlds resample their floor plan (a cell holding any wall pixel is occupied, else
        free if it holds any free pixel).

        Parameters
        ----------
        resolution : float
            Metres per cell.

        Returns
        -------
        OccupancyGrid
            Origin at the lower-left corner of the bounds minus one cell of margin.
        """
        if not (resolution > 0 and math.isfinite(resolution)):
            raise RobotsError(f"resolution must be > 0 metres per cell, got {resolution}")
        if self.grid is not None:
            return _resample_grid(self.grid, resolution)
        inside, _, origin = _building_space(
            self.walls, self._closed_doors(), self._seeds(), resolution
        )
        walls = _rasterise(self.obstacles, origin, resolution, inside.shape)
        cells = np.full(inside.shape, -1, dtype=np.int8)
        cells[inside] = 0
        cells[walls] = 100
        return OccupancyGrid.from_array(
            cells, resolution, Pose2D(x=float(origin[0]), y=float(origin[1]))
        )

    def __repr__(self) -> str:
        kind = "bitmap" if self.is_bitmap else "vector"
        return (
            f"World({self.name!r}, {kind}, {self.obstacles.shape[0]} segments, "
            f"{len(self.doors)} doors, {len(self.landmarks)} landmarks, "
            f"starts {sorted(self.start_poses)})"
        )


# ---------------------------------------------------------------------- rasters
def _rasterise(
    segments: NDArray[np.float64],
    origin: NDArray[np.float64],
    resolution: float,
    shape: tuple[int, ...],
) -> NDArray[np.bool_]:
    """Cells (rows y, columns x) that segments pass through, sampled at res/4."""
    mask = np.zeros(shape, dtype=bool)
    if segments.shape[0] == 0:
        return mask
    length = np.hypot(segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1])
    counts = np.maximum(np.ceil(length / (resolution / 4.0)).astype(np.intp), 1) + 1
    seg_of = np.repeat(np.arange(segments.shape[0]), counts)
    starts = np.cumsum(counts) - counts
    frac = (np.arange(seg_of.size) - starts[seg_of]) / (counts[seg_of] - 1)
    s = segments[seg_of]
    x = s[:, 0] + frac * (s[:, 2] - s[:, 0])
    y = s[:, 1] + frac * (s[:, 3] - s[:, 1])
    col = np.floor((x - origin[0]) / resolution).astype(np.intp)
    row = np.floor((y - origin[1]) / resolution).astype(np.intp)
    ok = (row >= 0) & (col >= 0) & (row < shape[0]) & (col < shape[1])
    mask[row[ok], col[ok]] = True
    return mask


def _raster_frame(
    segments: NDArray[np.float64], resolution: float
) -> tuple[NDArray[np.float64], tuple[int, int]]:
    pts = segments.reshape(-1, 2)
    origin = pts.min(axis=0) - resolution
    span = pts.max(axis=0) + resolution - origin
    shape = (int(np.ceil(span[1] / resolution)) + 1, int(np.ceil(span[0] / resolution)) + 1)
    if shape[0] * shape[1] > 64_000_000:
        raise RobotsError(
            f"the world spans {span[0]:.0f} x {span[1]:.0f} m: too large at {resolution} m/cell"
        )
    return origin, shape


def _building_space(
    walls: NDArray[np.float64],
    closed_doors: NDArray[np.float64],
    seeds: NDArray[np.float64],
    resolution: float,
) -> tuple[NDArray[np.bool_], NDArray[np.bool_], NDArray[np.float64]]:
    """The building's free space and the part of it a robot can drive in, on a raster.

    Free space is everything a robot could reach from a seed (start pose) if every door
    were open, so closed rooms count and solid blocks between walls do not; without
    seeds it is everything the walls enclose (not 4-connected to the outside). The
    drivable part is the same with closed doors shut.

    Returns
    -------
    free, drivable : ndarray of shape (H, W), bool
    origin : ndarray of shape (2,)
        Corner of cell (0, 0), metres.
    """
    everything = np.vstack([walls, closed_doors]) if closed_doors.size else walls
    origin, shape = _raster_frame(everything, resolution)
    wall_cells = _rasterise(walls, origin, resolution, shape)
    door_cells = _rasterise(closed_doors, origin, resolution, shape)
    # 4-connected labels: a one-cell wall line is watertight
    labels, _ = ndimage.label(~wall_cells)
    seed_cells = np.floor((seeds - origin) / resolution).astype(np.intp)
    seed_labels = {
        int(labels[r, c])
        for c, r in seed_cells
        if 0 <= r < shape[0] and 0 <= c < shape[1] and labels[r, c] > 0
    }
    if seed_labels:
        free = np.isin(labels, sorted(seed_labels))
    else:
        free = (~wall_cells) & (labels != labels[0, 0])
    drivable = free & ~door_cells
    return free, drivable, origin


def _grid_free(grid: OccupancyGrid) -> tuple[NDArray[np.bool_], NDArray[np.float64], float]:
    cells = grid.to_array()
    return cells == 0, np.array([grid.origin.x, grid.origin.y]), grid.resolution


def _resample_grid(grid: OccupancyGrid, resolution: float) -> OccupancyGrid:
    if math.isclose(resolution, grid.resolution, rel_tol=1e-9):
        return grid
    cells = grid.to_array()
    width = math.ceil(grid.width * grid.resolution / resolution)
    height = math.ceil(grid.height * grid.resolution / resolution)
    if resolution > grid.resolution:
        # coarser: a cell holding any wall pixel is occupied, else free if any pixel is free
        cols = np.minimum(
            ((np.arange(grid.width) + 0.5) * grid.resolution / resolution).astype(np.intp),
            width - 1,
        )
        rows = np.minimum(
            ((np.arange(grid.height) + 0.5) * grid.resolution / resolution).astype(np.intp),
            height - 1,
        )
        flat = (rows[:, None] * width + cols[None, :]).ravel()
        occ = np.bincount(flat[(cells == 100).ravel()], minlength=width * height)
        fre = np.bincount(flat[(cells == 0).ravel()], minlength=width * height)
        flat_out = np.full(width * height, -1, dtype=np.int8)
        flat_out[fre > 0] = 0
        flat_out[occ > 0] = 100
        out = flat_out.reshape(height, width)
    else:
        cols = np.minimum(
            ((np.arange(width) + 0.5) * resolution / grid.resolution).astype(np.intp),
            grid.width - 1,
        )
        rows = np.minimum(
            ((np.arange(height) + 0.5) * resolution / grid.resolution).astype(np.intp),
            grid.height - 1,
        )
        out = cells[rows[:, None], cols[None, :]]
    return OccupancyGrid.from_array(out, resolution, grid.origin)
