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
    local_blocks: per primitive k, the (m_k, m_k) prior kernel block of its own sample points
        in the robot frame. The SE kernel only sees distances, so that block is the same at
        every pose, and :meth:`kernel_blocks` computes it once per hyperparameter setting.
    """

    def __init__(self, gp: GaussianProcess, local_points: list[np.ndarray]):
        self.lengthscale = gp.lengthscale
        self.signal_var = gp.signal_var
        self.noise_var = gp.noise_var
        self.out_scale = gp.y_scale_**2
        self.blocks = [se_kernel(p, p, gp.lengthscale, gp.signal_var) for p in local_points]
        n = gp.n
        Linv = solve_triangular(gp.L_, np.eye(n), lower=True) if n else np.zeros((0, 0))
        self.root = Conditioning(gp.X_.copy(), Linv)

    def evaluate(self, cond: Conditioning, k: int, X: np.ndarray, extend: bool) -> tuple[float, Conditioning | None]:
        """ARV of primitive k with world sample points X (m, 2) given `cond`, and, with
        `extend`, the conditioning of the child node that also observed X.
        """
        # V = L_P^{-1} K(P, X); S = Σ(X | P) = K(X, X) − V^T V   (Eq. 2)
        Kpx = se_kernel(cond.P, X, self.lengthscale, self.signal_var)
        V = cond.Linv @ Kpx
        S = self.blocks[k] - V.T @ V
        B = S.copy()
        B[np.diag_indices_from(B)] += self.noise_var
        Ls_inv = np.linalg.inv(robust_cholesky(B))  # m is ~6: cheaper than a triangular solve's overhead
        T = Ls_inv @ S
        value = float(np.sum(T * T)) / X.shape[0] * self.out_scale
        if not extend:
            return value, None
        # chol(K_P'P' + σ²I) = [[L_P, 0], [V^T, L_s]], so its inverse is
        # [[L_P^{-1}, 0], [−L_s^{-1} V^T L_P^{-1}, L_s^{-1}]].
        p, m = cond.Linv.shape[0], X.shape[0]
        Linv = np.zeros((p + m, p + m))
        Linv[:p, :p] = cond.Linv
        Linv[p:, :p] = -(Ls_inv @ V.T) @ cond.Linv
        Linv[p:, p:] = Ls_inv
        return value, Conditioning(np.vstack([cond.P, X]), Linv)


def hotspot_reward(field: np.ndarray, grid: Grid, X: np.ndarray) -> float:
    """Eq. (3): the mean of a field (the estimate, or a forecast of it) over the points X (m, 2)."""
    return float(np.mean(bilinear(field, grid, X)))
