"""The ARV of a primitive given the data and the path above it (Eqs. 2 and 4).

The compiled twins of :class:`stmcts.rewards.PathInformation`: :func:`project` of its
``_project``, :func:`posterior_block` of the Σ(X | P) in ``single``, :func:`arv_of` and
:func:`interest_arv` of ``_arv``, :func:`extend_block` of ``extend`` and :func:`schur_after` of
``arv_after``.

A node's conditioning (:class:`stmcts.rewards.Conditioning`) is the data's, shared, plus one
block of rows per edge on its path: node i stores only its own edge's block,
Hbuf[i, :m_i, :q + a_i] (q data rows' columns, :func:`extend_block`), and its points
Xbuf[i, :m_i]; the whole conditioning is read by walking up the tree (:func:`chain`).
"""

from __future__ import annotations

import math

import numpy as np

from stmcts.planners.core.arrays import filled, floats, scratch
from stmcts.planners.core.geometry import bilinear
from stmcts.planners.core.jit import inline, jit
from stmcts.planners.core.linalg import cho_solve, cholesky, kernel, minus_gram, noisy_solve, tri_inv


@jit
def arv_of(S, m, noise, out_scale, Lw, Xw):
    """tr(S B^{-1} S)/m · out_scale with B = S + σ² I (Eq. 4), ≥ 0 (PathInformation._arv)."""
    noisy_solve(S, m, noise, Lw, Xw)
    total = 0.0
    for i in range(m):
        for j in range(m):
            total += S[i, j] * Xw[i, j]
    arv = total / m * out_scale
    return 0.0 if arv < 0.0 else arv  # max(arv, 0.0), NaN kept as the reference keeps it


@jit
def interest_arv(S, m, noise, out_scale, Lw, Xw, wtable, lo, spacing, n, X):
    """:func:`arv_of` with each point's own reduction (S B^{-1} S)_jj weighted by the interest
    w(x_j), bilinear in `wtable` (PathInformation._arv with weights), ≥ 0."""
    noisy_solve(S, m, noise, Lw, Xw)
    total = 0.0
    for i in range(m):
        r = 0.0
        for j in range(m):
            r += S[i, j] * Xw[j, i]
        total += bilinear(wtable, lo, spacing, n, X[i, 0], X[i, 1]) * r
    arv = total / m * out_scale
    return 0.0 if arv < 0.0 else arv


