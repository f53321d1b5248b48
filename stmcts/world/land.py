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


def scatter(centres: np.ndarray, radius: float, bounds: tuple[float, float], land: Land | None,
            rng: np.random.Generator) -> np.ndarray:
    """(K, 2) starts drawn uniformly, each in the disc of `radius` [m] about its centre (K, 2),
    inside the field `bounds` and, with land, over water (rejection sampling). Raises ValueError
    naming the hotspot if its disc holds no such point on the grid's cells (none to draw)."""
    lo, hi = bounds
    out = np.array(centres, dtype=float).reshape(-1, 2)
    for k, c in enumerate(out):
        if radius == 0.0:
            if land is not None and land.hits(c):
                raise ValueError(f"hotspot {k}'s start ({c[0]:g}, {c[1]:g}) is on land")
            continue
        if land is not None:
            pts = land.grid.points()[land.water.ravel()]
            near = np.hypot(pts[:, 0] - c[0], pts[:, 1] - c[1]) <= radius
            if not near.any():
                raise ValueError(f"the disc of {radius:g} m about hotspot {k}'s start ({c[0]:g}, {c[1]:g}) holds no water")
        for _ in range(100_000):
            p = c + rng.uniform(-radius, radius, 2)
            if (np.hypot(*(p - c)) <= radius and lo <= p[0] <= hi and lo <= p[1] <= hi
                    and (land is None or not land.hits(p))):
                out[k] = p
                break
        else:
            raise ValueError(f"no start over water drawn in the disc of {radius:g} m about hotspot {k}'s start")
    return out


def held_ashore(before: np.ndarray, after: np.ndarray, land: Land) -> np.ndarray:
    """(K, 2) centres moved from `before` to `after`, except that a centre the move would put on
    land stays where it was: the spill stops at the coast."""
    stuck = land.hits(after)
    return np.where(stuck[:, None], before, after)


def land_of(current, grid: Grid) -> Land | None:
    """The land of the world whose true current is `current`: what its ``land(grid)`` returns
    (a file current's: its missing nodes), if it has that method; None (open water) if not, or
    if it has no land cell. A TypeError if the method returns anything but a Land or None."""
    method = getattr(current, "land", None)
    if not callable(method):
        return None
    land = method(grid)
    if land is not None and not isinstance(land, Land):
        cls = type(current)
        raise TypeError(f"{cls.__module__}.{cls.__qualname__}.land() returned a {type(land).__name__}, "
                        "not a stmcts.world.land.Land or None")
    return land if land is not None and land.any else None
