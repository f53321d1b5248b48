"""Correlated displacement errors of transported samples: the moment-matched expected SE kernel
(Girard et al. 2003; Dallaire et al. 2011) with the errors' covariances taken from the forecast's
own error model (``model.displacement=correlated`` of :class:`stmcts.models.transport.TransportModel`).

**The kernel.** Sample i was carried to x̂_i; its true position is x̂_i − ε_i, ε ~ N(0, ·) jointly,
Var ε_i = Σ_i, Cov(ε_i, ε_j) = C_ij. With Λ = l²I, E[k(x̂_i − ε_i, x̂_j − ε_j)] is exactly

    K̃_ij = σ_f² |I + Λ⁻¹S_ij|^(−½) exp(−½ d_ijᵀ (Λ + S_ij)⁻¹ d_ij),  d_ij = x̂_i − x̂_j,
    S_ij = Σ_i + Σ_j − C_ij − C_ijᵀ,

and to a query point x (not displaced) S = Σ_i. Every covariance below is s² I (the error's two
components are independent with the same law), so with s² the scalar, K̃ = σ_f² l²/(l² + s²)
exp(−|d|²/2(l² + s²)) in the plane. S_ii = 0 leaves the diagonal at σ_f² (plus the sensor's
noise). Since y_i = f(x̂_i − ε_i) + noise, K̃ and k̃ are E[y yᵀ] and E[y f(x)] exactly, so the
predictor k̃ᵀK̃⁻¹y is the best *linear* one and σ_f² − k̃ᵀK̃⁻¹k̃ its exact mean squared error
(tests/models/test_displacement.py checks this by Monte Carlo).

**The errors' covariance.** The forecast error is e_k(x), std σ per component, with
Cov(e_k(x), e_m(x')) = σ² ρ^|k−m| r(x − x') (``forecast.error_persistence`` ρ: AR(1) in time with
the marginal std kept; stmcts/world/forecast.py), where r is

* ``bias``: 1 (one vector per step);
* ``field``: exp(−|Δ|²/2L²), L = ``forecast.error_lengthscale``;
* ``cell``: 1 in one grid cell (the nearest grid point, as the forecast looks it up), 0 in
  different ones.

A sample a steps old was carried through the steps K_a = {t − a, …, t − 1}, so
ε_i = Σ_{k∈K_a} e_k(p_ik), p_ik its position at step k. All samples are carried by one forecast, and
here they are taken to move together, p_ik = x̂_i − D_k with D_k the mean displacement of the held
samples from step k to now (exact for a uniform current, the paper's). Then p_ik − p_jm =
d_ij + Δ_km, Δ_km = D_m − D_k, and

    Cov(ε_i, ε_j) = σ² Σ_{k∈K_a} Σ_{m∈K_b} ρ^|k−m| r(d_ij + Δ_km)
                 ≈ σ² r(d_ij) T(a, b),   T(a, b) = Σ_{k∈K_a} Σ_{m∈K_b} ρ^|k−m| r(Δ_km),

which is exact for ``bias`` (r = 1) and on the diagonal (d = 0) for ``field``: Σ_i = σ² T(a, a).
Off it, for ``field``, r(d + Δ) = r(d) r(Δ) exp(−d·Δ/L²), and the last factor, whose terms at
±Δ average to cosh(d·Δ/L²) ≥ 1, is dropped: C is a little low for samples far apart both in
space and in a path that moved far while its error stayed correlated (5% at d = 10 m,
|Δ| = 30 m, L = 30 m). For ``cell`` it drops the sharing of a cell at *different* steps, which
The approximation is a Hadamard product r(d_ij) T(a_i, a_j) of two correlation-type matrices
(T is U Q Uᵀ for the path's own, valid, covariance Q), so the errors' joint covariance stays
positive semi-definite and K̃ a valid kernel matrix.

``cell`` is done exactly instead (:func:`shared_cells`): its errors differ from sample to sample,
so they scatter one action's samples (0.5 m apart) over metres, and samples that shared a cell
when they were taken no longer do; the separation now says little of the steps they shared. The
model keeps each sample's cell at every step it carried it, and Cov(ε_i, ε_j) = σ² Σ ρ^|k−m|
over the pairs of steps (k, m) at which i and j were in one cell: a sparse sum (few pairs of
samples ever share a cell), exact for the positions the forecast was looked up at.

Special cases, with ρ = 0 (independent steps):

* ``bias``: T(a, b) = min(a, b), the steps both samples were carried through, with ρ > 0
  T(a, b) = S(a) + ρ (1 − ρ^a)(1 − ρ^(b−a)) / (1 − ρ)² for a ≤ b, S(a) = T(a, a) the age noise's
  :func:`stmcts.models.transport.position_variance_steps`.
* ``cell``: a path moves several cells a step, so Σ_i = σ² a_i, as the age noise has it; C_ij is
  σ² times the number of steps i and j spent in one cell: not zero, since one action's samples,
  0.5 m apart, start in one cell with about half their neighbours.
* ``field``: the errors along one path decorrelate as it moves (5 m a step against L = 30 m), so
  T(a, a) < S(a) of the age noise, which took the error as coherent along the path.

T is tabulated once a step over the ages 0..memory (2-D suffix sums of Q, O(memory²)); the
(n, n) matrices are then elementwise, O(n²).
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np

from stmcts.factors import lower_solve, robust_cholesky
from stmcts.gp import Posterior
from stmcts.kernels import se_kernel, sq_dist


class Displacement(StrEnum):
    independent = "independent"  # age noise: each sample's error on its own diagonal (today's)
    correlated = "correlated"  # the expected kernel with the errors' covariances (this module)


def error_correlation(kind: str, lengthscale: float, cell: float):
    """r(Δ) for Δ (..., 2) [m], the spatial correlation of one step's forecast error (module
    docstring): ``bias`` 1, ``field`` exp(−|Δ|²/2L²), ``cell`` whether Δ is within half a cell
    (used only for a path's own steps: the ``cell`` model's pairs come from :func:`shared_cells`)."""
    kind = str(kind)
    if kind == "bias":
        return lambda D: np.ones(np.shape(D)[:-1])
    if kind == "cell":  # the path's own steps: apart by more than a cell, unless the current is slow
        h = float(cell)
        return lambda D: np.all(np.abs(D) < 0.5 * h, axis=-1).astype(float)
    L2 = float(lengthscale) ** 2
    return lambda D: np.exp(-0.5 * np.sum(np.square(D), axis=-1) / L2)


def cell_index(lo: float, spacing: float, n: int, xy: np.ndarray) -> np.ndarray:
    """(m,) the cell (iy · n + ix) a point of xy (m, 2) looks its ``cell`` error up in: the
    nearest grid point, clipped to the grid, as :meth:`stmcts.world.forecast.ForecastCurrent.__call__`."""
    idx = np.clip(np.rint((np.asarray(xy, dtype=float) - lo) / spacing).astype(np.intp), 0, n - 1)
    return idx[:, 1] * n + idx[:, 0]


def shared_cells(sample: np.ndarray, step: np.ndarray, cell: np.ndarray, n: int, rho: float) -> np.ndarray:
    """M (n, n): M_ij = Σ ρ^|k−m| over the visits (i, k) and (j, m) to one cell, for visits given
    as sample index, step and cell (v,) each: the ``cell`` errors' covariance of the samples'
    displacements in units of σ² (module docstring). Visits are sorted by cell and the pairs
    within a cell found offset by offset (a cell holds few visits)."""
    M = np.zeros((n, n))
    np.add.at(M, (sample, sample), 1.0)  # each visit with itself
    order = np.lexsort((step, cell))
    i, k, c = sample[order], step[order], cell[order]
    for o in range(1, c.size):
        same = c[o:] == c[:-o]
        if not same.any():
            break
        a, b = i[:-o][same], i[o:][same]
        w = rho ** np.abs(k[o:][same] - k[:-o][same]).astype(float) if rho > 0.0 else (k[o:][same] == k[:-o][same]) * 1.0
        np.add.at(M, (a, b), w)
        np.add.at(M, (b, a), w)
    return M


def age_table(path: np.ndarray, rho: float, r) -> np.ndarray:
    """T (M+1, M+1): T[a, b] = Σ_{k<a} Σ_{m<b} ρ^|k−m| r(P_k − P_m), the errors' covariance of two
    samples a and b steps old in units of σ², for the held samples' common path P (M, 2) [m],
    P_k their mean position at the start of the step k steps before the last (row 0: the last
    step carried, t − 1). T[a, a] = Σ_i / σ²."""
    M = path.shape[0]
    lag = np.abs(np.subtract.outer(np.arange(M), np.arange(M)))
    Q = (rho**lag if rho > 0.0 else (lag == 0).astype(float)) * r(path[:, None, :] - path[None, :, :])
    T = np.zeros((M + 1, M + 1))
    T[1:, 1:] = Q.cumsum(axis=0).cumsum(axis=1)
    return 0.5 * (T + T.T)  # symmetric to the last bit (the two cumsums round differently)


def pair_blur(d2: np.ndarray, ages: np.ndarray, table: np.ndarray, kind: str, lengthscale: float,
              var: float) -> np.ndarray:
    """S (n, n) [m², per component]: Var(ε_i − ε_j) = σ² (T_ii + T_jj − 2 r(d_ij) T_ij) for samples
    |d_ij|² = d2 (n, n) [m²] apart, of ages (n,) [steps] (module docstring); 0 on the diagonal.
    ``bias`` and ``field`` only (``cell``: :func:`shared_cells`)."""
    M = table[np.ix_(ages, ages)]
    if str(kind) != "bias":  # field: r(d) = exp(−d²/2L²)
        M *= np.exp(-0.5 * d2 / (float(lengthscale) ** 2))
    return blur_from_covariance(M, var)


def blur_from_covariance(M: np.ndarray, var: float) -> np.ndarray:
    """S (n, n) [m²]: Var(ε_i − ε_j) = σ² (M_ii + M_jj − 2 M_ij) for the errors' covariance σ² M."""
    own = np.diag(M).copy()
    S = own[:, None] + own[None, :] - 2.0 * M
    np.fill_diagonal(S, 0.0)
    return var * np.maximum(S, 0.0)  # a rounding below 0 is 0


