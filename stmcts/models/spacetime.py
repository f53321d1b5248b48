"""A GP over space and time: the separable kernel of STAMP (IROS 2023), squared-exponential in both,

    k((x, t), (x', t')) = σ_f² exp(−|x − x'|² / 2l²) · exp(−(t − t')² / 2l_t²),

with its own time length scale l_t [steps]. A sample is dropped once its correlation with the
present, exp(−a²/2l_t²) for a sample a steps old, falls below `min_correlation` (STAMP's 1%).

The default l_t = 2 steps is the time the paper's current (5 m/step) takes to carry the field
by one spatial length scale (l = 10 m): at a fixed point, a field advected at speed u
decorrelates over l/u. A longer l_t treats the hotspot as standing still and keeps a trail of
where it was: with l_t = 10 steps, MPTS's mean RMSE on seed 0 was 4.8e-4, worse than an
all-zero estimate's 2.55e-4. With l_t = 2 and 1%, samples are kept for 6 steps.

It does not move the samples; it lets old ones count less. Its posterior at step t is a GP over
the plane whose data are the samples, each weighted by its temporal correlation with t:
mean(x) = Σ_i k_s(x, x_i) w_i α_i and cov = k_s − (F k_s(X, x))^T (F k_s(X, x')), w_i =
exp(−(t − t_i)²/2l_t²), F = L^{-1} diag(w), L the factor of the space-time kernel matrix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stmcts.components import check, finite, positive
from stmcts.factors import CholeskyFactor
from stmcts.gp import Posterior
from stmcts.kernels import lower_blocks, se_kernel
from stmcts.models.protocol import ModelContext
from stmcts.models.samples import Samples


@dataclass
class SpaceTimeModel:
    time_lengthscale: float = 2.0  # l_t [steps]: l / |v| = 10 m / 5 m per step (module docstring)
    min_correlation: float = 0.01  # drop a sample once its temporal correlation falls below this

    def __post_init__(self) -> None:
        positive("time_lengthscale", self.time_lengthscale)
        check(self.time_lengthscale <= 1e4, "time_lengthscale", self.time_lengthscale, "at most 1e4 steps")
        c = self.min_correlation
        check(finite(c) and 0 < c < 1, "min_correlation", c, "a number in (0, 1)")

    @property
    def memory(self) -> int:
        """The oldest age [steps] a sample is kept at: exp(−a²/2l_t²) ≥ min_correlation, and at
        least 1, so that a step's first decision holds the last step's samples (as the window's 5
        actions do)."""
        return max(1, int(math.floor(self.time_lengthscale * math.sqrt(-2.0 * math.log(self.min_correlation)) + 1e-9)))

    def reset(self, ctx: ModelContext) -> None:
        self.ctx = ctx
        gp = ctx.new_gp()
        self.lengthscale, self.signal_var, self.noise_var = gp.lengthscale, gp.signal_var, gp.noise_var
        self.s = Samples(gp.normalize_y)
        self._now = 0
        self._post: Posterior | None = None

    def kernel(self, XA: np.ndarray, tA: np.ndarray, XB: np.ndarray, tB: np.ndarray) -> np.ndarray:
        """The space-time kernel between samples A and B (positions (·, 2) [m], steps (·,))."""
        K = se_kernel(XA, XB, self.lengthscale, self.signal_var)
        dt = tA[:, None].astype(float) - tB[None, :].astype(float)
        K *= np.exp(-0.5 * (dt / self.time_lengthscale) ** 2)
        return K

    def _kernel_lower(self, X: np.ndarray, t: np.ndarray, block: int = 128) -> np.ndarray:
        """The samples' kernel matrix in its lower triangle, zeros above (what the factorisation
        reads; :func:`stmcts.gp.lower_blocks`): the same bits as :meth:`kernel` there."""
        return lower_blocks(X.shape[0], lambda r0, r1: self.kernel(X[r0:r1], t[r0:r1], X[:r1], t[:r1]), block)

    def _advance(self, t: int) -> None:
        if t > self._now:
            self._now = t
            self.s.keep(self._now - self.s.t <= self.memory)
            self._post = None

    def observe(self, X: np.ndarray, y: np.ndarray, t: int) -> None:
        self._advance(t)
        X = np.asarray(X, dtype=float).reshape(-1, 2)
        if X.shape[0] == 0:
            return
        s = self.s
        tn = np.full(X.shape[0], t, dtype=np.int64)
        K_on = K_nn = None
        if s.L is not None:
            K_nn = self.kernel(X, tn, X, tn)
            K_nn[np.diag_indices_from(K_nn)] += self.noise_var
            K_on = self.kernel(s.X, s.t, X, tn)
        s.append(X, y, t, K_on, K_nn)
        self._post = None

    def weights(self, t: int) -> np.ndarray:
        """(n,) temporal correlation of each sample with step t."""
        return np.exp(-0.5 * ((t - self.s.t) / self.time_lengthscale) ** 2)

    def at(self, t: int) -> Posterior:
        self._advance(t)
        s = self.s
        if self._post is None:
            if s.L is None:
                K = self._kernel_lower(s.X, s.t)
                K[np.diag_indices_from(K)] += self.noise_var
                s.factorise(K)
            scale, alpha, lml = s.solve()
            w = self.weights(t)
            self._post = Posterior(s.X, alpha * w, CholeskyFactor(s.L, w), self.lengthscale, self.signal_var,
                                   self.noise_var, scale, lml, y=s.y)
        return self._post

    def data_time(self, t: int) -> float | None:
        if not self.s.n:
            return None
        w = self.weights(t)
        total = w.sum()
        if not total > 0:  # every weight underflowed (l_t of a small fraction of a step): the newest data
            return float(self.s.t.max())
        return float(w @ self.s.t / total)
