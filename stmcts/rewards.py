"""Path rewards: average reduction in variance (ARV, Eq. 4) and the hotspot reward (Eq. 3/8).

Inside the tree search, ARV of an edge is conditioned on the sample points of every edge above
it (fantasised observations: a variance needs no y), so that a plan that revisits a spot does
not count its information twice. :class:`PathInformation` does that without refitting a GP per
node: every node carries the inverse Cholesky factor of its conditioning set P = D ∪ A (data and
ancestors' points), the data's part shared by all nodes, and a child's factor is its parent's
extended by one block of rows (a rank-m update). A rollout's last step does not even need that:
one Schur complement gives its ARV from the previous primitive's factors.

The compiled search's twin of :class:`PathInformation` is :mod:`stmcts.planners.core.arv` (each
method below names the function that mirrors it there), with the same arithmetic written out
in loops.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.linalg import solve_triangular
from scipy.linalg.lapack import dposv, dpotrf, dpstrf, dtrtri

from stmcts.factors import robust_cholesky
from stmcts.gp import GaussianProcess
from stmcts.kernels import se_kernel
from stmcts.primitives import PrimitiveLibrary
from stmcts.world.grid import Bilinear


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


def anchor_half_width(rollout_depth: int, reach: float) -> float:
    """The half width [m] of the anchors' square for a search whose rollouts take
    `rollout_depth` primitives of `reach` [m] each: ANCHOR_HALF_WIDTH up to the paper's depth of
    2, and one primitive's reach more for every rollout step beyond, so that a deeper search
    stays on the compressed data instead of leaving the square (and searching again on all of
    them: 35 times a depth-2 transport mission's time at depth 8)."""
    return ANCHOR_HALF_WIDTH + max(0, int(rollout_depth) - 2) * float(reach)


#: The data are compressed onto anchors only where that makes the search cheaper: more samples
#: than `compress_above`, no more anchors r than the samples or than this per square of
#: ANCHOR_HALF_WIDTH (a wider one, for a deeper search, allows as many per area; a short length scale
#: makes them many, and the compression costs O(r² p) a decision: 14,884 at l = 1 m), and a
#: compressed factor of p rows with p r < n², the exact conditioning's cost per primitive (the
#: space-time model's decisions at 175–196 samples: 13 ms compressed, 110 ms exact).
FEW_ANCHORS = 256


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
    `compress_above` samples, the data part is compressed onto a square of anchors around the
    robot (:func:`compress`), so an ARV costs O(r m) instead of O(n² m); a point the search
    takes outside the anchors' square raises :class:`OutsideAnchors` (the planner then searches
    again, exactly). `products` (:class:`AnchorProducts`, one per planner) carries the
    compression's products from one decision to the next.
    """

    def __init__(self, gp: GaussianProcess, library: PrimitiveLibrary, centre: np.ndarray | None = None,
                 compress_above: int | None = None, half_width: float = ANCHOR_HALF_WIDTH,
                 products: AnchorProducts | None = None, weights: Bilinear | None = None):
        self.weights = weights  # interest w(x) in [0, 1] per point (planner.information=interest); None: ARV
        self.noise_var = gp.noise_var
        self.out_scale = gp.y_scale_**2
        self.lengthscale, self.signal_var = gp.lengthscale, gp.signal_var
        self.counts = np.asarray(library.counts)
        self.blocks, self.pairs = library.kernel_blocks(gp.lengthscale, gp.signal_var)
        self.noise_eye = self.noise_var * np.eye(library.points.shape[1])
        self.box: tuple[float, float, float] | None = None  # (x, y, half width) of the anchors
        # (2, n) the anchors' lattice axes when the data are compressed (the anchors are their
        # grid, x fastest: P[j n + i] = (axes[0, i], axes[1, j])), else (2, 0): what the compiled
        # search's separable kernel takes
        self.axes = np.zeros((2, 0))
        k = anchors_per_axis(gp.lengthscale, half_width)
        r = k * k
        few = FEW_ANCHORS * max(1.0, half_width / ANCHOR_HALF_WIDTH) ** 2  # as many per square metre in a wider square
        if centre is not None and compress_above is not None and gp.n > compress_above and r <= max(gp.n, few):
            centre = np.asarray(centre, dtype=float)[:2]
            Z, R = compress(gp, centre, half_width, products=products)
            if R.shape[0] * r < gp.n * gp.n:  # the search's cost per primitive, p r against n² exact
                self.axes = np.array([Z[:k, 0], Z[::k, 1]])  # (Z is their grid, x fastest)
                self.root = Conditioning(Z, R, np.zeros((0, Z.shape[0])))
                self.box = (float(centre[0]), float(centre[1]), half_width)
                return
        self.root = Conditioning(gp.X_, gp.inverse_factor(), np.zeros((0, gp.n)))  # shared, never written to

    def _check_box(self, X: np.ndarray) -> None:
        """OutsideAnchors if a point of X leaves the anchors' square (compiled twin:
        :func:`stmcts.planners.core.geometry.outside_box`)."""
        if self.box is not None:
            x, y, h = self.box
            if np.max(np.abs(X[:, 0] - x)) > h or np.max(np.abs(X[:, 1] - y)) > h:
                raise OutsideAnchors(f"a point {h:g} m or more from the anchors' centre")

    def _arv(self, S: np.ndarray, B: np.ndarray, X: np.ndarray) -> float:
        """tr Σ(X) − tr(Σ(X) − S B^{-1} S) = tr(S B^{-1} S) = sum(S ∘ B^{-1} S)   (Eq. 4),
        per point, in the units of y²; with `weights`, each point's own variance reduction
        (S B^{-1} S)_jj counts w(x_j) times (:func:`interest_weights`). Compiled twins:
        :func:`stmcts.planners.core.arv.arv_of`, :func:`~stmcts.planners.core.arv.interest_arv`."""
        T = spd_solve(B, S)
        if self.weights is None:
            return max(float(np.vdot(S, T)) / S.shape[0] * self.out_scale, 0.0)
        reduction = np.einsum("ij,ji->i", S, T)  # (S B^{-1} S)_jj, point by point
        return max(float(self.weights(X) @ reduction) / S.shape[0] * self.out_scale, 0.0)

    def _project(self, cond: Conditioning, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """V = L_P^{-1} K(P, X), as its data rows (n, m) and path rows (a, m). Compiled twin:
        :func:`stmcts.planners.core.arv.project`."""
        self._check_box(X)
        Kp = se_kernel(cond.P, X, self.lengthscale, self.signal_var)
        return cond.LD @ Kp[: cond.n_data], cond.H @ Kp

    def single(self, cond: Conditioning, k: int, X: np.ndarray) -> tuple[float, ArvFactors]:
        """ARV of primitive k at its world points X (m, 2) given `cond`, and the factors
        that :meth:`extend` and :meth:`arv_after` take. Compiled twin of Σ(X | P):
        :func:`stmcts.planners.core.arv.posterior_block`."""
        m = X.shape[0]
        VD, VA = self._project(cond, X)
        S = self.blocks[k, :m, :m] - VD.T @ VD - VA.T @ VA  # Σ(X | P) = K(X, X) − V^T V   (Eq. 2)
        B = S + self.noise_eye[:m, :m]
        return self._arv(S, B, X), ArvFactors(VD, VA, B)

    def extend(self, cond: Conditioning, factors: ArvFactors, X: np.ndarray) -> Conditioning:
        """The conditioning of the child that also observed the points X (m, 2) that
        `factors` came from.

        chol(K_P'P' + σ²I) = [[L_P, 0], [V^T, L_s]] with L_s = chol(B), so its inverse is
        [[L_P^{-1}, 0], [−L_s^{-1} V^T L_P^{-1}, L_s^{-1}]]: m new rows of H. Compiled twin:
        :func:`stmcts.planners.core.arv.extend_block`.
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
        X_b as well leaves Σ(X | P, X_b) = K(X, X) − W^T W − C^T B_b^{-1} C. Compiled twin:
        :func:`stmcts.planners.core.arv.schur_after`.
        """
        m, mb = X.shape[0], self.counts[b]
        WD, WA = self._project(cond, X)
        C = self.pairs[b, :mb, a, :m] - factors.VD.T @ WD - factors.VA.T @ WA
        S = self.blocks[a, :m, :m] - WD.T @ WD - WA.T @ WA - C.T @ spd_solve(factors.B, C)
        return self._arv(S, S + self.noise_eye[:m, :m], X)


#: The error the rank truncation of the compressed data may add to the explained covariance
#: k(x, D)(K + Σ)^{-1}k(D, x), in units of σ_f²: held to a quarter of it at the check points
#: (:func:`compress`), about it between them; about ten times below the compression's own
#: floor within the tree's reach in the states measured (1e-6; a reviewer found one state whose
#: floor was near 1e-7). 1e-9 until `fbecc61`: it kept 42 directions on average in a transport
#: mission, 1e-7 keeps 34, and the search's cost per primitive is proportional to them.
RANK_TOL = 1e-7


def anchors_per_axis(lengthscale: float, half_width: float) -> int:
    """The anchors along each axis: enough lattice points (spacing h = l/3) to cover the square
    with h to spare in all wherever it sits, 14 at the defaults (the 40 m square is 12
    spacings)."""
    h = lengthscale / 3.0
    return int(np.ceil(2.0 * half_width / h - 1e-9)) + 2


def anchor_lattice_axes(centre: np.ndarray, lengthscale: float, half_width: float = ANCHOR_HALF_WIDTH
                        ) -> tuple[np.ndarray, np.ndarray]:
    """The anchors of the square `centre` ± half_width: k = :func:`anchors_per_axis` points a
    side of the one lattice of spacing h = l/3 fixed in the world, as (index (2, k) ints, axes
    (2, k) [m] = h · index). Their middle is the one (a lattice point for odd k, the middle of
    a cell for even k) nearest `centre`, within h/2 of it, so they reach past the square on
    every side, by h/2 when it sits on their middle and by 0 to h in general; and an anchor has
    the same coordinates, to the bit, in every square that holds it, which lets
    :class:`AnchorProducts` reuse its products."""
    h = lengthscale / 3.0
    k = anchors_per_axis(lengthscale, half_width)
    lo = np.rint(np.asarray(centre, dtype=float)[:2] / h - (k - 1) / 2.0).astype(np.int64)
    index = lo[:, None] + np.arange(k)[None, :]
    return index, h * index


def anchor_points(centre: np.ndarray, lengthscale: float, half_width: float = ANCHOR_HALF_WIDTH
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The square's anchors as points Z (r, 2) [m] and lattice indices (r, 2), x fastest
    (Z[j k + i] = (axes[0, i], axes[1, j])), and the axes (2, k)."""
    index, axes = anchor_lattice_axes(centre, lengthscale, half_width)
    k = axes.shape[1]
    Z = np.column_stack([np.tile(axes[0], k), np.repeat(axes[1], k)])
    return Z, np.column_stack([np.tile(index[0], k), np.repeat(index[1], k)]), axes