def expected_se(d2: np.ndarray, s2: np.ndarray, lengthscale: float, signal_var: float) -> np.ndarray:
    """E[k(x + δ, x')] for the SE kernel, δ ~ N(0, s² I) in the plane, |x − x'|² = d2 [m²], s2 [m²]
    broadcast with d2: σ_f² l²/(l² + s²) exp(−d²/2(l² + s²)) (module docstring)."""
    l2 = lengthscale * lengthscale
    w = l2 + s2
    return signal_var * (l2 / w) * np.exp(-0.5 * d2 / w)


def expected_kernel_matrix(d2: np.ndarray, S: np.ndarray, lengthscale: float, signal_var: float) -> np.ndarray:
    """K̃ (n, n) of samples |d_ij|² = d2 (n, n) [m²] apart with pair blurs S (n, n) [m²]
    (:func:`pair_blur`)."""
    return expected_se(d2, S, lengthscale, signal_var)


def _axis_factor(axis: np.ndarray, x: np.ndarray, width2: np.ndarray) -> np.ndarray:
    """(N, n) exp(−(axis − x_j)² / 2w_j²): one coordinate's factor of the blurred kernel."""
    E = np.subtract.outer(axis, x)
    E *= E
    E *= -0.5 / width2
    return np.exp(E, out=E)


