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
from scipy.linalg.blas import dtrmm
from scipy.spatial.distance import cdist
from scipy.linalg.lapack import dpotrf, dpotri, dpotrs, dtrtri

_LOG_2PI = np.log(2.0 * np.pi)
# Relative jitters tried in turn when a Cholesky factorisation fails (times the mean diagonal).
_JITTERS = (0.0, 1e-12, 1e-10, 1e-8, 1e-6, 1e-4)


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


def sq_dist(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(n, m) squared Euclidean distances between rows of A (n, 2) and B (m, 2): (Δx)² + (Δy)²,
    by scipy's C loop (2-7× faster than numpy broadcasting here, and the same bits)."""
    return cdist(A, B, "sqeuclidean")


def se_kernel(A: np.ndarray, B: np.ndarray, lengthscale: float, signal_var: float) -> np.ndarray:
    """k(x, x') = σ_f² exp(−|x − x'|² / (2 l²)), Sec. II-A. In place on the distances: the
    tree search calls it on a few dozen pairs, where every temporary counts."""
    k = sq_dist(A, B)
    k *= -0.5 / (lengthscale * lengthscale)
    np.exp(k, out=k)
    k *= signal_var
    return k


def lower_blocks(n: int, rows, block: int = 128) -> np.ndarray:
    """A symmetric (n, n) matrix in its lower triangle (and the diagonal blocks' upper part),
    zeros above, from rows(r0, r1) = its block [r0:r1, :r1]: what a Cholesky factorisation
    reads, for about half the entries."""
    K = np.zeros((n, n))
    for r0 in range(0, n, block):
        r1 = min(n, r0 + block)
        K[r0:r1, :r1] = rows(r0, r1)
    return K


def se_kernel_lower(X: np.ndarray, lengthscale: float, signal_var: float, block: int = 128) -> np.ndarray:
    """k(X, X) by :func:`lower_blocks`: half the exponentials of :func:`se_kernel`, each entry
    with the same bits as there."""
    return lower_blocks(X.shape[0], lambda r0, r1: se_kernel(X[r0:r1], X[:r1], lengthscale, signal_var), block)


def robust_cholesky(K: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of a symmetric PSD matrix, escalating diagonal jitter on failure."""
    n = K.shape[0]
    if n == 0:
        return np.zeros((0, 0))
    try:  # fast path, no jitter
        L = np.linalg.cholesky(K)
        if np.isfinite(L[-1, -1]):
            return L
    except np.linalg.LinAlgError:
        pass
    scale = max(float(np.mean(np.diag(K))), np.finfo(float).tiny)
    for jitter in _JITTERS[1:]:
        try:
            L = np.linalg.cholesky(K + (jitter * scale) * np.eye(n))
        except np.linalg.LinAlgError:
            continue
        if np.all(np.isfinite(L)):
            return L
    raise np.linalg.LinAlgError("covariance is not positive definite even with jitter")


def axis_kernel(axis: np.ndarray, x: np.ndarray, lengthscale: float) -> np.ndarray:
    """(N, n) exp(−(axis_i − x_j)² / 2l²): one coordinate's factor of the unit SE kernel between
    a grid's axis and n points, in one buffer (c · d² by the same operations as written out)."""
    E = np.subtract.outer(axis, x)
    E *= E
    E *= -0.5 / (lengthscale * lengthscale)
    return np.exp(E, out=E)


def mean_grid(axis: np.ndarray, X: np.ndarray, weights: np.ndarray, lengthscale: float, scale: float) -> np.ndarray:
    """Σ_i scale · exp(−|x − X_i|² / 2l²) · weights_i on the square grid axis × axis, (ny, nx).

    The SE kernel factorises over the coordinates, k = σ_f² e_x e_y, so the n·N² kernel
    evaluations become 2·n·N and one (N, n) @ (n, N) product.
    """
    Ex = axis_kernel(axis, X[:, 0], lengthscale)  # (nx, n)
    Ey = axis_kernel(axis, X[:, 1], lengthscale)  # (ny, n)
    Ey *= scale * weights
    return Ey @ Ex.T


#: From this many samples on, products with the lower-triangular inverse factor go through BLAS's
#: trmm (half the flops of a general product; the last bits differ). Below, a general product, so
#: that the window model's numbers stay as they were.
TRIANGULAR_PRODUCT_MIN_N = 256


def lower_times(F: np.ndarray, B: np.ndarray) -> np.ndarray:
    """F @ B for a lower-triangular F (n, n) and B (n, k): from TRIANGULAR_PRODUCT_MIN_N rows on
    only F's lower triangle is read, so F must be triangular (every factor here is: L^{-1}, or
    L^{-1} with scaled columns)."""
    if F.shape[0] < TRIANGULAR_PRODUCT_MIN_N:
        return F @ B
    # trmm takes Fortran order: F^T is, without a copy, when F is C-ordered
    return dtrmm(1.0, np.asfortranarray(F.T), np.asfortranarray(B), lower=0, trans_a=1)


def _blas_function(name: str, *argtypes):
    """A BLAS routine of SciPy's (scipy.linalg.cython_blas, Fortran's calling convention) as a
    ctypes function: it takes the leading dimension of its matrices, which SciPy's Python
    wrappers do not, so a factor held as a view of a larger buffer is used where it lies."""
    import ctypes

    from scipy.linalg import cython_blas

    capsule = cython_blas.__pyx_capi__[name]
    get_name, get_pointer = ctypes.pythonapi.PyCapsule_GetName, ctypes.pythonapi.PyCapsule_GetPointer
    get_name.restype, get_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    get_pointer.restype, get_pointer.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
    signature = get_name(capsule)
    ints = signature.count(b"int *")
    if not signature.startswith(b"void (char *") or ints != sum(a is ctypes.POINTER(ctypes.c_int) for a in argtypes):
        raise RuntimeError(f"scipy.linalg.cython_blas.{name} has the signature {signature!r}")  # e.g. 64-bit ints
    return ctypes.CFUNCTYPE(None, *argtypes)(get_pointer(capsule, signature))


def _trsm():
    import ctypes

    char, int_, double = ctypes.c_char_p, ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_double)
    return _blas_function("dtrsm", char, char, char, char, int_, int_, double, ctypes.c_void_p, int_, ctypes.c_void_p, int_)


_TRSM: list = []  # [the ctypes dtrsm, or None where SciPy does not export it]


def lower_solve(L: np.ndarray, B: np.ndarray, transpose: bool = False) -> np.ndarray:
    """L^{-1} B (L^{-T} B with `transpose`) for a lower-triangular L (n, n) and B (n, k) or
    (n,), by BLAS's dtrsm on L where it lies: L may be a view of a larger C-ordered buffer (its
    rows' stride is passed as the leading dimension), and only its lower triangle is read. The
    same flops as a product with L^{-1} (:func:`lower_times`), without forming L^{-1}."""
    import ctypes

    B = np.asarray(B, dtype=float)
    vector = B.ndim == 1
    if L.ndim != 2 or L.shape[0] != L.shape[1] or B.ndim not in (1, 2) or B.shape[0] != L.shape[0]:
        raise ValueError(f"lower_solve: L {L.shape} and B {B.shape} do not match")
    n, k = L.shape[0], (1 if vector else B.shape[1])
    if not _TRSM:
        try:
            _TRSM.append(_trsm())
        except Exception:  # noqa: BLE001 - a SciPy without the capsule: a triangular solve, which copies L
            _TRSM.append(None)
    if n == 0 or k == 0:
        return np.zeros(B.shape)
    if _TRSM[0] is None or L.dtype != np.float64 or L.strides[1] != 8 or L.strides[0] % 8 or L.strides[0] < 8 * n:
        return solve_triangular(L, B, lower=True, trans=1 if transpose else 0, check_finite=False)
    out = np.array(B.T if not vector else B, dtype=float, order="C")  # (k, n): B column-major, ldb = n
    one, m_, k_, lda = ctypes.c_double(1.0), ctypes.c_int(n), ctypes.c_int(k), ctypes.c_int(L.strides[0] // 8)
    # L's rows, read column-major with that leading dimension, are L^T (upper): L X = B is op = T
    _TRSM[0](b"L", b"U", b"N" if transpose else b"T", b"N", ctypes.byref(m_), ctypes.byref(k_), ctypes.byref(one),
             L.ctypes.data, ctypes.byref(lda), out.ctypes.data, ctypes.byref(m_))
    return out if vector else out.T


class InverseFactor:
    """F (n, n), lower triangular, held explicitly (a spatial GP's L^{-1}): what the ARV's
    compression and the variances take of a factor (:class:`CholeskyFactor` is the other)."""

    def __init__(self, F: np.ndarray):
        self.F = F

    def times(self, B: np.ndarray) -> np.ndarray:
        """F B for B (n, k)."""
        return lower_times(self.F, B)

    def rows(self, i0: int, B: np.ndarray, top: np.ndarray) -> np.ndarray:
        """Rows i0: of F B, given its rows :i0 (`top`)."""
        return self.F[i0:] @ B

    def signature(self, n: int) -> np.ndarray:
        """What changes if any of the first n rows of F do: its row n − 1 (row i of L^{-1}
        depends on every entry of L above and left of it)."""
        return np.array(self.F[n - 1, :n]) if n else np.zeros(0)

    def dense(self) -> np.ndarray:
        return self.F


class CholeskyFactor:
    """F = L^{-1} diag(w), never formed: products with it are triangular solves with L
    (:func:`lower_solve`), so a model that keeps L needs no inverse. L (n, n) lower triangular,
    possibly a view of its model's buffer; w (n,) column weights or None (all 1)."""

    def __init__(self, L: np.ndarray, w: np.ndarray | None = None):
        self.L, self.w = L, w
        self._dense: np.ndarray | None = None

    def _weighted(self, B: np.ndarray, lo: int = 0) -> np.ndarray:
        """diag(w) B for the rows lo: of B (n, k) or (n,)."""
        if self.w is None:
            return B
        w = self.w[lo : lo + B.shape[0]]
        return w * B if B.ndim == 1 else w[:, None] * B

    def times(self, B: np.ndarray) -> np.ndarray:
        return lower_solve(self.L, self._weighted(B))

    def rows(self, i0: int, B: np.ndarray, top: np.ndarray) -> np.ndarray:
        """Rows i0: of F B, given its rows :i0 (`top`): L[i0:, i0:]^{-1} (w B[i0:] − L[i0:, :i0] top)."""
        L = self.L
        return lower_solve(L[i0:, i0:], self._weighted(B[i0:], i0) - L[i0:, :i0] @ top)

    def signature(self, n: int) -> np.ndarray:
        """L's row n − 1 (which depends on all of K's first n rows) and the first n weights."""
        if not n:
            return np.zeros(0)
        row = np.array(self.L[n - 1, :n])
        return row if self.w is None else np.concatenate([row, self.w[:n]])

    def dense(self) -> np.ndarray:
        """F (n, n), made once when asked for (the exact ARV conditioning of few samples)."""
        if self._dense is None:
            n = self.L.shape[0]
            if n:  # L^{-1} by dtrtri on L^T (n³/3; it leaves the other triangle as it found it)
                inv, info = dtrtri(np.ascontiguousarray(self.L).T, lower=0)
                F = np.tril(inv.T) if info == 0 else lower_solve(self.L, np.eye(n))
                self._dense = F if self.w is None else F * self.w[None, :]
            else:
                self._dense = np.zeros((0, 0))
        return self._dense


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


def grown_rows(L: np.ndarray, Linv: np.ndarray | None, K_on: np.ndarray, K_nn: np.ndarray,
               B: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """The m rows that m new points add to the Cholesky factor of [[K, K_on], [K_on^T, K_nn]],
    from L = chol(K), in O(n² m):

        chol = [[L, 0], [B^T, L_s]],  B = L^{-1} K_on,  L_s = chol(K_nn − B^T B),

    and, if L^{-1} is given, the rows of its inverse [[L^{-1}, 0], [−L_s^{-1} B^T L^{-1}, L_s^{-1}]]:
    ((m, n + m), (m, n + m) or None). K_nn includes the new points' noise; B may be given (as
    L^{-1} K_on, when L is a view that a triangular solve would copy)."""
    n, m = L.shape[0], K_nn.shape[0]
    if B is None:
        B = solve_triangular(L, K_on, lower=True) if n else np.zeros((0, m))  # (n, m)
    Ls = robust_cholesky(K_nn - B.T @ B)
    rows = np.hstack([B.T, Ls])
    if Linv is None:
        return rows, None
    Ls_inv = solve_triangular(Ls, np.eye(m), lower=True)
    return rows, np.hstack([-(Ls_inv @ B.T) @ Linv, Ls_inv])


def grow_factor(L: np.ndarray, Linv: np.ndarray | None, K_on: np.ndarray, K_nn: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """The Cholesky factor of [[K, K_on], [K_on^T, K_nn]] from L = chol(K), and its inverse if
    L^{-1} is given: L grown by :func:`grown_rows`, into new arrays."""
    n, m = L.shape[0], K_nn.shape[0]
    rows, inv_rows = grown_rows(L, Linv, K_on, K_nn)
    out = np.zeros((n + m, n + m))
    out[:n, :n] = L
    out[n:] = rows
    if Linv is None:
        return out, None
    inv = np.zeros((n + m, n + m))
    inv[:n, :n] = Linv
    inv[n:] = inv_rows
    return out, inv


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

    def fit(self, X: np.ndarray, y: np.ndarray, optimize: bool = False) -> "GaussianProcess":
        """Condition on data X (n, 2) [m], y (n,); with ``optimize`` refit θ first (warm start)."""
        X, y = _as_data(X, y)
        self.X_ = X
        self._set_targets(y)
        if not (optimize and self.n > 0 and self._optimize()):
            self._factorise()
        return self

    def update(self, X: np.ndarray, y: np.ndarray) -> "GaussianProcess":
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
