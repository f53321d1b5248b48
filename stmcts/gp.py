"""Exact Gaussian process regression with a squared-exponential kernel.

Notation follows Rasmussen & Williams (2006), Algorithm 2.1, and the paper's Eqs. (1)-(2):
K_X = K(X, X) + σ_n² I, L = chol(K_X), α = L^T \\ (L \\ y), posterior mean K_*X α, posterior
covariance K_** − V^T V with V = L \\ K_X*.

Hyperparameters θ = (σ_f², l, σ_n²) are kept in the units of the *normalised* targets (as
scikit-learn does with ``normalize_y``), so that a warm start stays meaningful when the scale of
the data changes between refits. ``predict`` returns latent f in the units of y.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_triangular
from scipy.linalg.lapack import dpotrf, dpotri, dpotrs

from stmcts.factors import (
    TRIANGULAR_PRODUCT_MIN_N,
    CholeskyFactor,
    InverseFactor,
    grow_factor,
    robust_cholesky,
)
from stmcts.kernels import axis_kernel, mean_grid, se_kernel, sq_dist

_LOG_2PI = np.log(2.0 * np.pi)


@dataclass(frozen=True)
class Bounds:
    """Box bounds of the hyperparameter search, in normalised-target units.

    The defaults keep the lengthscale between a sample spacing and the field's size, and the
    noise between near-exact interpolation and "all noise".
    """

    lengthscale: tuple[float, float] = (0.5, 150.0)
    signal_var: tuple[float, float] = (1e-3, 1e3)
    noise_var: tuple[float, float] = (1e-6, 10.0)

    def log_array(self) -> np.ndarray:
        """(3, 2) bounds of (log σ_f², log l, log σ_n²)."""
        return np.log(np.array([self.signal_var, self.lengthscale, self.noise_var], dtype=float))


#: var_grid's skip: where the bound on the explained variance, |k(X, x)|² / σ_min², is below this
#: many σ_f², the variance is the prior's, within that.
PRIOR_VARIANCE_TOL = 1e-8


def var_grid(axis: np.ndarray, X: np.ndarray, F, lengthscale: float, signal_var: float,
             rows_per_block: int = 16, noise_floor: float | None = None) -> np.ndarray:
    """σ_f² − |F k(X, x)|² on the square grid axis × axis, (ny, nx): the latent posterior
    variance when F^T F = (K + Σ_noise)^{-1}, F lower triangular (L^{-1} for a spatial GP; see
    :func:`lower_times`), given as an array or a factor (:class:`InverseFactor`,
    :class:`CholeskyFactor`). Block by block of
    grid rows, the kernel rows from the same separable factors as :func:`mean_grid`. O(N² n²).

    With `noise_floor` σ_min² (every datum's noise at least that, so that λ_min(K + Σ) ≥ σ_min²
    and |F k|² ≤ |k|² / σ_min²; for F = L^{-1} diag(w), w ≤ 1, as well), the points where that
    bound is below PRIOR_VARIANCE_TOL σ_f² (far from every datum) get the prior variance, within
    that, without their products: a third or more of the grid for a long memory's samples."""
    N, n = axis.size, X.shape[0]
    if n == 0:
        return np.full((N, N), float(signal_var))
    Ex = axis_kernel(axis, X[:, 0], lengthscale)  # (nx, n)
    Ey = axis_kernel(axis, X[:, 1], lengthscale)  # (ny, n)
    factor = InverseFactor(F) if isinstance(F, np.ndarray) else F
    if noise_floor is not None:
        near = (signal_var**2 * (Ey * Ey) @ (Ex * Ex).T) >= PRIOR_VARIANCE_TOL * signal_var * noise_floor  # (ny, nx)
        out = np.full(N * N, float(signal_var))
        iy, ix = np.nonzero(near)
        for r0 in range(0, iy.size, rows_per_block * N):
            sl = slice(r0, r0 + rows_per_block * N)
            V = factor.times((Ey[iy[sl]] * Ex[ix[sl]]).T * signal_var)  # (n, b)
            out[iy[sl] * N + ix[sl]] = signal_var - np.einsum("ij,ij->j", V, V)
        return np.maximum(out.reshape(N, N), 0.0)
    out = np.empty((N, N))
    # a general product below TRIANGULAR_PRODUCT_MIN_N samples, so that the window model's numbers stay
    FT = factor.F.T * signal_var if isinstance(factor, InverseFactor) and n < TRIANGULAR_PRODUCT_MIN_N else None
    for r0 in range(0, N, rows_per_block):
        rows = Ey[r0 : r0 + rows_per_block]  # (b, n)
        K = (rows[:, None, :] * Ex[None, :, :]).reshape(-1, n)  # (b·nx, n), k = σ_f² e_x e_y
        V = K @ FT if FT is not None else factor.times(K.T * signal_var).T  # (b·nx, n)
        out[r0 : r0 + rows.shape[0]] = (signal_var - np.einsum("ij,ij->i", V, V)).reshape(-1, N)
    return np.maximum(out, 0.0)