#: As :data:`stmcts.gp.PRIOR_VARIANCE_TOL`: far from every datum the variance is the prior's.
PRIOR_VARIANCE_TOL = 1e-8


class BlurredFactor:
    """The factor the search's ARV takes (:class:`stmcts.gp.CholeskyFactor`'s methods) for a
    DisplacedPosterior: ``times(B)`` is L⁻¹ k̃ for B = k(X, ·), the plain SE kernel of the data
    with some points, which is what every caller passes (the anchors of
    :func:`stmcts.rewards.compress` and :class:`stmcts.rewards.AnchorProducts`). The blurred
    kernel is a function of the plain one entry by entry, k̃ = σ_f² a (k/σ_f²)^a with
    a = l²/(l² + s²), since exp(−d²/2(l² + s²)) = exp(−d²/2l²)^a; so the search conditions on
    the data with their blurred cross-covariance exactly, as the metrics do (where the plain
    kernel underflows, beyond 38 length scales, the blurred one is taken as 0 too).

    ``dense()`` must be a matrix, F k linear in k, which k̃ is not: for the few samples the
    search conditions on without anchors it is F = L_a⁻¹ diag(a), L_a the factor of
    diag(a) K diag(a) + diag(σ_f²(1 − a²)) + σ_n² I, the GP in which datum i is a_i f(x̂_i) plus an
    independent error of the variance the blur leaves (valid, so the ARV's variances stay ≥ 0,
    and the blur's amplitude kept, not its width)."""

    def __init__(self, L: np.ndarray, amp: np.ndarray, X: np.ndarray, lengthscale: float, signal_var: float,
                 noise_var: float):
        self.L, self.w = L, amp
        self._X, self._l, self._sf2, self._noise = X, float(lengthscale), float(signal_var), float(noise_var)
        self._dense: np.ndarray | None = None

    def _blurred(self, B: np.ndarray, lo: int = 0) -> np.ndarray:
        a = self.w[lo : lo + B.shape[0]]
        a = a if B.ndim == 1 else a[:, None]
        return self._sf2 * a * np.power(np.maximum(B, 0.0) / self._sf2, a)

    def times(self, B: np.ndarray) -> np.ndarray:
        return lower_solve(self.L, self._blurred(np.asarray(B, dtype=float)))

    def rows(self, i0: int, B: np.ndarray, top: np.ndarray) -> np.ndarray:
        L = self.L
        return lower_solve(L[i0:, i0:], self._blurred(np.asarray(B[i0:], dtype=float), i0) - L[i0:, :i0] @ top)

    def signature(self, n: int) -> np.ndarray:
        if not n:
            return np.zeros(0)
        return np.concatenate([np.array(self.L[n - 1, :n]), self.w[:n]])

    def dense(self) -> np.ndarray:
        if self._dense is None:
            n = self.L.shape[0]
            if n:
                a = self.w
                K = a[:, None] * se_kernel(self._X, self._X, self._l, self._sf2) * a[None, :]
                K[np.diag_indices(n)] = self._sf2 + self._noise  # a² σ_f² + σ_f² (1 − a²) + σ_n²
                La = robust_cholesky(K)
                self._dense = lower_solve(La, np.diag(a))
            else:
                self._dense = np.zeros((0, 0))
        return self._dense


