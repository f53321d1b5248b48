"""A GP whose past samples are carried to the present by the *forecast* current.

The paper's model is spatial only and reset every step ("the spatiotemporal correlation is not
modeled"), so it forgets what it learned a step ago and its estimate trails a moving hotspot. This
model keeps the samples of the last `memory` steps and moves each one with the forecast current,
integrated from the time it was taken at its own position, one step at a time as the hotspot
moves (Eq. 10): x ← x + v̂(k, x) for k = t_i, ..., t − 1. A spatially varying current moves each
sample differently.

A transported sample is only as good as the forecast that carried it. With the forecast error
ε_k (std σ per component, the forecast's own error model), a sample a steps old sits off by
δ = Σ_k ε_k, Var δ = σ² S(a) per component, with S(a) = a for errors independent between steps
and S(a) = a + 2 Σ_{j<a} (a − j) ρ^j for the AR(1) errors of ``forecast.error_persistence`` ρ
(coherent along the sample's path for ``field`` and ``bias``; the ``cell`` error of successive
cells is independent, so S(a) = a there). Under the GP prior, the value at the transported point
differs from the sample by E[(f(x + δ) − f(x))²] = 2σ_f² s²/(l² + s²), s² = Var δ, the exact
expectation for the SE kernel and δ ~ N(0, s² I); that is added to the sample's noise variance.
No constant is tuned: a perfect forecast leaves every sample at the sensor's noise.

The posterior at step t is a GP over the plane whose data are the transported samples; MPTS's
look-ahead with this model transports them further (:meth:`TransportModel.ahead`), so the shift
to the present is applied once, by the model, and the look-ahead's shift once more, by the same
transport.

The age noise above treats each sample's displacement error as its own. Samples carried through
the same steps were carried by the same forecast, so their errors are shared (wholly, for
``bias``), and a model that treats them as independent is overconfident about where the hotspot
is. ``displacement=correlated`` replaces the age noise by the expected SE kernel over the errors'
joint law (:mod:`stmcts.models.displacement`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stmcts.components import check
from stmcts.factors import CholeskyFactor
from stmcts.gp import Posterior
from stmcts.kernels import se_kernel, se_kernel_lower, sq_dist
from stmcts.models.displacement import (
    DisplacedPosterior,
    Displacement,
    age_table,
    blur_from_covariance,
    cell_index,
    error_correlation,
    expected_kernel_matrix,
    expected_se,
    pair_blur,
    shared_cells,
)
from stmcts.models.protocol import ModelContext
from stmcts.models.samples import Samples

MAX_MEMORY = 10_000  # steps


def _expm1_minus_x(x: np.ndarray) -> np.ndarray:
    """e^x − 1 − x for x (n,), to a few ulps: by its Taylor series Σ_{k≥2} x^k / k! where |x| < 1
    (where expm1(x) − x would cancel), by expm1(x) − x elsewhere."""
    small = np.abs(x) < 1.0
    xs = np.where(small, x, 0.0)
    p = np.full(xs.shape, 1.0 / math.factorial(20))  # the terms beyond x^20 / 20! are below 1e-18 x²
    for k in range(19, 1, -1):
        p = p * xs + 1.0 / math.factorial(k)
    return np.where(small, xs * xs * p, np.expm1(x) - x)


def position_variance_steps(age: np.ndarray, kind: str, rho: float) -> np.ndarray:
    """S(a): the variance of a sample's transported position, in units of the forecast error's
    variance per component, for ages a (n,) [steps] (module docstring), to a few ulps for every
    ρ in [0, 1).

    S(a) = a + 2ρ (a ε − (1 − ρ^a)) / ε², ε = 1 − ρ. Where a ε < 1 the two terms of the
    numerator nearly cancel (at ρ = 1 − 1e−10 and a = 30 they gave S = 30 for 900), so there it is
    written with λ = ln ρ: a ε − (1 − ρ^a) = φ(a λ) − a φ(λ), φ(x) = e^x − 1 − x, whose terms
    are a² λ²/2 and a λ²/2 to leading order (at most a factor 2 cancels)."""
    a = np.asarray(age, dtype=float)
    if rho == 0.0 or kind == "cell":
        return a
    r = rho
    eps = 1.0 - r  # exact for r >= 0.5 (Sterbenz), which is where it matters
    closed = r * (a * (1 - r) - (1 - r**a)) / (1 - r) ** 2  # accurate where a ε >= 1
    lam = math.log(r)
    series = r * (_expm1_minus_x(a * lam) - a * _expm1_minus_x(np.full(a.shape, lam))) / (eps * eps)
    geo = np.where(a * eps >= 1.0, closed, series)
    return a + 2.0 * geo


@dataclass
class TransportModel:
    """Samples of the last `memory` steps (counted at a step's first decision, before it samples),
    each carried to the present by the forecast current."""

    #: [steps] of samples held at a step's first decision: a sample taken at step t_i is dropped when
    #: step t_i + memory + 1 begins, so memory=1 holds the last step's, as the window's 5 actions do
    memory: int = 30
    #: independent: each sample's displacement error as its own noise (the age noise); correlated:
    #: the expected kernel with the errors shared between samples (stmcts.models.displacement)
    displacement: str = "independent"

    def __post_init__(self) -> None:
        check(isinstance(self.memory, int) and 1 <= self.memory <= MAX_MEMORY, "memory", self.memory,
              f"an integer in [1, {MAX_MEMORY}]")
        check(self.displacement in tuple(Displacement), "displacement", self.displacement,
              "'independent' or 'correlated'")

    def reset(self, ctx: ModelContext) -> None:
        self.ctx = ctx
        gp = ctx.new_gp()
        self.lengthscale, self.signal_var, self.noise_var = gp.lengthscale, gp.signal_var, gp.noise_var
        self.s = Samples(gp.normalize_y)  # positions carried to step self._now
        self._now = 0
        self._post: Posterior | None = None
        self._moves: list[np.ndarray] = []  # the held samples' mean displacement of each step carried, newest last
        self._ids = np.zeros(0, dtype=np.int64)  # each held sample's number, in the order of self.s
        self._next_id = 0
        self._visits: list[tuple[int, np.ndarray, np.ndarray]] = []  # (step, ids, cells) carried, `cell` only
        self._blurs = None  # (step, n, what _blur returned): the held samples' blur, kept within a step
        self._law_of: tuple[int, float, float] | None = None  # (step, std, ρ): the error law, read once a step
        self._used: dict = {}  # step -> (ids, positions, a corrected forecast's error estimate there) carried with

    # ------------------------------------------------------------------------------------------
    def _extra_noise(self, ages: np.ndarray) -> np.ndarray:
        """Each sample's added noise variance (normalised units) for its age (module docstring)."""
        f = self.ctx.forecast
        std, rho = self._law()
        if std == 0.0:
            return np.zeros(ages.shape)
        s2 = std**2 * position_variance_steps(ages, str(getattr(f, "kind", "field")), rho)
        return 2.0 * self.signal_var * s2 / (self.lengthscale**2 + s2)

    def _law(self) -> tuple[float, float]:
        """(std, ρ) of the forecast's error, read once a step: a corrected forecast's
        (stmcts.correction) changes as it learns, and the samples of one step must be added to
        the factor under the law its older samples were factorised with."""
        if self._law_of is None or self._law_of[0] != self._now:
            f = self.ctx.forecast
            self._law_of = (self._now, float(getattr(f, "noise_std", 0.0)), float(getattr(f, "persistence", 0.0)))
        return self._law_of[1], self._law_of[2]

    def _advance(self, t: int) -> None:
        """Carry every sample to step t and drop the ones older than `memory`."""
        s = self.s
        estimate = getattr(self.ctx.forecast, "error_estimate", None)  # a corrected forecast's
        if self._now < t and callable(estimate):
            self._replace(estimate)
        while self._now < t:
            if callable(estimate) and s.n:
                self._used[self._now] = (self._ids.copy(), s.X.copy(), np.asarray(estimate(self._now, s.X), dtype=float))
            self._used.pop(self._now - self.memory - 1, None)
            if s.n and self._correlated and self._cells is not None:
                self._visits.append((self._now, self._ids.copy(), cell_index(*self._cells, s.X)))
                del self._visits[: -self.memory]
            if s.n:
                v = self.ctx.forecast(self._now, s.X)
                s.X = s.X + v
                self._moves.append(v.mean(axis=0))
                del self._moves[: -self.memory]
            else:
                self._moves.append(np.zeros(2))
                del self._moves[: -self.memory]
            self._now += 1
            kept = self._now - s.t <= self.memory
            self._ids = self._ids[kept]
            s.keep(kept)
            s.invalidate()
            self._post = None

    def _replace(self, estimate) -> None:
        """Move the held samples by what a corrected forecast (stmcts.correction) has learnt since
        of the steps they were carried through: a step k that carried a sample from p with the
        estimate b̂_k(p) of its error, now ê_k(p), moved it by ê_k(p) − b̂_k(p) too far."""
        s, moved = self.s, False
        for k, (ids, P, used) in self._used.items():
            now = np.asarray(estimate(k, P), dtype=float)
            delta = now - used
            if s.n and np.any(delta != 0.0):
                pos = np.minimum(np.searchsorted(self._ids, ids), s.n - 1)
                held = self._ids[pos] == ids
                X = s.X.copy()
                X[pos[held]] -= delta[held]
                s.X = X
                j = k - (self._now - len(self._moves))
                if 0 <= j < len(self._moves):
                    uniform = bool(np.all(delta == delta[0]))
                    self._moves[j] = self._moves[j] - (delta[0] if uniform else delta.mean(axis=0))
                moved = True
            self._used[k] = (ids, P, now)
        if moved:
            s.invalidate()
            self._post = None

    def observe(self, X: np.ndarray, y: np.ndarray, t: int) -> None:
        self._advance(t)
        X = np.asarray(X, dtype=float).reshape(-1, 2)
        if X.shape[0] == 0:
            return
        s = self.s
        K_on = K_nn = None
        if s.L is not None:  # new samples are fresh (age 0): grow the factor, O(n² m)
            K_nn = se_kernel(X, X, self.lengthscale, self.signal_var)
            K_nn[np.diag_indices_from(K_nn)] += self.noise_var
            if self._correlated:  # a fresh sample has no error: the old one's own blur only
                K_on = expected_se(sq_dist(s.X, X), self._blur()[0][:, None], self.lengthscale, self.signal_var)
            else:
                K_on = se_kernel(s.X, X, self.lengthscale, self.signal_var)
        s.append(X, y, t, K_on, K_nn)
        self._ids = np.concatenate([self._ids, self._next_id + np.arange(X.shape[0])])
        self._next_id += X.shape[0]
        self._post = None

    @property
    def _correlated(self) -> bool:
        return self.displacement == Displacement.correlated

    def _error_law(self):
        """(σ², r, ρ) of the forecast's error (stmcts.world.forecast), None for a perfect one."""
        f = self.ctx.forecast
        std, rho = self._law()
        if std == 0.0:
            return None
        grid = getattr(f, "grid", None)
        r = error_correlation(str(getattr(f, "kind", "field")), float(getattr(f, "lengthscale", 30.0)),
                              float(getattr(grid, "spacing", 1.0)))
        return std * std, r, rho

    @property
    def _cells(self) -> tuple[float, float, int] | None:
        """(lo, spacing, cells a side) of the forecast's grid when its error is ``cell``."""
        f = self.ctx.forecast
        grid = getattr(f, "grid", None)
        if str(getattr(f, "kind", "")) != "cell" or grid is None:
            return None
        return float(grid.lo), float(grid.spacing), int(grid.shape[0])

    def _blur(self) -> tuple[np.ndarray, np.ndarray | None]:
        """(Σ_i (n,), a function of the squared distances (n, n) giving S (n, n), or None) [m² per
        component] of the held samples:
        their own displacement variance and Var(ε_i − ε_j) (stmcts.models.displacement), at step
        self._now. Kept until the step or the samples change (an action's fresh samples add none)."""
        s = self.s
        law = self._error_law()
        if law is None or s.n == 0:
            return np.zeros(s.n), None
        if self._blurs is not None and self._blurs[:2] == (self._now, s.n):
            return self._blurs[2]
        var, r, rho = law
        if self._cells is not None:
            steps, samples, cells = [], [], []
            for k, ids, c in self._visits:
                pos = np.minimum(np.searchsorted(self._ids, ids), max(s.n - 1, 0))
                held = self._ids[pos] == ids
                samples.append(pos[held])
                cells.append(c[held])
                steps.append(np.full(int(held.sum()), k))
            M = shared_cells(np.concatenate(samples or [np.zeros(0, np.intp)]),
                             np.concatenate(steps or [np.zeros(0, np.intp)]),
                             np.concatenate(cells or [np.zeros(0, np.intp)]), s.n, rho)
            out = var * np.diag(M).copy(), (lambda d2: blur_from_covariance(M, var))
        else:
            ages = (self._now - s.t).astype(np.intp)
            moves = np.array(self._moves[::-1]).reshape(-1, 2)  # row 0: the last step carried
            path = -np.cumsum(moves, axis=0)  # the mean position at each step's start, relative to now
            table = age_table(path, rho, r)
            kind, L = str(getattr(self.ctx.forecast, "kind", "field")), float(getattr(self.ctx.forecast, "lengthscale", 30.0))
            out = var * table[ages, ages], (lambda d2: pair_blur(d2, ages, table, kind, L, var))
        self._blurs = (self._now, s.n, out)
        return out

    def _at_correlated(self) -> Posterior:
        s = self.s
        own, pairs = self._blur()
        if s.L is None:
            d2 = sq_dist(s.X, s.X)
            S = pairs(d2) if pairs is not None else np.zeros((s.n, s.n))
            K = expected_kernel_matrix(d2, S, self.lengthscale, self.signal_var)
            K[np.diag_indices_from(K)] += self.noise_var
            s.factorise(K)
        scale, alpha, lml = s.solve()
        return DisplacedPosterior(s.X, alpha, s.L, own, self.lengthscale, self.signal_var, self.noise_var, scale, lml,
                                  y=s.y)

    def at(self, t: int) -> Posterior:
        self._advance(t)
        s = self.s
        if self._post is None and self._correlated:
            self._post = self._at_correlated()
        if self._post is None:
            if s.L is None:
                K = se_kernel_lower(s.X, self.lengthscale, self.signal_var)  # the triangle the factorisation reads
                K[np.diag_indices_from(K)] += self.noise_var + self._extra_noise(self._now - s.t)
                s.factorise(K)
            scale, alpha, lml = s.solve()
            noise = self.noise_var + self._extra_noise(self._now - s.t)
            self._post = Posterior(s.X, alpha, CholeskyFactor(s.L), self.lengthscale, self.signal_var, self.noise_var,
                                   scale, lml, noise, y=s.y)
        return self._post

    def data_time(self, t: int) -> float | None:
        return float(t) if self.s.n else None

    def ahead(self, t: int, steps: float) -> Posterior:
        """The posterior of step t with every sample carried `steps` further by the forecast (the
        look-ahead of MPTS): the same weights, the kernel centres moved. Fractional steps move by
        the fraction of that step's velocity."""
        post = self.at(t)
        X, k, left = post.X_, t, float(steps)
        moved = post.moved if isinstance(post, DisplacedPosterior) else None
        while left > 1e-9 and X.shape[0]:
            frac = min(1.0, left)
            v = self.ctx.forecast(k, X)
            X = X + (v if frac == 1.0 else frac * v)
            k, left = k + 1, left - frac
        if moved is not None:
            return moved(X)
        return Posterior(X, post.beta_, post.factor(), post.lengthscale, post.signal_var, post.noise_var,
                         post.y_scale_, post.log_marginal_likelihood(), post.data_noise_, y=post.y_obs_)
