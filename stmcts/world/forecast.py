"""The forecast current the planners see, v̂(t, x) = v(t, x) + e_t(x) (Eq. 9), and the models of
its error e_t.

Error models (``forecast.error``), each with std ``noise_std`` per component at every point:

* ``cell``: i.i.d. per grid cell and time step, the paper's literal reading of Eq. (9). The
  median-shift predictor averages it over the hundreds of cells of the hotspot, so it barely
  moves the predicted hotspot (README, "Forecast error").
* ``field``: a smooth Gaussian random field with the squared-exponential correlation
  exp(−|x − x'|² / (2 L²)), L = ``error_lengthscale`` [m]: coherent in space, as real forecast
  errors are.
* ``bias``: one error vector per step for the whole field (the limit L → ∞).

``persistence`` ρ ∈ [0, 1) makes the error an AR(1) process in time, e_0 = ξ_0,
e_t = ρ e_{t−1} + √(1 − ρ²) ξ_t, with ξ_t independent draws of the model above: the marginal
std stays ``noise_std`` and the correlation between steps t and t + k is ρ^k.

The innovation ξ_t is drawn from a generator keyed by t below the forecast's stream, so e_t is a
function of (seed, t) only: every planner of a seed sees the same forecast, however often and in
whatever order it asks.
"""

from __future__ import annotations

import math
from enum import StrEnum

import numpy as np

from stmcts.world.currents import Current
from stmcts.world.grid import Bilinear, Grid
from stmcts.world.streams import keyed_generator


class ForecastError(StrEnum):
    cell = "cell"
    field = "field"
    bias = "bias"


def se_correlation_factor(axis: np.ndarray, lengthscale: float) -> np.ndarray:
    """A (n, n) with A A^T = C, C_ij = exp(−(x_i − x_j)² / (2 L²)) on the grid axis (n,) [m].

    From the eigendecomposition C = U Λ U^T, A = U Λ₊^{1/2} (eigenvalues below 0 by rounding are
    set to 0), which, unlike a Cholesky factor, exists however close to singular C is (L many
    times the spacing).
    """
    d = axis[:, None] - axis[None, :]
    C = np.exp(-0.5 * (d / lengthscale) ** 2)
    lam, U = np.linalg.eigh(C)
    return U * np.sqrt(np.maximum(lam, 0.0))


def sample_se_field(A: np.ndarray, rng: np.random.Generator, std: float) -> np.ndarray:
    """(n, n, 2) draw of a zero-mean Gaussian field on a square grid, std `std` per component
    and correlation C ⊗ C between cells, given the factor A of C (:func:`se_correlation_factor`).

    The SE correlation is separable, exp(−|Δ|²/2L²) = exp(−Δx²/2L²) exp(−Δy²/2L²), so the grid's
    covariance is the Kronecker product C_y ⊗ C_x and A Z A^T with Z i.i.d. standard normal
    (n, n) has exactly that covariance: two (n, n) products a component, instead of a factor of
    the (n², n²) covariance.
    """
    Z = rng.standard_normal((2, *A.shape))
    out = np.empty((A.shape[0], A.shape[0], 2))
    for c in range(2):
        out[..., c] = A @ Z[c] @ A.T
    out *= std
    return out


class ForecastCurrent:
    """v̂(t, x) = v(t, x) + e_t(x) with one of the error models of this module.

    Parameters
    ----------
    truth: the true current v.
    grid: the prediction grid; errors are drawn on it (on cells for ``cell``).
    stream: the forecast's seed sequence; step t's innovation comes from a generator keyed by t.
    noise_std: std of each error component [m per time step].
    error: the error model.
    lengthscale: correlation length L [m] of ``field``.
    persistence: AR(1) coefficient ρ ∈ [0, 1) between steps.
    """

    def __init__(
        self,
        truth: Current,
        grid: Grid,
        stream: np.random.SeedSequence,
        noise_std: float = 0.4472135954999579,
        error: ForecastError | str = ForecastError.cell,
        lengthscale: float = 30.0,
        persistence: float = 0.0,
    ):
        if not 0.0 <= persistence < 1.0:
            raise ValueError(f"forecast.error_persistence must be in [0, 1), got {persistence}")
        self.truth = truth
        self.grid = grid
        self.noise_std = float(noise_std)
        self.kind = ForecastError(error)
        self.lengthscale = float(lengthscale)
        self.persistence = float(persistence)
        self._stream = stream
        self._errors: dict[int, np.ndarray] = {}
        self._on_grid: dict[int, np.ndarray] = {}
        self._interp: dict[int, tuple[Bilinear, Bilinear]] = {}  # the error field's interpolants, recent steps
        self._points = grid.points()
        self._factor = se_correlation_factor(grid.axis, self.lengthscale) if self.kind is ForecastError.field else None

    def innovation(self, t: int) -> np.ndarray:
        """(ny, nx, 2) independent draw ξ_t of the error model for step t."""
        rng = keyed_generator(self._stream, t)
        if self.kind is ForecastError.cell:
            return self.noise_std * rng.standard_normal((*self.grid.shape, 2))
        if self.kind is ForecastError.bias:
            return np.broadcast_to(self.noise_std * rng.standard_normal(2), (*self.grid.shape, 2)).copy()
        return sample_se_field(self._factor, rng, self.noise_std)

    def error(self, t: int) -> np.ndarray:
        """(ny, nx, 2) error e_t of the forecast at step t ≥ 0 (cached; treat as read-only)."""
        if t not in self._errors:
            rho = self.persistence
            if rho == 0.0 or t == 0:
                e = self.innovation(t)
            else:
                e = rho * self._walk_to(t - 1)
                e += math.sqrt(1.0 - rho * rho) * self.innovation(t)
            self._errors[t] = e
        return self._errors[t]

    def _walk_to(self, t: int) -> np.ndarray:
        """e_t, computed forward from the latest cached step below it (no deep recursion)."""
        if t in self._errors:
            return self._errors[t]
        start = max((k for k in self._errors if k < t), default=-1)
        for k in range(start + 1, t + 1):
            self.error(k)
        return self._errors[t]

    def on_grid(self, t: int) -> np.ndarray:
        """(ny, nx, 2) forecast velocity at every grid cell (cached: treat as read-only)."""
        if t not in self._on_grid:
            self._on_grid[t] = self.truth(t, self._points).reshape(*self.grid.shape, 2) + self.error(t)
        return self._on_grid[t]

    def __call__(self, t: int, xy: np.ndarray) -> np.ndarray:
        """(n, 2) forecast velocity at points xy (n, 2) [m]: the truth there plus the error of
        the nearest cell (``cell``) or the bilinearly interpolated error field (otherwise)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        e = self.error(t)
        if self.kind is ForecastError.cell:
            n = self.grid.shape[0]
            idx = np.clip(np.rint((xy - self.grid.lo) / self.grid.spacing).astype(np.intp), 0, n - 1)
            return self.truth(t, xy) + e[idx[:, 1], idx[:, 0]]
        if t not in self._interp:
            if len(self._interp) >= 8:
                del self._interp[min(self._interp)]
            self._interp[t] = (Bilinear(e[..., 0], self.grid), Bilinear(e[..., 1], self.grid))
        ex, ey = self._interp[t]
        err = np.column_stack([ex(xy), ey(xy)])
        return self.truth(t, xy) + err