class DisplacedPosterior(Posterior):
    """The transport model's posterior with correlated displacement errors: data at the carried
    positions X (n, 2), each with its own blur s_i² = Σ_i (n,) [m²], kernel matrix K̃ = L Lᵀ
    (noise included) and α = K̃⁻¹ y / y_scale. Its mean and variance use the blurred
    cross-covariance k̃_i(x) = σ_f² a_i exp(−|x − X_i|²/2(l² + s_i²)), a_i = l²/(l² + s_i²), exactly.

    The search's ARV takes the data's cross-covariance through ``factor()``, a
    :class:`BlurredFactor`: exactly k̃ where it conditions through anchors, the blur's amplitude
    only for the few samples it conditions on directly."""

    def __init__(self, X, alpha, L, blur, lengthscale, signal_var, noise_var, y_scale, lml, y=None):
        self.L_ = L
        self.blur_ = np.asarray(blur, dtype=float)
        l2 = float(lengthscale) ** 2
        self.amp_ = l2 / (l2 + self.blur_)
        self.width2_ = l2 + self.blur_
        self.alpha_ = np.asarray(alpha, dtype=float)
        X = np.asarray(X, dtype=float).reshape(-1, 2)
        super().__init__(X, self.alpha_ * self.amp_, BlurredFactor(L, self.amp_, X, lengthscale, signal_var, noise_var),
                         lengthscale, signal_var, noise_var, y_scale, lml, np.full(self.blur_.shape, float(noise_var)),
                         y=y)

    def moved(self, X: np.ndarray) -> DisplacedPosterior:
        """The same posterior with its data at X (the look-ahead carries them further)."""
        return DisplacedPosterior(X, self.alpha_, self.L_, self.blur_, self.lengthscale, self.signal_var,
                                  self.noise_var, self.y_scale_, self._lml, y=self.y_obs_)

    def cross(self, Xs: np.ndarray) -> np.ndarray:
        """k̃(X, Xs) (n, m), the blurred cross-covariance."""
        Xs = np.asarray(Xs, dtype=float).reshape(-1, 2)
        return expected_se(sq_dist(self.X_, Xs), self.blur_[:, None], self.lengthscale, self.signal_var)

    def kernel(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """The prior between query points (neither displaced): the plain SE kernel."""
        return super().kernel(A, B)

    def mean_weights(self, Xs: np.ndarray) -> np.ndarray:
        """W (n, m) with mean(Xs) = Wᵀ y, y in units of y (for the normalised model, W/y_scale
        applies to the normalised values times y_scale: the same)."""
        return lower_solve(self.L_, lower_solve(self.L_, self.cross(Xs)), transpose=True)

    def predict_mean(self, Xs: np.ndarray) -> np.ndarray:
        return self.cross(Xs).T @ self.alpha_ * self.y_scale_

    def predict_mean_grid(self, axis: np.ndarray) -> np.ndarray:
        if self.n == 0:
            return np.zeros((axis.size, axis.size))
        Ex = _axis_factor(axis, self.X_[:, 0], self.width2_)
        Ey = _axis_factor(axis, self.X_[:, 1], self.width2_)
        Ey *= self.signal_var * self.y_scale_ * self.amp_ * self.alpha_
        return Ey @ Ex.T

    def predict_var_grid(self, axis: np.ndarray, rows_per_block: int = 16) -> np.ndarray:
        """σ_f² − |L⁻¹ k̃(X, x)|² on the grid axis × axis (ny, nx), units of y²; where the bound
        |k̃|²/σ_n² on the explained variance is below PRIOR_VARIANCE_TOL σ_f², the prior's
        (as :func:`stmcts.gp.var_grid`)."""
        N, n, sf2 = axis.size, self.n, self.signal_var
        if n == 0:
            return np.full((N, N), sf2 * self.y_scale_**2)
        Ex = _axis_factor(axis, self.X_[:, 0], self.width2_)
        Ey = _axis_factor(axis, self.X_[:, 1], self.width2_) * (sf2 * self.amp_)
        near = ((Ey * Ey) @ (Ex * Ex).T) >= PRIOR_VARIANCE_TOL * sf2 * self.noise_var
        out = np.full(N * N, sf2)
        iy, ix = np.nonzero(near)
        for r0 in range(0, iy.size, rows_per_block * N):
            sl = slice(r0, r0 + rows_per_block * N)
            V = lower_solve(self.L_, np.ascontiguousarray((Ey[iy[sl]] * Ex[ix[sl]]).T))  # (n, b)
            out[iy[sl] * N + ix[sl]] = sf2 - np.einsum("ij,ij->j", V, V)
        return np.maximum(out.reshape(N, N), 0.0) * self.y_scale_**2

    def predict(self, Xs: np.ndarray, full_cov: bool = False) -> tuple[np.ndarray, np.ndarray]:
        Xs = np.asarray(Xs, dtype=float).reshape(-1, 2)
        k = self.cross(Xs)
        V = lower_solve(self.L_, k)
        mean = k.T @ self.alpha_ * self.y_scale_
        if full_cov:
            cov = self.kernel(Xs, Xs) - V.T @ V
            return mean, 0.5 * (cov + cov.T) * self.y_scale_**2
        return mean, np.maximum(self.signal_var - np.einsum("ij,ij->j", V, V), 0.0) * self.y_scale_**2
