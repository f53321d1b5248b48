"""Path rewards: average reduction in variance (ARV, Eq. 4) and the hotspot reward (Eq. 3/8).

Inside the tree search, ARV of an edge is conditioned on the sample points of every edge above
it (fantasised observations: a variance needs no y), so that a plan that revisits a spot does
not count its information twice. :class:`PathInformation` does that without refitting a GP per
node: every node carries the inverse Cholesky factor of its conditioning set P = D ∪ A (data and
ancestors' points), and a child's factor is the parent's extended by one block (a rank-m update).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_triangular

from stmcts.env import Grid, bilinear
from stmcts.gp import GaussianProcess, robust_cholesky, se_kernel


def arv(gp: GaussianProcess, X: np.ndarray, conditioned_on: np.ndarray | None = None) -> float:
    """ARV of sampling at X (m, 2) [m]: (tr Σ(X) − tr Σ(X | y_X)) / m, Eq. (4).

    Σ(X) is the GP's posterior covariance at X, also conditioned on noisy observations at
    `conditioned_on` (k, 2) if given; y_X are noisy observations at X with the GP's noise
    variance. In the units of y².
    """
    X = np.asarray(X, dtype=float).reshape(-1, 2)
    m = X.shape[0]
    if m == 0:
        return 0.0
    S = gp.posterior_cov(X, given=conditioned_on)
    B = S + gp.noise_var * gp.y_scale_**2 * np.eye(m)
    # tr Σ(X) − tr(Σ(X) − S B^{-1} S) = tr(S B^{-1} S) = |L_B^{-1} S|_F²
    T = solve_triangular(robust_cholesky(B), S, lower=True)
    return float(np.sum(T * T) / m)


@dataclass(frozen=True)
class Conditioning:
    """What a tree node conditions on: points P (p, 2) and the inverse Cholesky factor
    Linv (p, p) of K(P, P) + σ_n² I, in normalised-target units."""

    P: np.ndarray
    Linv: np.ndarray


class PathInformation:
    """ARV of primitives placed anywhere in the tree, for one decision's fixed GP.

    Parameters
    ----------
    gp: the fitted model; its data and hyperparameters are frozen for the search.
    local_points: (K, M, 2) sample points of each primitive in the robot frame, padded past
        ``counts[k]``; counts: (K,) number of real points per primitive.

    The SE kernel only sees distances, so each primitive's own prior block K(X_k, X_k) is the
    same at every pose: it is computed once here, not once per node.
    """

    def __init__(self, gp: GaussianProcess, local_points: np.ndarray, counts: np.ndarray):
        self.noise_var = gp.noise_var
        self.out_scale = gp.y_scale_**2
        self.lengthscale, self.signal_var = gp.lengthscale, gp.signal_var
        K, M, _ = local_points.shape
        self.counts = np.asarray(counts)
        self.mask = np.arange(M)[None, :] < self.counts[:, None]  # (K, M) real points
        self.mask2 = self.mask[:, :, None] & self.mask[:, None, :]  # (K, M, M)
        blocks = np.stack([se_kernel(p, p, gp.lengthscale, gp.signal_var) for p in local_points])
        self.blocks = np.where(self.mask2, blocks, 0.0)  # zero outside the real points
        self.noise_eye = self.noise_var * np.eye(M)
        n = gp.n
        Linv = solve_triangular(gp.L_, np.eye(n), lower=True) if n else np.zeros((0, 0))
        self.root = Conditioning(gp.X_.copy(), Linv)

    def batch(self, cond: Conditioning, points: np.ndarray) -> tuple[np.ndarray, "ArvFactors"]:
        """ARV (K,) of every primitive with world points (K, M, 2) given `cond`, and the
        factors that :meth:`extend` needs to condition a child on one of them."""
        K, M, _ = points.shape
        p = cond.P.shape[0]
        # V = L_P^{-1} K(P, X); S = Σ(X | P) = K(X, X) − V^T V   (Eq. 2), for all K at once
        V = (cond.Linv @ se_kernel(cond.P, points.reshape(-1, 2), self.lengthscale, self.signal_var))
        V = V.reshape(p, K, M).transpose(1, 0, 2)  # (K, p, M)
        S = self.blocks - np.where(self.mask2, np.matmul(V.transpose(0, 2, 1), V), 0.0)
        # B = S + σ²I is the Schur complement of the child's kernel matrix; padded rows are
        # decoupled (σ² on the diagonal, zeros elsewhere), so they add nothing below.
        B = S + self.noise_eye
        # tr Σ(X) − tr(Σ(X) − S B^{-1} S) = tr(S B^{-1} S) = sum(S ∘ B^{-1} S)   (Eq. 4)
        values = np.einsum("kij,kij->k", S, _batched_solve(B, S)) / self.counts * self.out_scale
        return np.maximum(values, 0.0), ArvFactors(V, B)

    def extend(self, cond: Conditioning, factors: "ArvFactors", k: int, X: np.ndarray) -> Conditioning:
        """The conditioning of the child that also observed primitive k's points X (m, 2).

        chol(K_P'P' + σ²I) = [[L_P, 0], [V^T, L_s]], so its inverse is
        [[L_P^{-1}, 0], [−L_s^{-1} V^T L_P^{-1}, L_s^{-1}]]: a rank-m block update.
        """
        m = X.shape[0]
        V = factors.V[k][:, :m]
        Ls_inv = np.linalg.inv(robust_cholesky(factors.B[k][:m, :m]))
        p = cond.Linv.shape[0]
        Linv = np.zeros((p + m, p + m))
        Linv[:p, :p] = cond.Linv
        Linv[p:, :p] = -(Ls_inv @ V.T) @ cond.Linv
        Linv[p:, p:] = Ls_inv
        return Conditioning(np.vstack([cond.P, X]), Linv)


def _batched_solve(B: np.ndarray, S: np.ndarray) -> np.ndarray:
    """B^{-1} S for stacks of SPD B (K, M, M); a singular one is solved through a jittered
    Cholesky factor instead."""
    try:
        return np.linalg.solve(B, S)
    except np.linalg.LinAlgError:
        out = np.empty_like(S)
        for k, (b, s) in enumerate(zip(B, S)):
            L = robust_cholesky(b)
            out[k] = solve_triangular(L.T, solve_triangular(L, s, lower=True), lower=False)
        return out


@dataclass(frozen=True)
class ArvFactors:
    """Per-primitive pieces of one batch: V = L_P^{-1} K(P, X_k) (K, p, M) and the Schur
    complements B = Σ(X_k | P) + σ²I (K, M, M)."""

    V: np.ndarray
    B: np.ndarray


def hotspot_reward(field: np.ndarray, grid: Grid, X: np.ndarray) -> float:
    """Eq. (3): the mean of a field (the estimate, or a forecast of it) over the points X (m, 2)."""
    return float(np.mean(bilinear(field, grid, X)))