@jit
def chain(node, parent, cnode, out):
    """Nodes whose edge blocks make up node's conditioning, root side first; returns their count."""
    d = 0
    u = cnode[node]
    while u > 0:
        out[d] = u
        d += 1
        u = cnode[parent[u]] if parent[u] >= 0 else 0
    for i in range(d // 2):
        out[i], out[d - 1 - i] = out[d - 1 - i], out[i]
    return d


@jit
def data_kernel(Pd, axes, X, m, inv2l2, sf2, out):
    """out[:nD, :m] = k(Pd, X); for anchors on a lattice (axes (2, n): Pd[j n + i] = (axes[0, i],
    axes[1, j]), the compressed data) by the kernel's separability, 2n exponentials a point
    instead of n² (the product of two exponentials: equal to the direct form to rounding)."""
    n = axes.shape[1]
    if n == 0:
        kernel(Pd, Pd.shape[0], X, m, inv2l2, sf2, out)
        return
    ex = scratch(n, m)
    ey = scratch(n, m)
    for i in range(n):
        for c in range(m):
            dx = axes[0, i] - X[c, 0]
            dy = axes[1, i] - X[c, 1]
            ex[i, c] = math.exp(-(dx * dx) * inv2l2)
            ey[i, c] = sf2 * math.exp(-(dy * dy) * inv2l2)
    for j in range(n):
        for i in range(n):
            for c in range(m):
                out[j * n + i, c] = ey[j, c] * ex[i, c]


@jit
def project(cond_nodes, nc, m_of, Hbuf, Xbuf, LD, Pd, axes, X, m, inv2l2, sf2, Pp, Kp, VD, VA):
    """V = L_P^{-1} K(P, X) for the conditioning chain: data rows VD[:q, :m] = L_D^{-1} K(D, X)
    and path rows VA[:a, :m] = G VD + H_A K(A, X) (the blocks' layout: :func:`extend_block`);
    returns a (the number of path points)."""
    nD = Pd.shape[0]
    q = LD.shape[0]
    Km = scratch(nD, m)
    data_kernel(Pd, axes, X, m, inv2l2, sf2, Km)
    Vm = LD @ Km  # BLAS: a loop (cheaper to compile by 0.5 s) took 3x as long with compressed data
    for r in range(q):
        for c in range(m):
            VD[r, c] = Vm[r, c]
    a = np.int64(0)
    for b in range(nc):
        u = cond_nodes[b]
        mu = m_of[u]
        for j in range(mu):
            Pp[a + j, 0] = Xbuf[u, j, 0]
            Pp[a + j, 1] = Xbuf[u, j, 1]
        a += mu
    if a == 0:
        return 0
    kernel(Pp, a, X, m, inv2l2, sf2, Kp)
    row = 0
    for b in range(nc):
        u = cond_nodes[b]
        mu = m_of[u]
        cols = row + mu  # path columns of this block
        Hb = Hbuf[u]
        for i in range(mu):  # VA[row + i, c] = Σ_k Hb[i, k] VD[k, c] + Σ_k Hb[i, q + k] Kp[k, c], k in order
            acc = VA[row + i]
            for c in range(m):
                acc[c] = 0.0
            for k in range(q):
                h = Hb[i, k]
                for c in range(m):
                    acc[c] += h * VD[k, c]
            for k in range(cols):
                h = Hb[i, q + k]
                for c in range(m):
                    acc[c] += h * Kp[k, c]
        row += mu
    return a


@jit
def posterior_block(blocks, k, m, VD, q, VA, a, S):
    """S = K(X, X) − VD^T VD − VA^T VA for primitive k's m points (Eq. 2): each entry from
    K(X, X)'s, minus the rows' products in row order."""
    for i in range(m):
        for j in range(m):
            S[i, j] = blocks[k, i, j]
    minus_gram(VD, VD, q, m, m, S)
    minus_gram(VA, VA, a, m, m, S)


@inline
def schur_after(pairs, b, mb, a, m, VDb, VAb, VD, VA, q, npath, Bb, Lw, Xw, C, S):
    """S −= C^T B_b^{-1} C, C = Σ(X_b, X | P) = K(X_b, X) − V_b^T V: primitive a's posterior S
    (m, m) also conditioned on the mb points of primitive b taken just before it, from b's
    factors VDb, VAb and Bb = Σ(X_b | P) + σ² I (PathInformation.arv_after)."""
    for ii in range(mb):
        for cc in range(m):
            C[ii, cc] = pairs[b, ii, a, cc]
    minus_gram(VDb, VD, q, mb, m, C)
    minus_gram(VAb, VA, npath, mb, m, C)
    cholesky(Bb, mb, Lw)
    cho_solve(Lw, mb, C, m, Xw)  # B_b^{-1} C
    for ii in range(m):
        for cc in range(m):
            s = 0.0
            for rr in range(mb):
                s += C[rr, ii] * Xw[rr, cc]
            S[ii, cc] -= s


@inline
def keep_factors(VD, VA, S, q, npath, m, noise, VDb, VAb, Bb):
    """VDb, VAb, Bb = VD, VA, S + σ² I: this primitive's factors, for :func:`schur_after` at the
    next step."""
    for rr in range(q):
        for cc in range(m):
            VDb[rr, cc] = VD[rr, cc]
    for rr in range(npath):
        for cc in range(m):
            VAb[rr, cc] = VA[rr, cc]
    for ii in range(m):
        for cc in range(m):
            Bb[ii, cc] = S[ii, cc]
        Bb[ii, ii] += noise


@jit
def extend_block(S, m, noise, VD, q, VA, npath, chain, nc, m_of, Hbuf, slot, Ls, Lsi, B):
    """Hbuf[slot, :m] = the rows this edge adds to L_P^{-1} (PathInformation.extend),
    [−L_s^{-1} V^T L_P^{-1}, L_s^{-1}] with L_s = chol(S + σ²I), its data part kept in the
    data rows' space: L_P^{-1}'s path rows are [G L_D^{-1}, H_A] and a block stores [G, H_A]
    (q + a columns), so that V^T L_P^{-1}'s data part is (VD^T + VA^T G) L_D^{-1} and the
    projection of the next points needs G VD, not another product with L_D^{-1}."""
    for i in range(m):
        for j in range(m):
            B[i, j] = S[i, j]
        B[i, i] += noise
    cholesky(B, m, Ls)
    tri_inv(Ls, m, Lsi)
    width = q + npath
    VtL = filled(m, width, 0.0)
    for i in range(m):  # data columns: VD^T
        for r in range(q):
            VtL[i, r] = VD[r, i]
    # VA^T [G, H_A], block by block of the chain
    acc = floats(width)
    row = 0
    for b in range(nc):
        u = chain[b]
        mu = m_of[u]
        cols = q + row + mu
        Hb = Hbuf[u]
        for i in range(m):  # VtL[i, c] += Σ_r VA[row + r, i] Hb[r, c], the sum taken first, r in order
            for c in range(cols):
                acc[c] = 0.0
            for r in range(mu):
                v = VA[row + r, i]
                for c in range(cols):
                    acc[c] += v * Hb[r, c]
            for c in range(cols):
                VtL[i, c] += acc[c]
        row += mu
    out = Hbuf[slot]
    for i in range(m):  # out[i, c] = −Σ_k Lsi[i, k] VtL[k, c], k in order
        for c in range(width):
            out[i, c] = 0.0
        for k in range(m):
            v = Lsi[i, k]
            for c in range(width):
                out[i, c] -= v * VtL[k, c]
        for c in range(m):
            out[i, width + c] = Lsi[i, c]


@inline
def cost(m, q, nD, npath):
    """The multiply-adds, to within a small factor, of evaluating one primitive of m points given
    q data rows (nD data points) and npath points of its path (:func:`project`,
    :func:`posterior_block`, :func:`extend_block`): what bounds a chunk of the search."""
    return float(m) * (float(q) * nD + (float(q) + npath) * (npath + m))
