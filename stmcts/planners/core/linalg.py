"""The SE kernel and small dense linear algebra (m ≤ a primitive's sample count), written out.

The compiled twins of :func:`stmcts.gp.se_kernel`, :func:`stmcts.gp.robust_cholesky` and the
LAPACK solves of :mod:`stmcts.rewards` (:func:`stmcts.rewards.spd_solve`, ``dtrtri``): the same
algorithms, whose sums run in another order than LAPACK's, so they agree with those to rounding
(the search's tie tolerance keeps that from deciding anything).
"""

from __future__ import annotations

import math

from stmcts.planners.core.arrays import scratch
from stmcts.planners.core.jit import inline, jit


@jit
def kernel(A, na, B, nb, inv2l2, sf2, out):
    """out[:na, :nb] = σ_f² exp(−|A_i − B_j|² / 2l²), inv2l2 = 1 / 2l² (Sec. II-A)."""
    for i in range(na):
        for j in range(nb):
            dx = A[i, 0] - B[j, 0]
            dy = A[i, 1] - B[j, 1]
            out[i, j] = sf2 * math.exp(-(dx * dx + dy * dy) * inv2l2)


@jit
def cholesky(B, m, L):
    """Lower Cholesky factor of B[:m, :m] into L; escalating jitter as robust_cholesky does."""
    scale = 0.0
    for i in range(m):
        scale += B[i, i]
    scale = scale / m if m > 1 else scale
    scale = 1e-300 if scale < 1e-300 else scale
    for jitter in (0.0, 1e-12, 1e-10, 1e-8, 1e-6, 1e-4):
        ok = True
        for i in range(m):
            for j in range(i + 1):
                s = B[i, j] + (jitter * scale if i == j else 0.0)
                for k in range(j):
                    s -= L[i, k] * L[j, k]
                if i == j:
                    if not (s > 0.0):
                        ok = False
                        break
                    L[i, i] = math.sqrt(s)
                else:
                    L[i, j] = s / L[j, j]
            if not ok:
                break
        if ok:
            for i in range(m):
                for j in range(i + 1, m):
                    L[i, j] = 0.0
            return True
    return False


@jit
def cho_solve(L, m, S, ncols, out):
    """out[:m, :ncols] = (L L^T)^{-1} S[:m, :ncols]."""
    for c in range(ncols):
        for i in range(m):
            s = S[i, c]
            for k in range(i):
                s -= L[i, k] * out[k, c]
            out[i, c] = s / L[i, i]
        for i in range(m - 1, -1, -1):
            s = out[i, c]
            for k in range(i + 1, m):
                s -= L[k, i] * out[k, c]
            out[i, c] = s / L[i, i]


@jit
def tri_inv(L, m, out):
    """out[:m, :m] = L^{-1} for lower-triangular L."""
    for j in range(m):
        for i in range(m):
            out[i, j] = 0.0
        out[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, m):
            s = 0.0
            for k in range(j, i):
                s -= L[i, k] * out[k, j]
            out[i, j] = s / L[i, i]


@inline
def noisy_solve(S, m, noise, Lw, Xw):
    """Xw = B^{-1} S with B = S + σ² I (Lw: B's factor)."""
    B = scratch(m, m)
    for i in range(m):
        for j in range(m):
            B[i, j] = S[i, j]
        B[i, i] += noise
    cholesky(B, m, Lw)
    cho_solve(Lw, m, S, m, Xw)


@jit
def minus_gram(U, V, rows, mu, mv, out):
    """out[:mu, :mv] −= U[:rows, :mu]^T V[:rows, :mv], row by row (rows of U and V contiguous)."""
    for r in range(rows):
        for i in range(mu):
            u = U[r, i]
            for j in range(mv):
                out[i, j] -= u * V[r, j]
