"""The squared-exponential kernel (Sec. II-A) and its separable forms on a square grid.

k(x, x') = σ_f² exp(−|x − x'|² / 2l²) for points x (2,) [m]; the GP (:mod:`stmcts.gp`), the
models and the ARV (:mod:`stmcts.rewards`) build their covariances from these.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist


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