def _as_data(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """X as (n, 2) and y as (n,) floats; a clear error if they do not match or are not finite."""
    X = np.asarray(X, dtype=float).reshape(-1, 2)
    y = np.asarray(y, dtype=float).reshape(-1)
    if X.shape[0] != y.shape[0]:
        raise ValueError(f"X has {X.shape[0]} rows but y has {y.shape[0]}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(y))):
        raise ValueError("X and y must be finite")
    return X, y


class GaussianProcess:
    """A zero-mean GP with an SE kernel; targets optionally scaled (and, if asked, centred).

    Parameters
    ----------
    lengthscale, signal_var, noise_var:
        Initial hyperparameters l [m], σ_f², σ_n² (normalised-target units).
    normalize_y:
        Divide the targets by their scale before fitting. Without ``center_y`` the scale is the
        root mean square, so the prior mean stays 0 in the units of y (the paper's GP predicts 0
        before it has seen the hotspot); with it, the data mean is removed and the scale is the
        standard deviation (scikit-learn's convention). A scale below ``tiny`` is replaced by 1,
        so constant or all-zero data never divide by zero.
    bounds:
        Box bounds for :meth:`fit` with ``optimize=True``.
    """

    tiny = 1e-300

    def __init__(
        self,
        lengthscale: float = 10.0,
        signal_var: float = 1.0,
        noise_var: float = 1e-2,
        normalize_y: bool = True,
        *,
        center_y: bool = False,
        bounds: Bounds = Bounds(),
    ):
        self.lengthscale = float(lengthscale)
        self.signal_var = float(signal_var)
        self.noise_var = float(noise_var)
        self.normalize_y = bool(normalize_y)
        self.center_y = bool(center_y)
        self.bounds = bounds
        # Fitted state.
        self.X_ = np.zeros((0, 2))
        self.y_ = np.zeros(0)
        self.y_mean_ = 0.0
        self.y_scale_ = 1.0
        self.L_ = np.zeros((0, 0))
        self._Linv: np.ndarray | None = None  # L_^{-1}, made on demand by inverse_factor()
        self._factor_theta: tuple[float, float, float] | None = None
        self._y_obs = np.zeros(0)  # the targets as given
        self.alpha_ = np.zeros(0)
        self.optimizer_ok_ = True

    # ---------------------------------------------------------------------------------------
    @property
    def theta(self) -> np.ndarray:
        """log (σ_f², l, σ_n²)."""
        return np.log([self.signal_var, self.lengthscale, self.noise_var])

    @theta.setter
    def theta(self, value: np.ndarray) -> None:
        self.signal_var, self.lengthscale, self.noise_var = (float(v) for v in np.exp(value))

    @property
    def n(self) -> int:
        return self.X_.shape[0]

    def kernel(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        return se_kernel(A, B, self.lengthscale, self.signal_var)

    # ---------------------------------------------------------------------------------------
    def _normalise(self, y: np.ndarray) -> tuple[float, float]:
        if not self.normalize_y or y.size == 0:
            return 0.0, 1.0
        mean = float(np.mean(y)) if self.center_y else 0.0
        scale = float(np.sqrt(np.mean((y - mean) ** 2)))
        if not np.isfinite(scale) or scale < self.tiny:
            scale = 1.0
        return mean, scale

    def fit(self, X: np.ndarray, y: np.ndarray, optimize: bool = False) -> GaussianProcess:
        """Condition on data X (n, 2) [m], y (n,); with ``optimize`` refit θ first (warm start)."""
        X, y = _as_data(X, y)
        self.X_ = X
        self._set_targets(y)
        if not (optimize and self.n > 0 and self._optimize()):
            self._factorise()
        return self

    def update(self, X: np.ndarray, y: np.ndarray) -> GaussianProcess:
        """Add observations X (m, 2), y (m,) with the hyperparameters kept: the same model as
        :meth:`fit` on all the data, but the Cholesky factor (and, once asked for, its inverse)
        grows by one block, O(n² m), instead of being refactorised, O(n³).

            chol(K') = [[L, 0], [B^T, L_s]],  B = L^{-1} K(X_old, X),  L_s = chol(K(X, X) + σ²I − B^T B)

        The targets are renormalised over all the data and α re-solved, O(n²).
        """
        X, y = _as_data(X, y)
        n, m = self.n, X.shape[0]
        if n == 0 or not self._factor_is_current():
            return self.fit(np.vstack([self.X_, X]), np.concatenate([self._y_obs, y]))  # θ changed: refactorise
        if m == 0:
            return self
        K_nn = self.kernel(X, X)
        K_nn[np.diag_indices_from(K_nn)] += self.noise_var
        L, self._Linv = grow_factor(self.L_, self._Linv, self.kernel(self.X_, X), K_nn)
        self.L_ = L
        self.X_ = np.vstack([self.X_, X])
        self._set_targets(np.concatenate([self._y_obs, y]))
        self.alpha_ = solve_triangular(L.T, solve_triangular(L, self.y_, lower=True), lower=False)
        return self

    def inverse_factor(self) -> np.ndarray:
        """L^{-1} (n, n), lower triangular: computed once after :meth:`fit`, then kept up to
        date by :meth:`update`."""
        if self._Linv is None:
            self._Linv = solve_triangular(self.L_, np.eye(self.n), lower=True) if self.n else np.zeros((0, 0))
        return self._Linv

    def factor(self) -> InverseFactor:
        """L^{-1} as the ARV's compression takes it."""
        return InverseFactor(self.inverse_factor())

    def data_max(self) -> float:
        """The largest value among the data [units of y]; −inf without data."""
        return float(np.max(self._y_obs)) if self._y_obs.size else -np.inf

    def _set_targets(self, y: np.ndarray) -> None:
        self._y_obs = y
        self.y_mean_, self.y_scale_ = self._normalise(y)
        self.y_ = (y - self.y_mean_) / self.y_scale_

    def _factorise(self) -> None:
        self._Linv = None
        self._factor_theta = (self.signal_var, self.lengthscale, self.noise_var)  # what L_ was made with
        K = self.kernel(self.X_, self.X_)
        K[np.diag_indices_from(K)] += self.noise_var
        self.L_ = robust_cholesky(K)
        self.alpha_ = solve_triangular(self.L_.T, solve_triangular(self.L_, self.y_, lower=True), lower=False)

    # ---------------------------------------------------------------------------------------
    def log_marginal_likelihood(self, theta: np.ndarray | None = None, eval_gradient: bool = False):
        """log p(y | X, θ) of the normalised targets (R&W Eq. 2.30, Alg. 2.1 line 8); −∞ where
        K is not positive definite.

        With ``eval_gradient``, also return d/d log θ, θ = (σ_f², l, σ_n²) (R&W Eq. 5.9).
        At the fitted θ without the gradient it is O(n), from the model's own factor.
        """
        n = self.n
        if n == 0:
            return (0.0, np.zeros(3)) if eval_gradient else 0.0
        if theta is None and not eval_gradient and self._factor_is_current():
            return float(-0.5 * self.y_ @ self.alpha_ - np.sum(np.log(np.diag(self.L_))) - 0.5 * n * _LOG_2PI)
        lml, grad, _ = self._objective(self.theta if theta is None else np.asarray(theta, dtype=float), sq_dist(self.X_, self.X_))
        return (lml, grad) if eval_gradient else lml

    def _factor_is_current(self) -> bool:
        """Whether L_ and α were made with the current hyperparameters."""
        return self._factor_theta == (self.signal_var, self.lengthscale, self.noise_var)

    def _objective(self, theta: np.ndarray, D2: np.ndarray, keep_above: float = -np.inf) -> tuple[float, np.ndarray, tuple | None]:
        """The LML and its gradient in log θ: LAPACK called directly, no jitter (a failed
        factorisation is −∞), and the gradient in O(n²) passes besides the inverse. Also returns
        (L, α) if the LML exceeds `keep_above` (else None), for the optimiser.

        With α = K^{-1} y and K = K_f + σ_n² I:
        d/dlog σ_f² = ½ (α^T K_f α − tr(K^{-1} K_f)) = ½ (α^T y − σ_n² α^T α − n + σ_n² tr K^{-1}),
        d/dlog σ_n² = ½ σ_n² (α^T α − tr K^{-1}),
        d/dlog l = ½ (α^T M α − sum(K^{-1} ∘ M)), M = K_f ∘ D² / l².
        """
        sf2, ell, sn2 = np.exp(theta)
        n = D2.shape[0]
        Kf = np.exp(D2 * (-0.5 / (ell * ell)))
        Kf *= sf2
        K = Kf.copy()
        K.flat[:: n + 1] += sn2
        # K = U^T U; K.T is the same symmetric matrix in Fortran order, so LAPACK works in place
        U, info = dpotrf(K.T, lower=0, overwrite_a=1)
        if info != 0:
            return -np.inf, np.zeros(3), None
        alpha, _ = dpotrs(U, self.y_, lower=0)
        lml = -0.5 * float(self.y_ @ alpha) - float(np.sum(np.log(np.diag(U)))) - 0.5 * n * _LOG_2PI
        factor = (U.T.copy(), alpha) if lml > keep_above else None  # potri overwrites U
        Ki, info = dpotri(U, lower=0, overwrite_c=1)  # K^{-1}: upper triangle, zeros below
        if info != 0:
            return -np.inf, np.zeros(3), None
        tr_ki, a_a, a_y = float(np.trace(Ki)), float(alpha @ alpha), float(alpha @ self.y_)
        Kf *= D2  # K_f ∘ D², whose diagonal is 0: sum(K^{-1} ∘ M) is twice the upper triangle's
        grad = np.array(
            [
                0.5 * (a_y - sn2 * a_a - n + sn2 * tr_ki),
                0.5 * (float(alpha @ (Kf @ alpha)) - 2.0 * float(np.vdot(Ki, Kf))) / (ell * ell),
                0.5 * sn2 * (a_a - tr_ki),
            ]
        )
        return lml, grad, factor

    def _optimize(self) -> bool:
        """Maximise the LML over log θ by L-BFGS-B from the current θ (warm start).

        Keeps the previous θ if the optimiser fails or does not improve on it. Returns True if
        it also left the factor at the chosen θ (the best one evaluated, which L-BFGS-B returns),
        so that :meth:`fit` need not factorise again.
        """
        from scipy.optimize import minimize  # lazy: keeps `stmcts --help` fast

        bounds = self.bounds.log_array()
        theta0 = np.clip(self.theta, bounds[:, 0], bounds[:, 1])
        D2 = sq_dist(self.X_, self.X_)  # X is fixed while θ moves
        last: dict = {}  # the latest evaluation: θ, LML, gradient
        best: dict = {"lml": -np.inf}  # the best so far, with its factor

        def evaluate(th: np.ndarray) -> tuple[float, np.ndarray]:
            if "theta" not in last or not np.array_equal(last["theta"], th):
                lml, grad, factor = self._objective(th, D2, keep_above=best["lml"])
                last.update(theta=np.array(th), lml=lml, grad=grad)
                if lml > best["lml"]:
                    best.update(theta=last["theta"], lml=lml, factor=factor)
            return last["lml"], last["grad"]

        def objective(th: np.ndarray) -> tuple[float, np.ndarray]:
            lml, grad = evaluate(th)
            if not np.isfinite(lml):
                return 1e300, np.zeros(3)
            return -lml, -grad

        lml0 = evaluate(theta0)[0]  # L-BFGS-B starts there too: evaluated once
        try:
            res = minimize(objective, theta0, jac=True, method="L-BFGS-B", bounds=bounds)
            ok = bool(np.all(np.isfinite(res.x))) and np.isfinite(res.fun) and -res.fun >= lml0
        except (ValueError, np.linalg.LinAlgError, FloatingPointError):
            ok = False
        self.optimizer_ok_ = ok
        chosen = res.x if ok else theta0
        self.theta = chosen
        if "theta" not in best or not np.array_equal(best["theta"], chosen):
            return False
        self.L_, self.alpha_ = best["factor"]
        self._Linv = None
        self._factor_theta = (self.signal_var, self.lengthscale, self.noise_var)
        return True

    # ---------------------------------------------------------------------------------------
    def predict_mean(self, Xs: np.ndarray) -> np.ndarray:
        """Posterior mean of f at Xs (m, 2), in the units of y (Eq. 1), without the variance."""
        Xs = np.asarray(Xs, dtype=float).reshape(-1, 2)
        return self.kernel(Xs, self.X_) @ self.alpha_ * self.y_scale_ + self.y_mean_

    def predict_mean_grid(self, axis: np.ndarray) -> np.ndarray:
        """:meth:`predict_mean` on the square grid axis × axis, as (ny, nx) [y outer]."""
        return mean_grid(axis, self.X_, self.alpha_, self.lengthscale, self.signal_var * self.y_scale_) + self.y_mean_

    def predict_var_grid(self, axis: np.ndarray) -> np.ndarray:
        """Latent posterior variance on the square grid axis × axis, (ny, nx) [units of y²]."""
        return var_grid(axis, self.X_, self.inverse_factor(), self.lengthscale, self.signal_var) * self.y_scale_**2

    def predict(self, Xs: np.ndarray, full_cov: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Posterior of latent f at Xs (m, 2): mean (m,) and variance (m,) or covariance (m, m).

        In the units of y; no observation noise is added. Variances are clipped at 0.
        """
        Xs = np.asarray(Xs, dtype=float).reshape(-1, 2)
        s2 = self.y_scale_**2
        Ks = self.kernel(self.X_, Xs)  # (n, m)
        mean = Ks.T @ self.alpha_ * self.y_scale_ + self.y_mean_
        V = solve_triangular(self.L_, Ks, lower=True) if self.n else Ks
        if full_cov:
            cov = self.kernel(Xs, Xs) - V.T @ V
            cov = 0.5 * (cov + cov.T)
            d = np.diag_indices_from(cov)
            cov[d] = np.maximum(cov[d], 0.0)
            return mean, cov * s2
        var = self.signal_var - np.einsum("ij,ij->j", V, V)
        return mean, np.maximum(var, 0.0) * s2

    def posterior_cov(self, Xs: np.ndarray, given: np.ndarray | None = None) -> np.ndarray:
        """(m, m) posterior covariance of f at Xs [units of y²], also conditioned on noisy
        observations at the points `given` (k, 2) whose values are not needed (fantasised).
        """
        if given is None or len(given) == 0:
            return self.predict(Xs, full_cov=True)[1]
        given = np.asarray(given, dtype=float).reshape(-1, 2)
        _, joint = self.predict(np.vstack([given, Xs]), full_cov=True)
        k = given.shape[0]
        S_gg = joint[:k, :k] + self.noise_var * self.y_scale_**2 * np.eye(k)
        S_gx = joint[:k, k:]
        Lg = robust_cholesky(S_gg)
        W = solve_triangular(Lg, S_gx, lower=True)
        cov = joint[k:, k:] - W.T @ W
        cov = 0.5 * (cov + cov.T)
        d = np.diag_indices_from(cov)
        cov[d] = np.maximum(cov[d], 0.0)
        return cov


class Posterior:
    """A GP posterior over the plane at one time, as the planners and the metrics query it,
    for models whose data are not a plain spatial GP (transported samples, a space-time kernel).

    With data at points X (n, 2): mean(x) = y_scale · σ_f² Σ_i e(x, X_i) β_i and
    cov(x, x') = k(x, x') − (F k(X, x))^T (F k(X, x')), k the spatial SE kernel, e its
    unit-amplitude version, F (n, n) and β (n,) the model's (for a spatial GP, F = L^{-1} and
    β = α). ``noise_var`` is the noise of a *new* observation (normalised units; no datum's is
    less, which bounds the variance far from the data, :func:`var_grid`), which the
    path-conditioned ARV fantasises. The same attributes and methods as :class:`GaussianProcess`
    where the planners and the mission use them.
    """

    def __init__(self, X: np.ndarray, beta: np.ndarray, F: np.ndarray | CholeskyFactor | InverseFactor, lengthscale: float,
                 signal_var: float, noise_var: float, y_scale: float, lml: float, data_noise: np.ndarray | None = None,
                 y: np.ndarray | None = None):
        self.X_ = np.asarray(X, dtype=float).reshape(-1, 2)
        self.y_obs_ = None if y is None else np.asarray(y, dtype=float)  # (n,) the data's values, units of y
        self.beta_ = np.asarray(beta, dtype=float)
        self._factor = InverseFactor(F) if isinstance(F, np.ndarray) else F
        self.lengthscale, self.signal_var, self.noise_var = float(lengthscale), float(signal_var), float(noise_var)
        self.y_scale_, self.y_mean_ = float(y_scale), 0.0
        self._lml = float(lml)
        self.optimizer_ok_ = True
        self.data_noise_ = data_noise  # (n,) each datum's noise variance (normalised), for the record

    @property
    def n(self) -> int:
        return self.X_.shape[0]

    def inverse_factor(self) -> np.ndarray:
        return self._factor.dense()

    def factor(self) -> CholeskyFactor | InverseFactor:
        return self._factor

    def kernel(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        return se_kernel(A, B, self.lengthscale, self.signal_var)

    def log_marginal_likelihood(self) -> float:
        return self._lml

    def data_max(self) -> float | None:
        """The largest value among the data [units of y]; −inf without data; None when the
        posterior was not given their values."""
        if self.y_obs_ is None:
            return None
        return float(np.max(self.y_obs_)) if self.y_obs_.size else -np.inf

    def predict_mean(self, Xs: np.ndarray) -> np.ndarray:
        Xs = np.asarray(Xs, dtype=float).reshape(-1, 2)
        return self.kernel(Xs, self.X_) @ self.beta_ * self.y_scale_

    def predict_mean_grid(self, axis: np.ndarray) -> np.ndarray:
        return mean_grid(axis, self.X_, self.beta_, self.lengthscale, self.signal_var * self.y_scale_)

    def predict_var_grid(self, axis: np.ndarray) -> np.ndarray:
        return var_grid(axis, self.X_, self._factor, self.lengthscale, self.signal_var,
                        noise_floor=self.noise_var) * self.y_scale_**2

    def predict(self, Xs: np.ndarray, full_cov: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Mean (m,) and latent variance (m,) or covariance (m, m) at Xs (m, 2), units of y."""
        Xs = np.asarray(Xs, dtype=float).reshape(-1, 2)
        V = self._factor.times(self.kernel(self.X_, Xs))
        mean = self.predict_mean(Xs)
        if full_cov:
            cov = self.kernel(Xs, Xs) - V.T @ V
            return mean, 0.5 * (cov + cov.T) * self.y_scale_**2
        return mean, np.maximum(self.signal_var - np.einsum("ij,ij->j", V, V), 0.0) * self.y_scale_**2
