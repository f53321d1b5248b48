"""What the long-memory models share: their samples (positions, values, steps) and the Cholesky
factor of their kernel matrix, grown by one block per action and rebuilt when a step changes the
samples (moved, aged or dropped)."""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dpotrf

from stmcts.factors import grown_rows, lower_solve, robust_cholesky

SPARE = 64  # rows of room kept beyond n in the factor's buffer (a step's actions fit)


class Samples:
    """Positions X (n, 2) [m], values y (n,), steps t (n,) and, once computed, L = chol(K) for
    the model's K (kernel plus noise): a view of a buffer with room to grow, so that an action's
    samples add their rows without copying the factor (a posterior that holds the view keeps
    seeing its own factor: growing writes only the rows and columns beyond it). No inverse is
    formed: products with L^{-1} are triangular solves with L where it lies
    (:func:`stmcts.gp.lower_solve`, the same flops), which saves a triangular inversion, as
    long as the factorisation, a step."""

    def __init__(self, normalize_y: bool):
        self.normalize_y = normalize_y
        self.X = np.zeros((0, 2))
        self.y = np.zeros(0)
        self.t = np.zeros(0, dtype=np.int64)
        self.L: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.y.size

    def keep(self, mask: np.ndarray) -> None:
        if not mask.all():
            self.X, self.y, self.t = self.X[mask], self.y[mask], self.t[mask]
            self.invalidate()

    def invalidate(self) -> None:
        self.L = None

    def factorise(self, K: np.ndarray) -> None:
        """L of K (n, n), the samples' kernel matrix with their noise, of which only the lower
        triangle is read (the models build only that: :func:`stmcts.gp.se_kernel_lower`). LAPACK
        is called on the transpose, which is Fortran-ordered without a copy (its upper triangle
        is K's lower; L^T is upper): 13 ms at n = 1,050 where numpy's cholesky takes 22."""
        n = self.n
        U, info = dpotrf(K.T, lower=0) if n else (np.zeros((0, 0)), 0)  # (clean=1: zeros below U's diagonal)
        L = U.T if info == 0 else robust_cholesky(K)  # robust_cholesky: with jitter, as every factor here
        self._Lbuf = np.zeros((n + SPARE, n + SPARE))
        self._Lbuf[:n, :n] = L
        self.L = self._Lbuf[:n, :n]

    def _grow(self, K_on: np.ndarray, K_nn: np.ndarray) -> None:
        """The factor grown by the new samples' rows (:func:`stmcts.gp.grown_rows`), written into
        the buffer."""
        n, m = self.L.shape[0], K_nn.shape[0]
        if n + m > self._Lbuf.shape[0]:  # out of room: move to a buffer twice as large
            cap = 2 * (n + m)
            Lb = np.zeros((cap, cap))
            Lb[:n, :n] = self.L
            self._Lbuf = Lb
        rows, _ = grown_rows(self.L, None, K_on, K_nn, B=lower_solve(self._Lbuf[:n, :n], K_on))
        self._Lbuf[n : n + m, : n + m] = rows
        self.L = self._Lbuf[: n + m, : n + m]

    def append(self, X: np.ndarray, y: np.ndarray, t: int, K_on=None, K_nn=None) -> None:
        """Add one action's samples; with their kernel blocks against the old samples (K_on)
        and among themselves (K_nn, noise included), grow the factor in O(n² m) if it is current."""
        if self.L is not None and K_on is not None:
            self._grow(K_on, K_nn)
        self.X = np.vstack([self.X, X])
        self.y = np.concatenate([self.y, np.asarray(y, dtype=float).reshape(-1)])
        self.t = np.concatenate([self.t, np.full(X.shape[0], t, dtype=np.int64)])

    def solve(self) -> tuple[float, np.ndarray, float]:
        """(y_scale, α = K^{-1} y/y_scale, the log marginal likelihood of y/y_scale)."""
        y = self.y
        scale = float(np.sqrt(np.mean(y * y))) if (self.normalize_y and y.size) else 1.0
        if not np.isfinite(scale) or scale < 1e-300:
            scale = 1.0
        z = lower_solve(self.L, y / scale)
        alpha = lower_solve(self.L, z, transpose=True)
        n = y.size
        lml = float(-0.5 * z @ z - np.sum(np.log(np.diag(self.L))) - 0.5 * n * np.log(2 * np.pi)) if n else 0.0
        return scale, alpha, lml
