"""The simulated world: hotspot ground truth, ocean currents, the current forecast, the sensor.

Everything here is either a pure function of its arguments or a frozen parameter object; the
only randomness enters through explicitly passed ``numpy.random.Generator`` objects or, for the
forecast noise, through a ``SeedSequence`` that makes each time step's noise a function of
(seed, t) alone. That is what lets UCT, Pareto MCTS and MPTS face the same forecast for the
same seed (common random numbers) no matter when or how often they query it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

# Stream indices spawned from SeedSequence(seed): one independent stream per component.
STREAM_FORECAST, STREAM_SENSOR, STREAM_PLANNER = 0, 1, 2
N_STREAMS = 3


def spawn_streams(seed: int) -> list[np.random.SeedSequence]:
    """Independent seed sequences for the forecast, the sensor and the planner."""
    return np.random.SeedSequence(seed).spawn(N_STREAMS)


# --------------------------------------------------------------------------------------------
# Grid
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Grid:
    """A regular square grid over [lo, hi]^2 with the given spacing (both ends included).

    Arrays on the grid have shape (ny, nx) and are indexed [iy, ix].
    """

    lo: float = -75.0
    hi: float = 75.0
    spacing: float = 1.0

    @property
    def axis(self) -> np.ndarray:
        n = int(round((self.hi - self.lo) / self.spacing)) + 1
        return self.lo + self.spacing * np.arange(n)

    @property
    def shape(self) -> tuple[int, int]:
        n = self.axis.size
        return (n, n)

    def points(self) -> np.ndarray:
        """(ny*nx, 2) cell centres [m], row-major (y outer, x inner)."""
        gx, gy = np.meshgrid(self.axis, self.axis)
        return np.column_stack([gx.ravel(), gy.ravel()])

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """(n,) bool: points of xy (n, 2) inside the closed field."""
        xy = np.asarray(xy, dtype=float)
        return np.all((xy >= self.lo) & (xy <= self.hi), axis=-1)


def bilinear(field: np.ndarray, grid: Grid, xy: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a grid field (ny, nx) at points xy (..., 2) [m].

    Points outside the grid take the value of the nearest edge cell.
    """
    return Bilinear(field, grid)(xy)