class AnchorProducts:
    """W = F k(D, z) for anchors z of the world-fixed lattice (:func:`anchor_lattice_axes`),
    and their Gram matrix W^T W, kept from one decision to the next while the data only grow.

    Within a time step the long-memory models add each action's samples to the end of their
    data and grow their factor by its rows, so the first n rows of F and D stay as they were
    (transport moves its samples, and the space-time model reweighs them, only when the step
    changes). Then a decision needs only the new samples' rows of W, O(m n c) for c anchors
    held, and the columns of anchors its square has that the earlier ones did not, instead of
    :func:`compress`'s O(n² r) product. Whether the data and factor still extend the ones held
    is checked every time, from the data's positions and the factor's signature (the last held
    row of F or L, each of which depends on every entry of the factor above it, and the weights
    of a weighted factor); if not, the products start again.
    One per planner; the products equal :func:`compress`'s own to rounding (tested).
    """

    MAX_COLUMNS = 512  # anchors held before starting again (a long epoch's squares along the path)

    def __init__(self) -> None:
        self.starts = -1  # how often the products started from nothing (the first decision's too)
        self._start(None)

    def _start(self, key) -> None:
        self.starts += 1
        self.key, self.n = key, 0
        self.X = np.zeros((0, 2))
        self.signature = np.zeros(0)
        self.column: dict[tuple[int, int], int] = {}  # lattice index -> column, in the order met
        self.Z = np.zeros((0, 2))  # (c, 2) the anchors held, in the order of their columns
        self.K = np.zeros((0, 0))  # (n, c) k(D, Z), in buffers with room
        self.W = np.zeros((0, 0))  # (n, c) F k(D, Z)
        self.G = np.zeros((0, 0))  # (c, c) W^T W

    def _extends(self, factor, X: np.ndarray) -> bool:
        n = self.n
        return X.shape[0] >= n and np.array_equal(X[:n], self.X) and np.array_equal(factor.signature(n), self.signature)

    def _room(self, rows: int, cols: int) -> None:
        """Buffers of at least (rows, cols), the products held copied over."""
        R, C = self.K.shape
        if rows <= R and cols <= C:
            return
        R, C = max(R, rows + rows // 2 + 64), max(C, cols + cols // 2)
        K, W, G = np.zeros((R, C)), np.zeros((R, C)), np.zeros((C, C))
        n, c = self.n, len(self.column)
        K[:n, :c], W[:n, :c], G[:c, :c] = self.K[:n, :c], self.W[:n, :c], self.G[:c, :c]
        self.K, self.W, self.G = K, W, G

    def gram(self, gp, index: np.ndarray, Z: np.ndarray) -> np.ndarray:
        """(r, r) W^T W for the anchors Z (r, 2) with lattice indices `index` (r, 2), for gp's
        data D (its X_) and factor F (gp.factor(): :class:`stmcts.gp.InverseFactor` or
        :class:`stmcts.gp.CholeskyFactor`)."""
        l, sf2 = float(gp.lengthscale), float(gp.signal_var)
        factor, X = gp.factor(), gp.X_
        n = X.shape[0]
        if (l, sf2) != self.key or not self._extends(factor, X) or len(self.column) > self.MAX_COLUMNS:
            self._start((l, sf2))
        keys = list(map(tuple, index.tolist()))  # lattice indices as Python ints
        new = [q for q, key in enumerate(keys) if key not in self.column]
        c, n0 = len(self.column), self.n
        self._room(n, c + len(new))
        if n > n0 and c:  # the new samples' rows
            self.K[n0:n, :c] = se_kernel(X[n0:n], self.Z[:c], l, sf2)
            Wn = factor.rows(n0, self.K[:n, :c], self.W[:n0, :c])
            self.W[n0:n, :c] = Wn
            self.G[:c, :c] += Wn.T @ Wn
        if new:  # the new anchors' columns
            Zn = Z[new]
            Kn = se_kernel(X, Zn, l, sf2)
            Wn = factor.times(Kn)
            c1 = c + len(new)
            self.K[:n, c:c1], self.W[:n, c:c1] = Kn, Wn
            cross = self.W[:n, :c].T @ Wn
            self.G[:c, c:c1], self.G[c:c1, :c] = cross, cross.T
            self.G[c:c1, c:c1] = Wn.T @ Wn
            self.Z = np.vstack([self.Z, Zn])
            for q in new:
                self.column[keys[q]] = len(self.column)
        self.n, self.X, self.signature = n, X.copy(), factor.signature(n)
        cols = np.array([self.column[key] for key in keys])
        return self.G[np.ix_(cols, cols)]


@lru_cache(maxsize=4)
def _anchor_lattice(lengthscale: float, signal_var: float, half_width: float) -> tuple[np.ndarray, ...]:
    """What :func:`compress` needs that depends on the hyperparameters only, relative to the
    anchors' middle: K_ZZ^+ (r, r) of the k × k anchors (keeping the eigenvalues above 1e-9 of
    the largest), and the kernel to the check points C, a lattice of spacing l/4 over the
    anchors' middle ± (half_width + h/2) (every square the anchors serve lies in it), by its
    separable factors: k(Z, C) = σ_f² E ⊗ E (x fastest) with E (k, g) the unit kernel between
    the two lattices' axes, and E E^T (k, k), whose Kronecker square is k(Z, C) k(C, Z) / σ_f⁴."""
    h = lengthscale / 3.0
    k = anchors_per_axis(lengthscale, half_width)
    offsets = h * (np.arange(k) - (k - 1) / 2.0)
    O = np.column_stack([np.tile(offsets, k), np.repeat(offsets, k)])
    lam, U = np.linalg.eigh(se_kernel(O, O, lengthscale, signal_var))
    keep = lam > 1e-9 * lam[-1]
    Kzz_pinv = (U[:, keep] / lam[keep]) @ U[:, keep].T
    reach = half_width + h / 2.0
    c = np.linspace(-reach, reach, int(np.ceil(2 * reach / (lengthscale / 4.0))) + 1)
    E = np.exp(-0.5 * ((offsets[:, None] - c[None, :]) / lengthscale) ** 2)
    EEt = E @ E.T
    for a in (Kzz_pinv, E, EEt):
        a.setflags(write=False)
    return Kzz_pinv, E, EEt


def _kron_times(M: np.ndarray, A: np.ndarray) -> np.ndarray:
    """M (A ⊗ A) for M (q, k²) and A (k, g), x fastest on both sides (column b k + a of M, d g + c
    of the result): two small products instead of one with the (k², g²) Kronecker matrix."""
    q, k = M.shape[0], A.shape[0]
    T = M.reshape(q, k, k) @ A  # (q, b, c): Σ_a M[q, b, a] A[a, c]
    T = np.swapaxes(T, 1, 2) @ A  # (q, c, d): Σ_b T[q, b, c] A[b, d]
    return np.swapaxes(T, 1, 2).reshape(q, -1)


def compress(gp, centre: np.ndarray, half_width: float = ANCHOR_HALF_WIDTH, rank_tol: float = RANK_TOL,
             products: AnchorProducts | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The data part of the ARV conditioning, compressed onto anchors: (Z (r, 2), R (p, r)) with

        (R k(Z, X))^T (R k(Z, X)) ≈ (F k(D, X))^T (F k(D, X)) = k(X, D) (K + Σ)^{-1} k(D, X)

    for every X in the square `centre` ± half_width (F from gp.factor(), F^T F = (K + Σ)^{-1}).
    With `products`, W^T W comes from the products kept since the data last changed other
    than by growing (:class:`AnchorProducts`), the same to rounding.

    Z are 14 × 14 points (at the defaults) of a lattice of spacing h = l/3 fixed in the world
    that cover the square (:func:`anchor_lattice_axes`); k(D, x) ≈ k(D, Z) K_ZZ^+ k(Z, x) (the
    kernel interpolated from the anchors, Nyström; K_ZZ^+ keeps the eigenvalues above 1e-9 of
    the largest), so the data enter only through the r × r matrix C = K_ZZ^+ (F K_DZ)^T (F K_DZ)
    K_ZZ^+ = R_0^T R_0 (R_0 = R_W K_ZZ^+, R_W^T R_W = (F K_DZ)^T (F K_DZ) by a pivoted Cholesky).
    Interpolating a Gaussian from Gaussians is ill-conditioned, which sets the floor: in the
    states measured the explained covariance k(X, D)(K + Σ)^{-1}k(D, X) was within 2.1e-6 σ_f²
    of the full conditioning up to 17 m from the robot (final decisions of transport missions;
    a review found up to 5e-6 for a synthetic track of 900 samples, and about as much with the
    old anchors), up to 1e-5 at the square's edge; a test holds one state to 2e-6. That is
    about 1e-4 of the posterior variance.

    Then the rank: of R_0's rows, only some directions matter inside the square. With E =
    R_0 k(Z, C) at check points C (a lattice of spacing l/4 over the anchors' middle ±
    (half_width + h/2), which holds the square) and U the
    eigenvectors of E E^T, largest first, R = U_p^T R_0 keeps the fewest p for which the
    explained covariance loses at most `rank_tol`/4 σ_f² at every check point (its loss at x is
    |(I − U_p U_p^T) R_0 k(Z, x)|²). The margin is a heuristic, not a bound: between the check
    points the loss stayed within `rank_tol` in the tests (l = 10, σ_n² = 0.01); with the old
    tolerance (1e-9) and anchors it did in 11 configurations at the defaults, and a review found
    1.2 times it near the square's edge with l = 8, σ_n² = 1e-4. Kept: 34 rows on average in a
    transport mission (42 with 1e-9). The search's cost per primitive is O(p r) instead of
    O(r²). Cost once per decision O(n² r) without `products`, r = 196 anchors.
    """
    Kzz_pinv, E, EEt = _anchor_lattice(float(gp.lengthscale), float(gp.signal_var), float(half_width))
    sf2 = float(gp.signal_var)
    Z, index, _ = anchor_points(centre, float(gp.lengthscale), half_width)
    if products is not None:
        WtW = products.gram(gp, index, Z)
    else:
        W = gp.factor().times(se_kernel(gp.X_, Z, gp.lengthscale, gp.signal_var))  # (n, r)
        WtW = W.T @ W
    R0 = _gram_root(WtW) @ Kzz_pinv  # M = W K_ZZ^+: M^T M = R0^T R0, (rank, r)
    _, U = np.linalg.eigh(sf2 * sf2 * _kron_times(R0, EEt) @ R0.T)  # of E E^T, E = R0 k(Z, C)
    U = U[:, ::-1]  # largest first
    UR = U.T @ R0
    coef = sf2 * _kron_times(UR, E)  # E's coordinates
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
    """Lower Cholesky factor of a small SPD matrix by LAPACK directly; jittered if it fails
    (compiled twin: :func:`stmcts.planners.core.linalg.cholesky`)."""
    L, info = dpotrf(B, lower=1)
    return L if info == 0 else robust_cholesky(B)


def spd_solve(B: np.ndarray, S: np.ndarray) -> np.ndarray:
    """B^{-1} S for a small SPD B by LAPACK's posv; through a jittered factor if that fails
    (compiled twin: :func:`stmcts.planners.core.linalg.cho_solve` after ``cholesky``)."""
    _, x, info = dposv(B, S, lower=1)
    if info == 0:
        return x
    L = robust_cholesky(B)
    return solve_triangular(L.T, solve_triangular(L, S, lower=True), lower=False)
