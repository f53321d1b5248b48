"""Cholesky factors: the robust factorisation, products and solves with a triangular factor
(BLAS through SciPy, called where the factor lies), the factor types the models hand the ARV,
and a factor grown by new rows (Rasmussen & Williams, Alg. 2.1, line 2, grown by blocks).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_triangular
from scipy.linalg.blas import dtrmm
from scipy.linalg.lapack import dtrtri

# Relative jitters tried in turn when a Cholesky factorisation fails (times the mean diagonal).
_JITTERS = (0.0, 1e-12, 1e-10, 1e-8, 1e-6, 1e-4)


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
