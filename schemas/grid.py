"""Occupancy grids on the wire, with nav_msgs/OccupancyGrid semantics."""

from __future__ import annotations

import base64
import binascii
from typing import Any, Self

import numpy as np
from numpy.typing import NDArray
from pydantic import Field, PrivateAttr, model_validator

from schemas.common import MAX_GRID_CELLS, MAX_GRID_SIDE, Pose2D, WireModel

__all__ = ["MAX_RESOLUTION", "MIN_RESOLUTION", "UNKNOWN", "OccupancyGrid"]

MIN_RESOLUTION = 0.001
"""Finest cell edge, metres (1 mm; robot grids use 0.01..0.2 m)."""
MAX_RESOLUTION = 10.0
"""Coarsest cell edge, metres."""

UNKNOWN = -1
"""The cell value for 'never observed' (nav_msgs/OccupancyGrid)."""


class OccupancyGrid(WireModel):
    """A 2-D occupancy grid, as nav_msgs/OccupancyGrid.

    Cell (0, 0) is the cell whose corner sits at ``origin``; columns run along the
    origin's x axis, rows along its y axis. ``data`` is row-major starting at (0, 0):
    cell (row r, col c) is byte ``r * width + c``. Values are -1 (unknown) or 0..100
    (probability of occupancy in percent).
    """

    resolution: float = Field(
        ge=MIN_RESOLUTION,
        le=MAX_RESOLUTION,
        allow_inf_nan=False,
        description="Cell edge length, metres per cell, 0.001..10.",
    )
    width: int = Field(
        ge=1, le=MAX_GRID_SIDE, description="Number of columns (cells along x), 1..8192."
    )
    height: int = Field(
        ge=1, le=MAX_GRID_SIDE, description="Number of rows (cells along y), 1..8192."
    )
    origin: Pose2D = Field(
        default_factory=Pose2D,
        description="Pose of the corner of cell (0, 0) in the map's frame (metres, radians; "
        "|x|, |y| <= 1e5). At most 16,777,216 cells in all (width x height).",
    )
    data: str = Field(
        description=(
            "Base64 of width*height signed bytes (int8), row-major from cell (0, 0): "
            "-1 unknown, 0..100 occupancy percent."
        ),
    )

    _array: NDArray[np.int8] | None = PrivateAttr(default=None)

    @model_validator(mode="after")
    def _check_data(self) -> Self:
        cells = self.width * self.height
        if cells > MAX_GRID_CELLS:
            raise ValueError(
                f"grid has {cells} cells (width {self.width} x height {self.height}); "
                f"the limit is {MAX_GRID_CELLS}"
            )
        try:
            raw = base64.b64decode(self.data, validate=True)
        except (binascii.Error, ValueError) as exc:
            raise ValueError(f"data is not valid base64: {exc}") from exc
        if len(raw) != cells:
            raise ValueError(
                f"data decodes to {len(raw)} cells but width x height = "
                f"{self.width} x {self.height} = {cells}"
            )
        arr = np.frombuffer(raw, dtype=np.int8).reshape(self.height, self.width)
        bad = (arr < -1) | (arr > 100)
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise ValueError(
                f"cell (row {r}, col {c}) holds {int(arr[r, c])}; values must be -1 or 0..100"
            )
        self._array = arr
        return self

    def __eq__(self, other: object) -> bool:
        # Compare the wire fields only; the decoded-array cache is not part of the value.
        if not isinstance(other, OccupancyGrid):
            return NotImplemented
        return (
            self.resolution == other.resolution
            and self.width == other.width
            and self.height == other.height
            and self.origin == other.origin
            and self.data == other.data
        )

    __hash__ = None  # type: ignore[assignment]  # mutable model, like BaseModel

    def to_array(self) -> NDArray[np.int8]:
        """Decode the cells.

        Returns
        -------
        ndarray of shape (height, width), int8
            Read-only view; -1 unknown, 0..100 occupancy percent. Row r is y, column c is x.
        """
        if self._array is None:  # pragma: no cover - set by the validator
            raw = base64.b64decode(self.data)
            self._array = np.frombuffer(raw, dtype=np.int8).reshape(self.height, self.width)
        return self._array

    @classmethod
    def from_array(
        cls,
        cells: NDArray[Any],
        resolution: float,
        origin: Pose2D | None = None,
    ) -> OccupancyGrid:
        """Encode an array of cells as a grid.

        Parameters
        ----------
        cells : ndarray of shape (H, W), integer
            -1 unknown or 0..100; row r is y, column c is x.
        resolution : float
            Metres per cell.
        origin : Pose2D, optional
            Pose of the corner of cell (0, 0); the frame's origin when omitted.

        Returns
        -------
        OccupancyGrid
        """
        arr = np.ascontiguousarray(cells)
        if arr.ndim != 2:
            raise ValueError(f"cells must be 2-D (rows, cols), got shape {arr.shape}")
        if arr.dtype != np.int8:
            if arr.size and (arr.min() < -1 or arr.max() > 100):
                raise ValueError("cells must be -1 or 0..100")
            arr = arr.astype(np.int8)
        return cls(
            resolution=float(resolution),
            width=int(arr.shape[1]),
            height=int(arr.shape[0]),
            origin=origin if origin is not None else Pose2D(),
            data=base64.b64encode(arr.tobytes()).decode("ascii"),
        )
