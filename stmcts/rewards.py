"""Path rewards: average reduction in variance (ARV, Eq. 4) and the hotspot reward (Eq. 3/8).

Inside the tree search, ARV of an edge is conditioned on the sample points of every edge above
it (fantasised observations: a variance needs no y), so that a plan that revisits a spot does
not count its information twice. :class:`PathInformation` does that without refitting a GP per
node: every node carries the inverse Cholesky factor of its conditioning set P = D ∪ A (data and
ancestors' points), the data's part shared by all nodes, and a child's factor is its parent's
extended by one block of rows (a rank-m update). A rollout's last step does not even need that:
one Schur complement gives its ARV from the previous primitive's factors.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.linalg import solve_triangular
from scipy.linalg.lapack import dposv, dpotrf, dpstrf, dtrtri

from stmcts.gp import GaussianProcess, lower_times, robust_cholesky, se_kernel
from stmcts.primitives import PrimitiveLibrary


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


#: Half width [m] of the square of anchors around the robot: a decision's tree stays within about
#: 7 edges (depth ≤ 5 seen, plus the rollout's 2) of 2.5 m, about 18 m.
ANCHOR_HALF_WIDTH = 20.0


class OutsideAnchors(Exception):
    """The search took a point outside the square the compressed data are accurate in."""


@dataclass(frozen=True)
class Conditioning:
    """What a tree node conditions on: the points P (n + a, 2), the GP's data D (n) then the
    path's points A (a), and the inverse Cholesky factor of K(P, P) + σ_n² I in two parts,

        L_P^{-1} = [[L_D^{-1}, 0], H],

    L_D^{-1} (n, n) the data's, shared by every node, and H (a, n + a) the path's own rows. A
    node costs O(a (n + a)) memory, not O((n + a)²), however much data the GP holds.
    Normalised-target units.
    """

    P: np.ndarray
    LD: np.ndarray
    H: np.ndarray

    @property
    def Linv(self) -> np.ndarray:
        """L_P^{-1} (n + a, n + a), assembled (square data part only)."""
        n, a = self.LD.shape[0], self.H.shape[0]
        return np.vstack([np.hstack([self.LD, np.zeros((n, a))]), self.H])

    @property
    def n_data(self) -> int:
        """Columns of the data part: data points, or anchors when the data are compressed."""
        return self.LD.shape[1]


@dataclass(frozen=True)
class ArvFactors:
    """What conditioning on a primitive's points X (m, 2) after P takes: V = L_P^{-1} K(P, X)
    in its data rows VD (n, m) and path rows VA (a, m), and the Schur complement
    B = Σ(X | P) + σ_n² I (m, m)."""

    VD: np.ndarray
    VA: np.ndarray
    B: np.ndarray


class PathInformation:
    """ARV of primitives placed anywhere in the tree, for one decision's fixed GP.

    Parameters
    ----------
    gp: the fitted model; its data and hyperparameters are frozen for the search.
    library: the motion primitives; ``points`` (K, M, 2) in the robot frame, padded past
        ``counts[k]``, and ``ends`` (K, 3), the pose each ends at.

    The prior blocks of the primitives are the same at every pose
    (:meth:`PrimitiveLibrary.kernel_blocks`), so no node recomputes them.

    The search evaluates one primitive at a time (:meth:`single`): with ~6 points a primitive,
    the cost is numpy's and LAPACK's per-call overhead, so the calls go straight to LAPACK.

    Many samples (a long memory): with `centre` (the robot's position) and more than
    `compress_above` samples, the data part is compressed onto a lattice of anchors around the
    robot (:func:`compress`), so an ARV costs O(r m) instead of O(n² m); a point the search
    takes outside the anchors' square raises :class:`OutsideAnchors` (the planner then searches
    again, exactly).
    """

    def __init__(self, gp: GaussianProcess, library: PrimitiveLibrary, centre: np.ndarray | None = None,
                 compress_above: int | None = None, half_width: float = ANCHOR_HALF_WIDTH):
        self.noise_var = gp.noise_var
        self.out_scale = gp.y_scale_**2
        self.lengthscale, self.signal_var = gp.lengthscale, gp.signal_var
        self.counts = np.asarray(library.counts)
        self.blocks, self.pairs = library.kernel_blocks(gp.lengthscale, gp.signal_var)
        self.noise_eye = self.noise_var * np.eye(library.points.shape[1])
        self.box: tuple[float, float, float] | None = None  # (x, y, half width) of the anchors
        # compressed when there are more samples than compress_above and than anchors (169 at
        # the defaults: with fewer samples than anchors the exact conditioning is the smaller)
        # (2, n) the anchors' lattice axes when the data are compressed (the anchors are their
        # grid, x fastest: P[j n + i] = (axes[0, i], axes[1, j])), else (2, 0): what the compiled
        # search's separable kernel takes
        self.axes = np.zeros((2, 0))
        offsets = _anchor_offsets(gp.lengthscale, half_width)
        if (centre is not None and compress_above is not None and gp.n > compress_above
                and gp.n > offsets.size**2):
            centre = np.asarray(centre, dtype=float)[:2]
            Z, R = compress(gp, centre, half_width)
            self.root = Conditioning(Z, R, np.zeros((0, Z.shape[0])))
            self.box = (float(centre[0]), float(centre[1]), half_width)
            self.axes = np.array([centre[0] + offsets, centre[1] + offsets])
            return
        self.root = Conditioning(gp.X_, gp.inverse_factor(), np.zeros((0, gp.n)))  # shared, never written to

    def _check_box(self, X: np.ndarray) -> None:
        if self.box is not None:
            x, y, h = self.box
            if np.max(np.abs(X[:, 0] - x)) > h or np.max(np.abs(X[:, 1] - y)) > h:
                raise OutsideAnchors(f"a point {h:g} m or more from the anchors' centre")

    def _arv(self, S: np.ndarray, B: np.ndarray) -> float:
        """tr Σ(X) − tr(Σ(X) − S B^{-1} S) = tr(S B^{-1} S) = sum(S ∘ B^{-1} S)   (Eq. 4),
        per point, in the units of y²."""
        return max(float(np.vdot(S, spd_solve(B, S))) / S.shape[0] * self.out_scale, 0.0)

    def _project(self, cond: Conditioning, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """V = L_P^{-1} K(P, X), as its data rows (n, m) and path rows (a, m)."""
        self._check_box(X)
        Kp = se_kernel(cond.P, X, self.lengthscale, self.signal_var)
        return cond.LD @ Kp[: cond.n_data], cond.H @ Kp

    def single(self, cond: Conditioning, k: int, X: np.ndarray) -> tuple[float, ArvFactors]:
        """ARV of primitive k at its world points X (m, 2) given `cond`, and the factors
        that :meth:`extend` and :meth:`arv_after` take."""
        m = X.shape[0]
        VD, VA = self._project(cond, X)
        S = self.blocks[k, :m, :m] - VD.T @ VD - VA.T @ VA  # Σ(X | P) = K(X, X) − V^T V   (Eq. 2)
        B = S + self.noise_eye[:m, :m]
        return self._arv(S, B), ArvFactors(VD, VA, B)

    def extend(self, cond: Conditioning, factors: ArvFactors, X: np.ndarray) -> Conditioning:
        """The conditioning of the child that also observed the points X (m, 2) that
        `factors` came from.

        chol(K_P'P' + σ²I) = [[L_P, 0], [V^T, L_s]] with L_s = chol(B), so its inverse is
        [[L_P^{-1}, 0], [−L_s^{-1} V^T L_P^{-1}, L_s^{-1}]]: m new rows of H.
        """
        m = X.shape[0]
        Ls_inv, _ = dtrtri(spd_cholesky(factors.B), lower=1)
        n, a = cond.n_data, cond.H.shape[0]
        VtL = factors.VA.T @ cond.H  # V^T L_P^{-1}, (m, n + a)
        VtL[:, :n] += factors.VD.T @ cond.LD
        H = np.zeros((a + m, n + a + m))
        H[:a, : n + a] = cond.H
        H[a:, : n + a] = -Ls_inv @ VtL
        H[a:, n + a :] = Ls_inv
        return Conditioning(np.vstack([cond.P, X]), cond.LD, H)

    def arv_after(self, cond: Conditioning, factors: ArvFactors, b: int, a: int, X: np.ndarray) -> float:
        """ARV of primitive a at points X (m, 2), taken right after primitive b, given `cond`
        and b's points: what :meth:`single` gives after :meth:`extend` by b, without building
        that conditioning (`factors` are b's).

        With W = L_P^{-1} K(P, X) and C = Σ(X_b, X | P) = K(X_b, X) − V_b^T W, conditioning on
        X_b as well leaves Σ(X | P, X_b) = K(X, X) − W^T W − C^T B_b^{-1} C.
        """
        m, mb = X.shape[0], self.counts[b]
        WD, WA = self._project(cond, X)
        C = self.pairs[b, :mb, a, :m] - factors.VD.T @ WD - factors.VA.T @ WA
        S = self.blocks[a, :m, :m] - WD.T @ WD - WA.T @ WA - C.T @ spd_solve(factors.B, C)
        return self._arv(S, S + self.noise_eye[:m, :m])


#: The error the rank truncation of the compressed data may add to the explained covariance
#: k(x, D)(K + Σ)^{-1}k(D, x), in units of σ_f²: held to a quarter of it at the check points
#: (:func:`compress`), about it between them; 2,000 times below the compression's own floor.
RANK_TOL = 1e-9


def _anchor_offsets(lengthscale: float, half_width: float) -> np.ndarray:
    """The anchors' lattice along one axis, relative to the centre: spacing l/3 out to the
    square's half width (13 points at the defaults; the anchors are its square grid)."""
    h = lengthscale / 3.0
    k = int(np.ceil(half_width / h))
    return h * np.arange(-k, k + 1)


@lru_cache(maxsize=4)
def _anchor_lattice(lengthscale: float, signal_var: float, half_width: float) -> tuple[np.ndarray, ...]:
    """What :func:`compress` needs that depends on the hyperparameters only, relative to the
    centre: the anchors' offsets O (r, 2) on a lattice of spacing l/3, K_ZZ^+ (r, r), the kernel
    k(O, C) (r, g) to the check points C, a lattice of spacing l/4 over the square, and its Gram
    matrix k(O, C) k(C, O) (r, r)."""
    offsets = _anchor_offsets(lengthscale, half_width)
    gx, gy = np.meshgrid(offsets, offsets)
    O = np.column_stack([gx.ravel(), gy.ravel()])
    Kzz = se_kernel(O, O, lengthscale, signal_var)
    lam, U = np.linalg.eigh(Kzz)
    keep = lam > 1e-9 * lam[-1]
    Kzz_pinv = (U[:, keep] / lam[keep]) @ U[:, keep].T
    c = np.linspace(-half_width, half_width, int(np.ceil(2 * half_width / (lengthscale / 4.0))) + 1)
    cx, cy = np.meshgrid(c, c)
    Kzc = se_kernel(O, np.column_stack([cx.ravel(), cy.ravel()]), lengthscale, signal_var)
    gram = Kzc @ Kzc.T
    for a in (O, Kzz_pinv, Kzc, gram):
        a.setflags(write=False)
    return O, Kzz_pinv, Kzc, gram


def compress(gp, centre: np.ndarray, half_width: float = ANCHOR_HALF_WIDTH, rank_tol: float = RANK_TOL) -> tuple[np.ndarray, np.ndarray]:
    """The data part of the ARV conditioning, compressed onto anchors: (Z (r, 2), R (p, r)) with

        (R k(Z, X))^T (R k(Z, X)) ≈ (F k(D, X))^T (F k(D, X)) = k(X, D) (K + Σ)^{-1} k(D, X)

    for every X in the square `centre` ± half_width (F = gp.inverse_factor(), F^T F = (K + Σ)^{-1}).

    Z is a lattice of spacing l/3 over the square; k(D, x) ≈ k(D, Z) K_ZZ^+ k(Z, x) (the kernel
    interpolated from the anchors, Nyström; K_ZZ^+ keeps the eigenvalues above 1e-9 of the
    largest), so the data enter only through the r × r matrix C = K_ZZ^+ (F K_DZ)^T (F K_DZ) K_ZZ^+
    = R_0^T R_0 (R_0 = R_W K_ZZ^+, R_W^T R_W = (F K_DZ)^T (F K_DZ) by a pivoted Cholesky). Interpolating a Gaussian from Gaussians is
    ill-conditioned, which sets the floor: the explained covariance k(X, D)(K + Σ)^{-1}k(D, X)
    is within about 5e-7 of the prior variance inside the square (at most 2e-6, tested against
    the full conditioning), i.e. within about 1e-4 of the posterior variance.

    Then the rank: of R_0's rows, only some directions matter inside the square. With E =
    R_0 k(Z, C) at check points C (a lattice of spacing l/4 over the square) and U the
    eigenvectors of E E^T, largest first, R = U_p^T R_0 keeps the fewest p for which the
    explained covariance loses at most `rank_tol`/4 σ_f² at every check point (its loss at x is
    |(I − U_p U_p^T) R_0 k(Z, x)|²). The margin is a heuristic, not a bound: between the check
    points the loss stayed within `rank_tol` in the tests (l = 10, σ_n² = 0.01) and in 11
    configurations at the defaults, but a review found 1.2e-9 near the square's edge with
    l = 8, σ_n² = 1e-4; all of it far below the compression's floor above. Kept: 30–86 of the
    169 rows in the states measured (tracks, clusters, samples filling the square), nearly all
    for samples that spread well beyond it. The search's cost per primitive is O(p r) instead
    of O(r²). Cost once per decision O(n² r), r = 169 anchors (13 × 13 at the defaults).
    """
    O, Kzz_pinv, Kzc, gram = _anchor_lattice(float(gp.lengthscale), float(gp.signal_var), float(half_width))
    Z = np.column_stack([centre[0] + O[:, 0], centre[1] + O[:, 1]])
    W = lower_times(gp.inverse_factor(), se_kernel(gp.X_, Z, gp.lengthscale, gp.signal_var))  # (n, r)
    R0 = _gram_root(W.T @ W) @ Kzz_pinv  # M = W K_ZZ^+: M^T M = R0^T R0, (rank, r)
    _, U = np.linalg.eigh(R0 @ gram @ R0.T)  # of E E^T, E = R0 k(Z, C)
    U = U[:, ::-1]  # largest first
    UR = U.T @ R0
    coef = UR @ Kzc  # E's coordinates
    # loss[p] at each check point: the squared coordinates beyond the first p
    tail = np.cumsum((coef * coef)[::-1], axis=0)[::-1]  # tail[i] = Σ_{j ≥ i}
    loss = np.append(tail.max(axis=1), 0.0)
    p = int(np.argmax(loss <= rank_tol * gp.signal_var / 4))  # a margin for the points between the checks
    return Z, UR[:p]


def _gram_root(G: np.ndarray) -> np.ndarray:
    """R (k, r) with R^T R = G for a PSD Gram matrix G = W^T W (r, r), by LAPACK's pivoted
    Cholesky (dpstrf), stopped where the remaining pivots fall below r·ε·max diag(G): as
    accurate as the R of W's QR (both hold R^T R to O(ε |W|²)) for a fifth of the time at
    n = 1,000 samples (0.6 ms with forming W^T W, against 3.1 ms)."""
    if not np.all(np.isfinite(G)):  # dpstrf would call it rank 0: no data
        raise ValueError("compress: the data's Gram matrix is not finite")
    U, piv, rank, _ = dpstrf(G, lower=0)  # info 1: rank < r, as expected here
    R = np.zeros((rank, G.shape[0]))
    R[:, piv - 1] = np.triu(U[:rank])  # columns back in G's order: R^T R = G
    return R


def spd_cholesky(B: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of a small SPD matrix by LAPACK directly; jittered if it fails."""
    L, info = dpotrf(B, lower=1)
    return L if info == 0 else robust_cholesky(B)


def spd_solve(B: np.ndarray, S: np.ndarray) -> np.ndarray:
    """B^{-1} S for a small SPD B by LAPACK's posv; through a jittered factor if that fails."""
    _, x, info = dposv(B, S, lower=1)
    if info == 0:
        return x
    L = robust_cholesky(B)
    return solve_triangular(L.T, solve_triangular(L, S, lower=True), lower=False)