class Bilinear:
    """Bilinear interpolation of one grid field, tabulated for many small queries (the tree
    search's hotspot reward): each cell's coefficients (f00, f01 − f00, f10 − f00,
    f11 − f10 − f01 + f00) are stored once, so a query is one gather and one contraction.
    Points outside the grid take the value of the nearest edge cell."""

    def __init__(self, field: np.ndarray, grid: Grid):
        f00, f01, f10, f11 = field[:-1, :-1], field[:-1, 1:], field[1:, :-1], field[1:, 1:]
        self.table = np.stack([f00, f01 - f00, f10 - f00, f11 - f10 - f01 + f00], axis=-1).reshape(-1, 4)
        self.lo, self.spacing, self.n = grid.lo, grid.spacing, field.shape[0]
        self._stride = np.array([1, self.n - 1])  # (i, j) -> cell j * (n - 1) + i

    def _terms(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For points xy (m, 2): their cells' coefficients (m, 4) and the monomials
        (1, fu, fv, fu·fv) (m, 4) of their positions in the cell."""
        uv = (xy - self.lo) / self.spacing
        np.maximum(uv, 0.0, out=uv)
        np.minimum(uv, self.n - 1.0, out=uv)
        ij = uv.astype(np.intp)
        np.minimum(ij, self.n - 2, out=ij)
        uv -= ij  # (fu, fv)
        w = np.empty((xy.shape[0], 4))
        w[:, 0] = 1.0
        w[:, 1:3] = uv
        np.multiply(uv[:, 0], uv[:, 1], out=w[:, 3])
        return self.table[ij @ self._stride], w

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        """The interpolated field at points xy (..., 2) [m]."""
        xy = np.asarray(xy, dtype=float)
        c, w = self._terms(xy.reshape(-1, 2))
        return np.einsum("ij,ij->i", c, w).reshape(xy.shape[:-1])

    def mean(self, xy: np.ndarray) -> float:
        """Mean of the interpolated field over the points xy (m, 2) [m], in one contraction."""
        c, w = self._terms(xy)
        return float(np.einsum("ij,ij->", c, w)) / xy.shape[0]


def rmse(estimate: np.ndarray, truth: np.ndarray) -> float:
    """Root mean square error between two fields of equal shape."""
    d = np.asarray(estimate, dtype=float) - np.asarray(truth, dtype=float)
    return float(np.sqrt(np.mean(d * d)))


# --------------------------------------------------------------------------------------------
# Ground truth
# --------------------------------------------------------------------------------------------

#: Σ = σ² I with σ² chosen so that an all-zero estimate of the hotspot at m_0 = (0, -50) has RMSE
#: 2.55e-4 on the 1 m grid over [-75, 75]², the paper's "0.000255" (Sec. V-B).
CALIBRATED_VARIANCE = 53.673


@dataclass(frozen=True)
class Hotspot:
    """f_t(x) = N(x; m_t, σ² I): a normalised 2-D Gaussian density [1/m²]."""

    variance: float = CALIBRATED_VARIANCE

    def __call__(self, xy: np.ndarray, mean: np.ndarray) -> np.ndarray:
        """Density at points xy (..., 2) for hotspot centre `mean` (2,)."""
        d = np.asarray(xy, dtype=float) - np.asarray(mean, dtype=float)
        r2 = np.sum(d * d, axis=-1)
        return np.exp(-0.5 * r2 / self.variance) / (2.0 * np.pi * self.variance)


# --------------------------------------------------------------------------------------------
# Currents
# --------------------------------------------------------------------------------------------


class Current(Protocol):
    """A vector field v(t, x) [m per time step]; xy is (n, 2), the result (n, 2)."""

    def __call__(self, t: int, xy: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class RotatingUniformCurrent:
    """The paper's current (Eq. 9 without noise): the same everywhere, turning once per period.

    v(t) = speed * (cos 2π(t mod P)/P, sin 2π(t mod P)/P).
    """

    speed: float = 5.0
    period: int = 60

    def __call__(self, t: int, xy: np.ndarray) -> np.ndarray:
        a = 2.0 * np.pi * (t % self.period) / self.period
        n = np.asarray(xy).reshape(-1, 2).shape[0]
        return np.broadcast_to(self.speed * np.array([np.cos(a), np.sin(a)]), (n, 2)).copy()


@dataclass(frozen=True)
class VortexCurrent:
    """A steady solid-body vortex about `centre`: v(x) = ω ẑ × (x − c), capped at `max_speed`.

    A spatially varying example; with centre (0, 0) and ω = 2π/60 it carries a hotspot at
    radius 50 m round the same circle as the paper's current, but shears a wide blob.
    """

    centre: tuple[float, float] = (0.0, 0.0)
    omega: float = 2.0 * np.pi / 60.0
    max_speed: float = 10.0

    def __call__(self, t: int, xy: np.ndarray) -> np.ndarray:
        d = np.asarray(xy, dtype=float).reshape(-1, 2) - np.asarray(self.centre)
        v = self.omega * np.column_stack([-d[:, 1], d[:, 0]])
        speed = np.linalg.norm(v, axis=1, keepdims=True)
        return v * np.minimum(1.0, self.max_speed / np.maximum(speed, 1e-300))


def advance(mean: np.ndarray, current: Current, t: int) -> np.ndarray:
    """Hotspot motion, Eq. (10): m_{t+1} = m_t + v(t, m_t)."""
    mean = np.asarray(mean, dtype=float)
    return mean + current(t, mean[None, :])[0]


# --------------------------------------------------------------------------------------------
# Forecast
# --------------------------------------------------------------------------------------------


class ForecastCurrent:
    """v̂(t, x) = v(t, x) + ε (Eq. 9), ε_x, ε_y ~ N(0, noise_std²) i.i.d. per grid cell and time.

    The noise of time t is drawn from its own generator, spawned from `seed_seq` with key t, so
    it depends on (seed, t) only: asking twice, or in another order, gives the same forecast.
    Off-grid points take the noise of their nearest cell.
    """

    def __init__(self, truth: Current, noise_std: float, grid: Grid, seed_seq: np.random.SeedSequence):
        self.truth = truth
        self.noise_std = float(noise_std)
        self.grid = grid
        self._seed_seq = seed_seq
        self._cache: dict[int, np.ndarray] = {}
        self._points = grid.points()

    def noise(self, t: int) -> np.ndarray:
        """(ny, nx, 2) noise field of time t."""
        if t not in self._cache:
            ss = np.random.SeedSequence(self._seed_seq.entropy, spawn_key=(*self._seed_seq.spawn_key, t))
            rng = np.random.Generator(np.random.PCG64(ss))
            self._cache[t] = self.noise_std * rng.standard_normal((*self.grid.shape, 2))
        return self._cache[t]

    def on_grid(self, t: int) -> np.ndarray:
        """(ny, nx, 2) forecast velocity at every grid cell."""
        return self.truth(t, self._points).reshape(*self.grid.shape, 2) + self.noise(t)

    def __call__(self, t: int, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        n = self.grid.shape[0]
        idx = np.clip(np.rint((xy - self.grid.lo) / self.grid.spacing).astype(np.intp), 0, n - 1)
        return self.truth(t, xy) + self.noise(t)[idx[:, 1], idx[:, 0]]


# --------------------------------------------------------------------------------------------
# Sensor
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Sensor:
    """Noisy point samples y = f_t(x) + N(0, noise_std²)."""

    noise_std: float = 1e-5

    def observe(self, truth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Add sensor noise to the true values (n,) from the sensor's own stream."""
        truth = np.asarray(truth, dtype=float)
        return truth + self.noise_std * rng.standard_normal(truth.shape)
