"""Land: the part of the field the robot may not enter and the spill does not cross.

Land is a raster on the prediction grid: cell (iy, ix) is land when its centre is. A point is on
land when the cell nearest to it is (points outside the field take the nearest edge cell). A
world without land has none (``None`` wherever a ``Land`` is expected).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from stmcts.world.grid import Grid


@dataclass(frozen=True, eq=False)
class Land:
    """Land cells (ny, nx) bool on `grid`; at least one cell is water."""

    grid: Grid
    cells: np.ndarray

    def __post_init__(self) -> None:
        cells = np.array(self.cells, dtype=bool)
        if cells.shape != self.grid.shape:
            raise ValueError(f"land cells of shape {cells.shape}, not the grid's {self.grid.shape}")
        cells.flags.writeable = False
        object.__setattr__(self, "cells", cells)

    @property
    def water(self) -> np.ndarray:
        """(ny, nx) bool: the water cells."""
        return ~self.cells

    @property
    def any(self) -> bool:
        return bool(self.cells.any())

    def index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(iy, ix) of the cells nearest to points xy (..., 2), clamped to the grid."""
        xy = np.asarray(xy, dtype=float)
        n = self.grid.shape[0]
        ij = np.clip(np.rint((xy - self.grid.lo) / self.grid.spacing), 0, n - 1).astype(np.intp)
        return ij[..., 1], ij[..., 0]

    def hits(self, xy: np.ndarray) -> np.ndarray:
        """(...) bool: points xy (..., 2) [m] on land."""
        iy, ix = self.index(xy)
        return self.cells[iy, ix]

    @cached_property
    def clearance(self) -> np.ndarray:
        """(ny, nx) distance [m] from each cell's centre to the nearest land cell's centre (0 on
        land; inf without land)."""
        if not self.cells.any():
            return np.full(self.grid.shape, np.inf)
        from scipy.ndimage import distance_transform_edt

        return distance_transform_edt(~self.cells) * self.grid.spacing
