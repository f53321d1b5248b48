"""The compiled search: :func:`stmcts.planners.search.search` on a :class:`PathProblem`, in Numba.

The Python search is the reference and the generic path (any :class:`Problem`, a user's
planner); this module runs the same algorithm for the informative-path-planning problem of one
decision with the tree in preallocated arrays, in the style of mctx. It draws from the planner's
``numpy.random.Generator`` exactly as the reference does (Numba implements NumPy's algorithms
for ``integers``, and :func:`_shuffle` draws as ``permutation`` does), so with the same rng the two make the same decisions;
their arithmetic differs in the last bits (Cholesky factors and solves written out here instead
of LAPACK's), and the search's tie tolerance keeps that from deciding anything (tested on the
benchmark's decisions and on whole missions).

Layout of the tree (node 0 is the root, one node per iteration):

* statistics: parent, depth, visits, action, returns (N, D), edge rewards (N, D), the expanded
  children in action order (N, K) and the untried valid actions (N, K, popped from the end);
* the robot's pose per node (N, 3);
* the ARV conditioning of a node is the data's (shared) plus one block of rows per edge on its
  path (Conditioning in :mod:`stmcts.rewards`): node i stores only its own edge's block,
  Hbuf[i, :m_i, :q + a_i] (q data rows' columns, :func:`_extend_block`) and its points Xbuf[i, :m_i]; the full conditioning is read by
  walking up the tree.

The phases: :func:`_new_tree` and :func:`_root`, then :func:`_iterate` chunk by chunk, then
:func:`_final_action`. :func:`search_core` is a generator that yields between the chunks, so a
decision of any length gives control back to Python (where a signal lands) every tenth of a
second or so, and keeps its tree in between.

The compile takes about 9 s once, on two cores (:func:`warm_up`; the comment above ``_jit`` says
what it cost before; about 45% more since the search runs in chunks, docs/speed.md), and is
cached on disk (Numba's ``cache=True``); later imports load it in under a second.
"""

from __future__ import annotations

import math
import os
from contextlib import contextmanager

import numpy as np
from numba import njit
from numba.np.random.random_methods import buffered_bounded_lemire_uint32, random_interval  # what Generator.integers, shuffle draw with

DEPTH0 = 4  # edges of conditioning reserved per node at first (trees of the paper's budget are 3-5 deep);
# widened (doubled) when a tree goes deeper
# Selection rules and final rules, as small integers.
UCB1, PARETO_UCB = 0, 1
FINAL_FRONT, FINAL_MOST_VISITED, FINAL_BEST_MEAN = 0, 1, 2
NAN = np.nan
ZERO = np.int64(0)
# Every function of the core: cached on disk; divisions without Python's zero-division checks
# (no denominator here can be zero); the helpers without the wrappers that would make them
# callable from Python. For the compile's sake (19 -> 11 s, docs/speed.md) the core also copies
# with loops rather than slice assignments (each kind of which compiles Numba's broadcasting,
# ~2 s), passes np.int64(0), not 0, for a counter (a literal argument compiles the callee a second
# time), allocates through one helper per kind of array and calls no NumPy function or builtin
# that Numba implements as an overload (each compiled again at every call site) but the data
# product's BLAS, and inlines the rollout, its one call site.
_jit = njit(cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)
_inline = njit(inline="always", cache=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)  # one call site
_entry = njit(cache=True, error_model="numpy", no_cfunc_wrapper=True)

#: LLVM's optimisation level while the core compiles, unless NUMBA_OPT is set: at -O2 the compile
#: is about 1.5 s shorter than at Numba's default -O3, a decision 1-3% slower (docs/speed.md).
#: Without fast-math LLVM keeps IEEE arithmetic at every level: the same bits, checked on whole
#: missions.
COMPILE_OPT = 2


@contextmanager
def _compiling():
    """numba.config.OPT = COMPILE_OPT inside (Numba reads it for each pass manager it builds, so
    a compile inside uses it; a load from the cache is unaffected), restored after."""
    from numba.core import config

    if "NUMBA_OPT" in os.environ:
        yield
        return
    previous = config.OPT
    config.OPT = type(previous)(COMPILE_OPT)
    try:
        yield
    finally:
        config.OPT = previous


@_jit
def _shuffle(rng, a, n):
    """In place, as ``rng.shuffle(a[:n])`` does for a 1-D array (NumPy's and Numba's Fisher–Yates
    with the same draws), without compiling Numba's n-dimensional shuffle (13 s)."""
    for i in range(n - 1, 0, -1):
        j = np.int64(random_interval(rng.bit_generator, i))
        if i != j:
            t = a[i]
            a[i] = a[j]
            a[j] = t


# Every array comes from one of these (one call site of np.empty per kind): Numba compiles an
# overload such as np.zeros, np.full or Generator.integers again at each call site, ~0.1 s each.


@_jit
def _ints(n, value):
    out = np.empty(n, np.int64)
    for i in range(n):
        out[i] = value
    return out


@_jit
def _int_table(a, b):
    out = np.empty((a, b), np.int64)
    for i in range(a):
        for j in range(b):
            out[i, j] = 0
    return out


@_jit
def _flags(n):
    out = np.empty(n, np.bool_)
    for i in range(n):
        out[i] = False
    return out


@_jit
def _floats(n):
    return np.empty(n)


@_jit
def _table(a, b, value):
    out = np.empty((a, b))
    for i in range(a):
        for j in range(b):
            out[i, j] = value
    return out


@_jit
def _scratch(a, b):
    """Uninitialised (a, b): for an array written in full before it is read."""
    return np.empty((a, b))


@_jit
def _cube(a, b, c):
    return np.empty((a, b, c))


@_jit
def _draw(rng, n):
    """rng.integers(0, n) for 1 <= n < 2**32, as NumPy draws it (no draw for n = 1; else Lemire's
    bounded 32-bit method), without compiling Numba's Generator.integers (0.6 s)."""
    if n <= 1:
        return np.int64(0)
    return np.int64(buffered_bounded_lemire_uint32(rng.bit_generator, np.int64(n - 1)))


# ---------------------------------------------------------------------------------------------
# Geometry and fields
# ---------------------------------------------------------------------------------------------


@_jit
def _place(local, count, pose, out):
    """World points of one primitive (local (M, 2) robot frame, first `count`) at pose -> out."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    for j in range(count):
        x, y = local[j, 0], local[j, 1]
        out[j, 0] = x * c - y * s + pose[0]
        out[j, 1] = x * s + y * c + pose[1]


@_jit
def _end_pose(ends, k, pose, out):
    x, y, th = pose[0], pose[1], pose[2]
    dx, dy, dth = ends[k, 0], ends[k, 1], ends[k, 2]
    c, s = math.cos(th), math.sin(th)
    out[0] = x + c * dx - s * dy
    out[1] = y + s * dx + c * dy
    h = (th + dth + math.pi) % (2 * math.pi) - math.pi
    out[2] = h


@_jit
def _nonzero(valid, out):
    """The indices of valid's True entries into out (np.flatnonzero); returns their count."""
    n = 0
    for k in range(valid.size):
        if valid[k]:
            out[n] = k
            n += 1
    return n


@_jit
def _valid(local, counts, pose, lo, hi, reach, out, scratch):
    """Validity (K,) of every primitive at pose; True for all when pose is reach from the edges."""
    K = counts.shape[0]
    r = reach + 1e-9
    if lo + r <= pose[0] <= hi - r and lo + r <= pose[1] <= hi - r:
        for k in range(K):
            out[k] = True
        return True
    for k in range(K):
        _place(local[k], counts[k], pose, scratch)
        ok = True
        for j in range(counts[k]):
            if not (lo <= scratch[j, 0] <= hi and lo <= scratch[j, 1] <= hi):
                ok = False
                break
        out[k] = ok
    return False


@_inline
def _bilinear(table, lo, spacing, n, x, y):
    """The tabulated bilinear interpolant (stmcts.world.grid.Bilinear) at the point (x, y)."""
    u = (x - lo) / spacing
    v = (y - lo) / spacing
    u = 0.0 if u < 0.0 else (n - 1.0 if u > n - 1.0 else u)  # (no min/max/int: each compiles)
    v = 0.0 if v < 0.0 else (n - 1.0 if v > n - 1.0 else v)
    i0 = np.int64(u)
    j0 = np.int64(v)
    i0 = n - 2 if i0 > n - 2 else i0
    j0 = n - 2 if j0 > n - 2 else j0
    fu, fv = u - i0, v - j0
    c = j0 * (n - 1) + i0
    return table[c, 0] + table[c, 1] * fu + table[c, 2] * fv + table[c, 3] * fu * fv


@_jit
def _hotspot_mean(table, lo, spacing, n, X, m):
    """Mean over points X[:m] of the tabulated bilinear interpolant (Bilinear.mean)."""
    total = 0.0
    for j in range(m):
        total += _bilinear(table, lo, spacing, n, X[j, 0], X[j, 1])
    return total / m


@_jit
def _kernel(A, na, B, nb, inv2l2, sf2, out):
    """out[:na, :nb] = σ_f² exp(−|A_i − B_j|² / 2l²)."""
    for i in range(na):
        for j in range(nb):
            dx = A[i, 0] - B[j, 0]
            dy = A[i, 1] - B[j, 1]
            out[i, j] = sf2 * math.exp(-(dx * dx + dy * dy) * inv2l2)


# ---------------------------------------------------------------------------------------------
# Small dense linear algebra (m ≤ a primitive's sample count)
# ---------------------------------------------------------------------------------------------


@_jit
def _cholesky(B, m, L):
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


@_jit
def _cho_solve(L, m, S, ncols, out):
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


@_jit
def _tri_inv(L, m, out):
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


@_inline
def _noisy_solve(S, m, noise, Lw, Xw):
    """Xw = B^{-1} S with B = S + σ² I (Lw: B's factor)."""
    B = _scratch(m, m)
    for i in range(m):
        for j in range(m):
            B[i, j] = S[i, j]
        B[i, i] += noise
    _cholesky(B, m, Lw)
    _cho_solve(Lw, m, S, m, Xw)


@_jit
def _arv_of(S, m, noise, out_scale, Lw, Xw):
    """tr(S B^{-1} S)/m · out_scale with B = S + σ² I (Eq. 4), ≥ 0 (PathInformation._arv)."""
    _noisy_solve(S, m, noise, Lw, Xw)
    total = 0.0
    for i in range(m):
        for j in range(m):
            total += S[i, j] * Xw[i, j]
    arv = total / m * out_scale
    return 0.0 if arv < 0.0 else arv  # max(arv, 0.0), NaN kept as the reference keeps it


@_jit
def _interest_arv(S, m, noise, out_scale, Lw, Xw, wtable, lo, spacing, n, X):
    """:func:`_arv_of` with each point's own reduction (S B^{-1} S)_jj weighted by the interest
    w(x_j), bilinear in `wtable` (PathInformation._arv with weights), ≥ 0."""
    _noisy_solve(S, m, noise, Lw, Xw)
    total = 0.0
    for i in range(m):
        r = 0.0
        for j in range(m):
            r += S[i, j] * Xw[j, i]
        total += _bilinear(wtable, lo, spacing, n, X[i, 0], X[i, 1]) * r
    arv = total / m * out_scale
    return 0.0 if arv < 0.0 else arv


# ---------------------------------------------------------------------------------------------
# The ARV conditioning along the tree
# ---------------------------------------------------------------------------------------------


@_jit
def _chain(node, parent, cnode, out):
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


@_jit
def _data_kernel(Pd, axes, X, m, inv2l2, sf2, out):
    """out[:nD, :m] = k(Pd, X); for anchors on a lattice (axes (2, n): Pd[j n + i] = (axes[0, i],
    axes[1, j]), the compressed data) by the kernel's separability, 2n exponentials a point
    instead of n² (the product of two exponentials: equal to the direct form to rounding)."""
    n = axes.shape[1]
    if n == 0:
        _kernel(Pd, Pd.shape[0], X, m, inv2l2, sf2, out)
        return
    ex = _scratch(n, m)
    ey = _scratch(n, m)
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


@_jit
def _project(cond_nodes, nc, m_of, Hbuf, Xbuf, LD, Pd, axes, X, m, inv2l2, sf2, Pp, Kp, VD, VA):
    """V = L_P^{-1} K(P, X) for the conditioning chain: data rows VD[:q, :m] = L_D^{-1} K(D, X)
    and path rows VA[:a, :m] = G VD + H_A K(A, X) (the blocks' layout: :func:`_extend_block`);
    returns a (the number of path points)."""
    nD = Pd.shape[0]
    q = LD.shape[0]
    Km = _scratch(nD, m)
    _data_kernel(Pd, axes, X, m, inv2l2, sf2, Km)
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
    _kernel(Pp, a, X, m, inv2l2, sf2, Kp)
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


@_jit
def _posterior_block(blocks, k, m, VD, q, VA, a, S):
    """S = K(X, X) − VD^T VD − VA^T VA for primitive k's m points (Eq. 2): each entry from
    K(X, X)'s, minus the rows' products in row order."""
    for i in range(m):
        for j in range(m):
            S[i, j] = blocks[k, i, j]
    _minus_gram(VD, VD, q, m, m, S)
    _minus_gram(VA, VA, a, m, m, S)


@_jit
def _minus_gram(U, V, rows, mu, mv, out):
    """out[:mu, :mv] −= U[:rows, :mu]^T V[:rows, :mv], row by row (rows of U and V contiguous)."""
    for r in range(rows):
        for i in range(mu):
            u = U[r, i]
            for j in range(mv):
                out[i, j] -= u * V[r, j]


# ---------------------------------------------------------------------------------------------
# Selection, fronts, ties
# ---------------------------------------------------------------------------------------------


@_jit
def _snap(U, n, D, tol, out):
    """stmcts.pareto.snap_ties for n rows of U (n, D) into out."""
    for d in range(D):
        order = _ints(n, ZERO)
        cnt = 0
        for i in range(n):
            if U[i, d] == U[i, d]:
                order[cnt] = i
                cnt += 1
            out[i, d] = U[i, d]
        # stable insertion sort by value
        for i in range(1, cnt):
            x = order[i]
            j = i - 1
            while j >= 0 and U[order[j], d] > U[x, d]:
                order[j + 1] = order[j]
                j -= 1
            order[j + 1] = x
        start = 0.0
        have = False
        for t in range(cnt):
            i = order[t]
            v = U[i, d]
            if (not have) or v - start > tol:
                start = v
                have = True
            out[i, d] = start


@_jit
def _front2(U, n, keep):
    """Sorted indices of the non-dominated rows of U (n, 2), ties all kept (pareto._sweep_2d);
    NaN rows dropped. Returns the count written into keep."""
    order = _ints(n, ZERO)
    cnt = 0
    for i in range(n):
        if U[i, 0] == U[i, 0] and U[i, 1] == U[i, 1]:
            order[cnt] = i
            cnt += 1
    if cnt == 0:
        return 0
    # stable sort by (−u0, −u1)
    for i in range(1, cnt):
        x = order[i]
        j = i - 1
        while j >= 0 and (U[order[j], 0] < U[x, 0] or (U[order[j], 0] == U[x, 0] and U[order[j], 1] < U[x, 1])):
            order[j + 1] = order[j]
            j -= 1
        order[j + 1] = x
    first = order[0]
    nk = 1
    keep[0] = first
    best2, best1 = U[first, 1], U[first, 0]
    for t in range(1, cnt):
        i = order[t]
        u1, u2 = U[i, 0], U[i, 1]
        if u2 > best2:
            keep[nk] = i
            nk += 1
            best2, best1 = u2, u1
        elif u2 == best2 and not (best1 > u1):
            keep[nk] = i
            nk += 1
    for i in range(1, nk):  # ascending (insertion sort: cheaper to compile than ndarray.sort)
        x = keep[i]
        j = i - 1
        while j >= 0 and keep[j] > x:
            keep[j + 1] = keep[j]
            j -= 1
        keep[j + 1] = x
    return nk


@_jit
def _top(u, n, tol, keep):
    top = -np.inf
    for i in range(n):
        if u[i] > top:
            top = u[i]
    nk = 0
    for i in range(n):
        if u[i] >= top - tol:
            keep[nk] = i
            nk += 1
    return nk


@_jit
def _spans(lo, hi, edges, depth, D, tol, floor, out_lo, out_span):
    for i in range(D):
        l, h = lo[depth, i], hi[depth, i]
        s = h - l
        if tol > 0.0:
            t = tol * (abs(h) if abs(h) > abs(l) else abs(l))  # as max(|l|, |h|)
            s = t if t > s else s
        if floor[i] > 0.0:
            t = floor[i] * edges[depth]
            s = t if t > s else s
        out_lo[i] = l
        out_span[i] = s


@_jit
def _scaled_means(kids, nk, returns, visits, D, lo_d, span, out):
    for t in range(nk):
        c = kids[t]
        n = float(visits[c])
        for i in range(D):
            s = span[i]
            out[t, i] = (returns[c, i] / n - lo_d[i]) / s if s > 0 else 0.0


# ---------------------------------------------------------------------------------------------
# The search
# ---------------------------------------------------------------------------------------------


@_inline
def _rollout(rng, node, rd, D, G, N, path, lib, data, hot, scratch):
    """`rd` random valid primitives from node, their rewards added into G (PathProblem.rollout,
    the same draws); returns whether a point fell outside the anchors' box, and the rollout's
    work (:func:`_work`)."""
    poses, parent, cnode, m_of, Hbuf, Xbuf = path
    local, counts, ends, lo, hi, reach, def_box, box = lib
    LD, Pd, axes, inv2l2, sf2, condition_on_path, blocks, pairs, noise, out_scale = data
    table, tlo, tspacing, tn, wtable, weighted = hot
    valid, acts, place_scratch, X2, chain, Pp, Kp, VD, VA, VDb, VAb, Bb, S, Lw, Xw, C, Ls, Lsi, B, next_pose = scratch
    q = LD.shape[0]
    nD = Pd.shape[0]
    outside = False
    spent = 0.0
    cur = N  # scratch slot for the rollout's states
    for i in range(3):
        poses[cur, i] = poses[node, i]
    parent[cur] = node
    cnode[cur] = cnode[node]
    m_of[cur] = 0
    state_cond = cur  # the conditioning chain of the rollout state: via cnode
    b = -1
    mb = np.int64(0)
    for j in range(rd):
        _valid(local, counts, poses[cur], lo, hi, reach, valid, place_scratch)
        na = _nonzero(valid, acts)
        if na == 0:
            break
        a = acts[_draw(rng, na)]
        m = counts[a]
        _place(local[a], m, poses[cur], X2)
        if def_box:
            for jj in range(m):
                if abs(X2[jj, 0] - box[0]) > box[2] or abs(X2[jj, 1] - box[1]) > box[2]:
                    outside = True
        nc = _chain(state_cond, parent, cnode, chain)
        npath = _project(chain, nc, m_of, Hbuf, Xbuf, LD, Pd, axes, X2, m, inv2l2, sf2, Pp, Kp, VD, VA)
        spent += _work(m, q, nD, npath)
        after_b = j > 0 and j + 1 == rd and condition_on_path  # the last step: after b, by one Schur complement
        _posterior_block(blocks, a, m, VD, q, VA, npath, S)
        if after_b:
            for ii in range(mb):
                for cc in range(m):
                    C[ii, cc] = pairs[b, ii, a, cc]
            _minus_gram(VDb, VD, q, mb, m, C)
            _minus_gram(VAb, VA, npath, mb, m, C)
            _cholesky(Bb, mb, Lw)
            _cho_solve(Lw, mb, C, m, Xw)  # B_b^{-1} C
            for ii in range(m):
                for cc in range(m):
                    s = 0.0
                    for rr in range(mb):
                        s += C[rr, ii] * Xw[rr, cc]
                    S[ii, cc] -= s
        if weighted:
            arv = _interest_arv(S, m, noise, out_scale, Lw, Xw, wtable, tlo, tspacing, tn, X2)
        else:
            arv = _arv_of(S, m, noise, out_scale, Lw, Xw)
        if not after_b:  # keep this primitive's factors for the next step's Schur complement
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
        if D == 2:
            G[0] += _hotspot_mean(table, tlo, tspacing, tn, X2, m)
            G[1] += arv
        else:
            G[0] += arv
        if j + 1 < rd:
            _end_pose(ends, a, poses[cur], next_pose)
            nxt = cur + 1
            for i in range(3):
                poses[nxt, i] = next_pose[i]
            parent[nxt] = state_cond
            if condition_on_path and j + 2 < rd:  # the next step is not the last: extend
                _extend_block(S, m, noise, VD, q, VA, npath, chain, nc, m_of, Hbuf, nxt, Ls, Lsi, B)
                for jj in range(m):
                    Xbuf[nxt, jj, 0] = X2[jj, 0]
                    Xbuf[nxt, jj, 1] = X2[jj, 1]
                m_of[nxt] = m
                cnode[nxt] = nxt
            else:
                cnode[nxt] = cnode[state_cond]
                m_of[nxt] = 0
            state_cond = nxt
            cur = nxt
            b, mb = a, m
    return outside, spent


@_inline
def _work(m, q, nD, npath):
    """The multiply-adds, to within a small factor, of evaluating one primitive of m points given
    q data rows (nD data points) and npath points of its path (:func:`_project`,
    :func:`_posterior_block`, :func:`_extend_block`): what bounds a chunk of the search."""
    return float(m) * (float(q) * nD + (float(q) + npath) * (npath + m))


@_jit
def _new_tree(iterations, rollout_depth, horizon, K, M, q, D):
    """The tree's arrays (node 0 the root; the module docstring), the widenable conditioning
    blocks Hbuf, and the work arrays of one decision."""
    N = iterations + 1
    dmax = iterations + 1 + rollout_depth if horizon <= 0 else horizon
    rmax = rollout_depth if rollout_depth > horizon else horizon  # the longest rollout
    rmax = rmax if rmax > 1 else 1
    NN = N + rmax + 1
    amax = M * (dmax + rmax + 2)
    parent = _ints(NN, np.int64(-1))
    depth = _ints(NN, ZERO)
    visits = _ints(NN, ZERO)
    action = _ints(NN, np.int64(-1))
    cnode = _ints(NN, ZERO)  # the node whose chain is this node's conditioning (0: none)
    m_of = _ints(NN, ZERO)
    returns = _table(N, D, 0.0)
    edge = _table(N, D, 0.0)
    kids = _int_table(N, K)
    nkids = _ints(N, ZERO)
    untried = _int_table(N, K)
    nuntried = _ints(N, ZERO)
    has_valid = _flags(N)
    poses = _table(NN, np.int64(3), 0.0)
    Hbuf = _cube(NN, M, q + M * ((dmax if dmax < DEPTH0 else DEPTH0) + rmax + 2))  # widened as the tree deepens
    Xbuf = _cube(NN, M, np.int64(2))
    lo_d = _table(dmax + 2, D, np.inf)
    hi_d = _table(dmax + 2, D, -np.inf)
    edges = _ints(dmax + 2, ZERO)
    tree = (parent, depth, visits, action, cnode, m_of, returns, edge, kids, nkids, untried, nuntried, has_valid,
            poses, Xbuf, lo_d, hi_d, edges)
    work = (
        _flags(K),  # valid
        _ints(K, ZERO),  # acts
        _table(M, np.int64(2), 0.0),  # place_scratch
        _table(M, np.int64(2), 0.0),  # X
        _table(M, np.int64(2), 0.0),  # X2
        _table(amax, np.int64(2), 0.0),  # Pp
        _table(amax, M, 0.0),  # Kp
        _table(q, M, 0.0),  # VD
        _table(amax, M, 0.0),  # VA
        _table(q, M, 0.0),  # VDb
        _table(amax, M, 0.0),  # VAb
        _table(M, M, 0.0),  # Bb
        _table(M, M, 0.0),  # S
        _table(M, M, 0.0),  # B
        _table(M, M, 0.0),  # Lw
        _table(M, M, 0.0),  # Xw
        _table(M, M, 0.0),  # Ls
        _table(M, M, 0.0),  # Lsi
        _table(M, M, 0.0),  # C
        _ints(dmax + rmax + 4, ZERO),  # chain
        _floats(D),  # G
        _ints(K, ZERO),  # keep
        _table(K, D, 0.0),  # U
        _table(K, D, 0.0),  # Us
        _floats(K),  # u1
        _floats(D),  # lo_tmp
        _floats(D),  # span_tmp
        _floats(np.int64(3)),  # next_pose
    )
    return tree, Hbuf, work


@_jit
def _root(rng, pose0, horizon, lib, tree, work):
    """Node 0 at pose0, its valid primitives shuffled as rng.permutation shuffles them."""
    local, counts, ends, lo, hi, reach, def_box, box = lib
    parent, depth, visits, action, cnode, m_of, returns, edge, kids, nkids, untried, nuntried, has_valid, \
        poses, Xbuf, lo_d, hi_d, edges = tree
    valid, acts, place_scratch = work[0], work[1], work[2]
    for i in range(3):
        poses[0, i] = pose0[i]
    _valid(local, counts, pose0, lo, hi, reach, valid, place_scratch)
    na = _nonzero(valid, acts)
    has_valid[0] = na > 0 and horizon != 0
    if horizon != 0:
        _shuffle(rng, acts, na)  # = rng.permutation(acts)
        nuntried[0] = na
        for t in range(na):
            untried[0, t] = acts[t]


@_jit
def _iterate(rng, settings, lib, data, hot, tree, Hbuf, work, counters, chunk, chunk_work):
    """Iterations of the search (selection, expansion, simulation, backpropagation) until all
    are done, or `chunk` of them, or once they have done `chunk_work` (:func:`_work`).
    counters = [iterations done, nodes, max depth, outside] is read and left updated; returns
    Hbuf (widened if the tree went deeper)."""
    iterations, rollout_depth, selection, final, exploration, horizon, tol, floor, D = settings
    local, counts, ends, lo, hi, reach, def_box, box = lib
    LD, Pd, axes, inv2l2, sf2, condition_on_path, blocks, pairs, noise, out_scale = data
    table, tlo, tspacing, tn, wtable, weighted = hot
    parent, depth, visits, action, cnode, m_of, returns, edge, kids, nkids, untried, nuntried, has_valid, \
        poses, Xbuf, lo_d, hi_d, edges = tree
    valid, acts, place_scratch, X, X2, Pp, Kp, VD, VA, VDb, VAb, Bb, S, B, Lw, Xw, Ls, Lsi, C, chain, G, keep, \
        U, Us, u1, lo_tmp, span_tmp, next_pose = work
    M = local.shape[1]
    N = iterations + 1
    q = LD.shape[0]
    nD = Pd.shape[0]
    rmax = rollout_depth if rollout_depth > horizon else horizon  # the longest rollout
    rmax = rmax if rmax > 1 else 1
    done = counters[0]
    n_nodes = counters[1]
    max_depth = counters[2]
    outside = counters[3] != 0
    stop = done + chunk if done + chunk < iterations else iterations
    spent = 0.0

    while done < stop and spent < chunk_work:
        # 1. selection
        node = 0
        while nuntried[node] == 0 and has_valid[node]:
            nk = nkids[node]
            d = depth[node] + 1
            _spans(lo_d, hi_d, edges, d, D, tol, floor, lo_tmp, span_tmp)
            _scaled_means(kids[node], nk, returns, visits, D, lo_tmp, span_tmp, U)
            ln_n = math.log(float(visits[node]) if visits[node] > 1 else 1.0)
            if selection == UCB1:
                for t in range(nk):
                    u1[t] = U[t, 0] + exploration * math.sqrt(2.0 * ln_n / visits[kids[node, t]])
                nb = _top(u1, nk, tol, keep)
            else:
                num = 4.0 * ln_n + math.log(D)
                for t in range(nk):
                    b = math.sqrt(num / (2.0 * visits[kids[node, t]]))
                    for i in range(D):
                        U[t, i] += b
                if tol > 0.0:
                    _snap(U, nk, D, tol, Us)
                    nb = _front2(Us, nk, keep)
                else:
                    nb = _front2(U, nk, keep)
            pick = keep[_draw(rng, nb)] if nb > 1 else keep[0]
            node = kids[node, pick]
        # the conditioning rows of the child and of its rollout's states must fit
        need = q + M * (depth[node] + rmax + 3)
        if need > Hbuf.shape[2]:
            wider = q + 2 * (Hbuf.shape[2] - q)
            Hbuf = _widen(Hbuf, need if need > wider else wider)
        # 2. expansion
        if nuntried[node] > 0:
            nuntried[node] -= 1
            a = untried[node, nuntried[node]]
            m = counts[a]
            _place(local[a], m, poses[node], X)
            if def_box:
                for j in range(m):
                    if abs(X[j, 0] - box[0]) > box[2] or abs(X[j, 1] - box[1]) > box[2]:
                        outside = True
            nc = _chain(node, parent, cnode, chain)
            npath = _project(chain, nc, m_of, Hbuf, Xbuf, LD, Pd, axes, X, m, inv2l2, sf2, Pp, Kp, VD, VA)
            spent += _work(m, q, nD, npath)
            _posterior_block(blocks, a, m, VD, q, VA, npath, S)
            if weighted:
                arv = _interest_arv(S, m, noise, out_scale, Lw, Xw, wtable, tlo, tspacing, tn, X)
            else:
                arv = _arv_of(S, m, noise, out_scale, Lw, Xw)
            child = n_nodes
            n_nodes += 1
            parent[child] = node
            depth[child] = depth[node] + 1
            action[child] = a
            if D == 2:
                edge[child, 0] = _hotspot_mean(table, tlo, tspacing, tn, X, m)
                edge[child, 1] = arv
            else:
                edge[child, 0] = arv
            _end_pose(ends, a, poses[node], next_pose)
            for i in range(3):
                poses[child, i] = next_pose[i]
            # the child's conditioning: the parent's plus this edge's block (extend)
            if condition_on_path:
                _extend_block(S, m, noise, VD, q, VA, npath, chain, nc, m_of, Hbuf, child, Ls, Lsi, B)
                for j in range(m):
                    Xbuf[child, j, 0] = X[j, 0]
                    Xbuf[child, j, 1] = X[j, 1]
                m_of[child] = m
                cnode[child] = child
            else:
                cnode[child] = 0
            # sorted insert into the parent's children
            nk = nkids[node]
            pos = nk
            while pos > 0 and action[kids[node, pos - 1]] > a:
                kids[node, pos] = kids[node, pos - 1]
                pos -= 1
            kids[node, pos] = child
            nkids[node] = nk + 1
            leaf = horizon > 0 and depth[child] >= horizon
            _valid(local, counts, next_pose, lo, hi, reach, valid, place_scratch)
            na = _nonzero(valid, acts)
            has_valid[child] = na > 0 and not leaf
            if not leaf:
                _shuffle(rng, acts, na)
                nuntried[child] = na
                for t in range(na):
                    untried[child, t] = acts[t]
            node = child
        if depth[node] > max_depth:
            max_depth = depth[node]
        # 3. simulation
        rd = rollout_depth if horizon <= 0 else (horizon - depth[node] if horizon > depth[node] else 0)
        for i in range(D):
            G[i] = 0.0
        if rd > 0:
            scratch = (valid, acts, place_scratch, X2, chain, Pp, Kp, VD, VA, VDb, VAb, Bb, S, Lw, Xw, C, Ls, Lsi, B, next_pose)
            path = (poses, parent, cnode, m_of, Hbuf, Xbuf)
            out_of_box, rollout_work = _rollout(rng, node, rd, D, G, N, path, lib, data, hot, scratch)
            spent += rollout_work
            if out_of_box:
                outside = True
        # 4. backpropagation
        nedges = rd
        u = node
        while u > 0:
            for i in range(D):
                G[i] += edge[u, i]
            nedges += 1
            d = depth[u]
            for i in range(D):
                g = G[i]
                returns[u, i] += g
                if g < lo_d[d, i]:
                    lo_d[d, i] = g
                if g > hi_d[d, i]:
                    hi_d[d, i] = g
            if nedges > edges[d]:
                edges[d] = nedges
            visits[u] += 1
            u = parent[u]
        visits[0] += 1
        done += 1
    counters[0] = done
    counters[1] = n_nodes
    counters[2] = max_depth
    counters[3] = 1 if outside else 0
    return Hbuf


@_jit
def _final_action(rng, settings, tree, work, counters, result, child_means, child_visits, child_rewards):
    """The root children's statistics into child_means (K, D), child_visits (K,) and
    child_rewards (K, D), and result = (action, front_size, nodes, max_depth, outside)."""
    iterations, rollout_depth, selection, final, exploration, horizon, tol, floor, D = settings
    parent, depth, visits, action, cnode, m_of, returns, edge, kids, nkids, untried, nuntried, has_valid, \
        poses, Xbuf, lo_d, hi_d, edges = tree
    keep, U, Us, u1, lo_tmp, span_tmp = work[21], work[22], work[23], work[24], work[25], work[26]
    K = child_visits.shape[0]
    nk = nkids[0]
    for k in range(K):
        child_visits[k] = 0
        for i in range(D):
            child_means[k, i] = NAN
            child_rewards[k, i] = NAN
    for t in range(nk):
        c = kids[0, t]
        child_visits[action[c]] = visits[c]
        for i in range(D):
            child_means[action[c], i] = returns[c, i] / visits[c]
            child_rewards[action[c], i] = edge[c, i]
    result[0] = -1
    result[1] = 0
    result[2] = counters[1]
    result[3] = counters[2]
    result[4] = counters[3]
    if nk == 0:
        return
    any_floor = False
    for i in range(D):
        if floor[i] != 0.0:
            any_floor = True
    _spans(lo_d, hi_d, edges, np.int64(1), D, tol, floor, lo_tmp, span_tmp)
    _scaled_means(kids[0], nk, returns, visits, D, lo_tmp, span_tmp, U)
    raw = _table(nk, D, 0.0)
    for t in range(nk):
        c = kids[0, t]
        for i in range(D):
            raw[t, i] = returns[c, i] / visits[c]
    front = _ints(K, ZERO)
    if tol > 0.0 or any_floor:
        if D == 2:
            _snap(U, nk, D, tol, Us)
            nf = _front2(Us, nk, front)
        else:
            _snap(U, nk, D, tol, Us)
            for t in range(nk):
                u1[t] = Us[t, 0]
            nf = _top(u1, nk, 0.0, front)
    else:
        if D == 2:
            nf = _front2(raw, nk, front)
        else:
            for t in range(nk):
                u1[t] = raw[t, 0]
            nf = _top(u1, nk, 0.0, front)
    if final == FINAL_FRONT:
        nb = nf
        for t in range(nf):
            keep[t] = front[t]
    elif final == FINAL_MOST_VISITED:
        mv = 0
        for t in range(nk):
            mv = visits[kids[0, t]] if visits[kids[0, t]] > mv else mv
        nb = 0
        for t in range(nk):
            if visits[kids[0, t]] == mv:
                keep[nb] = t
                nb += 1
    else:
        if D == 1 and tol == 0.0 and not any_floor:
            for t in range(nk):
                u1[t] = raw[t, 0]
            nb = _top(u1, nk, 0.0, keep)
        else:
            for t in range(nk):
                s = 0.0
                for i in range(D):
                    s += U[t, i]
                u1[t] = s
            nb = _top(u1, nk, tol, keep)
    pick = keep[_draw(rng, nb)]
    result[0] = action[kids[0, pick]]
    result[1] = nf


@_entry
def search_core(
    rng, pose0, iterations, rollout_depth, selection, final, exploration, horizon, tol, floor,
    local, counts, ends, reach, lo, hi, box,
    LD, Pd, axes, blocks, pairs, noise, out_scale, inv2l2, sf2, condition_on_path,
    table, tlo, tspacing, tn, wtable, weighted, D,
    chunk, chunk_work, result, child_means, child_visits, child_rewards,
):
    """One decision, as a generator that yields the iterations done after each chunk of them
    (:func:`_iterate`: at most `chunk`, and fewer once they have done `chunk_work`), so that the
    caller, Python, has control back between chunks (a signal's handler runs there); where the
    search is cut changes nothing. At the end it writes result = (action, front_size, nodes,
    max_depth, outside), where outside flags a point beyond the anchors' box (the caller then
    searches again without compression), and the root children's means (K, D), visits (K,) and
    edge rewards (K, D) into the arrays given. horizon ≤ 0: the sum backup."""
    K = counts.shape[0]
    M = local.shape[1]
    tree, Hbuf, work = _new_tree(iterations, rollout_depth, horizon, K, M, LD.shape[0], D)
    lib = (local, counts, ends, lo, hi, reach, box[2] > 0.0, box)  # what the phases take, in tuples
    data = (LD, Pd, axes, inv2l2, sf2, condition_on_path, blocks, pairs, noise, out_scale)
    hot = (table, tlo, tspacing, tn, wtable, weighted)
    settings = (iterations, rollout_depth, selection, final, exploration, horizon, tol, floor, D)
    _root(rng, pose0, horizon, lib, tree, work)
    counters = _ints(np.int64(4), ZERO)  # iterations done, nodes, max depth, outside
    counters[1] = 1
    while True:
        Hbuf = _iterate(rng, settings, lib, data, hot, tree, Hbuf, work, counters, chunk, chunk_work)
        if counters[0] >= iterations:
            break
        yield counters[0]
    _final_action(rng, settings, tree, work, counters, result, child_means, child_visits, child_rewards)


@_jit
def _widen(Hbuf, width):
    """Hbuf with room for `width` columns per row, the rows kept."""
    n, m, w = Hbuf.shape
    out = _cube(n, m, width)
    for i in range(n):
        for j in range(m):
            for c in range(w):
                out[i, j, c] = Hbuf[i, j, c]
    return out


@_jit
def _extend_block(S, m, noise, VD, q, VA, npath, chain, nc, m_of, Hbuf, slot, Ls, Lsi, B):
    """Hbuf[slot, :m] = the rows this edge adds to L_P^{-1} (PathInformation.extend),
    [−L_s^{-1} V^T L_P^{-1}, L_s^{-1}] with L_s = chol(S + σ²I), its data part kept in the
    data rows' space: L_P^{-1}'s path rows are [G L_D^{-1}, H_A] and a block stores [G, H_A]
    (q + a columns), so that V^T L_P^{-1}'s data part is (VD^T + VA^T G) L_D^{-1} and the
    projection of the next points needs G VD, not another product with L_D^{-1}."""
    for i in range(m):
        for j in range(m):
            B[i, j] = S[i, j]
        B[i, i] += noise
    _cholesky(B, m, Ls)
    _tri_inv(Ls, m, Lsi)
    width = q + npath
    VtL = _table(m, width, 0.0)
    for i in range(m):  # data columns: VD^T
        for r in range(q):
            VtL[i, r] = VD[r, i]
    # VA^T [G, H_A], block by block of the chain
    acc = _floats(width)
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


# ---------------------------------------------------------------------------------------------
# The paper's predictor (stmcts.predictor.median_shift)
# ---------------------------------------------------------------------------------------------


@_entry
def median_shift_splat(field, velocity, spacing, med, out):
    """The splatting of stmcts.predictor.median_shift_reference, in its order of operations: the
    cells above the median (row-major, as np.nonzero gives them) moved by the velocity and
    splatted bilinearly, pass by pass of the four neighbours, each pass summed on its own and
    then added (as the reference's bincounts are). `out` holds the field with the moved cells
    set to the median; covered cells get max(acc / wsum, med)."""
    ny, nx = field.shape
    size = ny * nx
    acc = _table(np.int64(1), size, 0.0)[0]
    wsum = _table(np.int64(1), size, 0.0)[0]
    ta = _floats(size)
    tw = _floats(size)
    for p in range(4):
        di = p % 2
        dj = p // 2
        for f in range(size):
            ta[f] = 0.0
            tw[f] = 0.0
        for iy in range(ny):
            for ix in range(nx):
                val = field[iy, ix]
                if not (val > med):
                    continue
                u = ix + velocity[iy, ix, 0] / spacing
                v = iy + velocity[iy, ix, 1] / spacing
                i0 = math.floor(u)
                j0 = math.floor(v)
                fu = u - i0
                fv = v - j0
                if p == 0:
                    w = (1 - fu) * (1 - fv)
                elif p == 1:
                    w = fu * (1 - fv)
                elif p == 2:
                    w = (1 - fu) * fv
                else:
                    w = fu * fv
                ii = i0 + di
                jj = j0 + dj
                if 0 <= ii < nx and 0 <= jj < ny:
                    f = jj * nx + ii
                    ta[f] += w * val
                    tw[f] += w
        for f in range(size):
            acc[f] += ta[f]
            wsum[f] += tw[f]
    for f in range(size):
        if wsum[f] > 0.25:
            r = acc[f] / wsum[f]
            out[f // nx, f % nx] = r if r > med else med


# ---------------------------------------------------------------------------------------------
# From Python
# ---------------------------------------------------------------------------------------------


#: The compiled search comes back to Python, where a signal's handler runs, after this many
#: iterations, or sooner once they have done CHUNK_WORK multiply-adds (:func:`_work`; about 0.1 s):
#: a decision of the paper's 200 iterations runs in one piece, a longer one in pieces of about
#: 15 ms, a deep one in pieces of one iteration, 0.2 s at the deepest allowed
#: (stmcts.planners.tree.MAX_PATH_SAMPLES). Where the search is cut changes nothing: the tree, the
#: draws and the decision are the same (tests/test_hostile_plugins.py).
CHUNK_ITERATIONS = 256
CHUNK_WORK = 1e8

MAX_TREE_BYTES = 4 * 1024**3  # what the core may reserve for one decision's tree at first (np.empty: only
# the pages a tree touches become memory); past it the Python search takes over


def tree_bytes(problem, params) -> int:
    """The bytes :func:`search_core` first reserves for the conditioning blocks of its nodes:
    DEPTH0 edges deep per node (or the budget's horizon), widened only if a tree goes deeper,
    so they grow with planner.iterations (2 MB at the paper's 200, 116 MB at 12,800)."""
    from stmcts.planners.search import Backup

    M = problem.library.points.shape[1]
    N = params.iterations + 1
    horizon = params.horizon_edges() if params.backup is Backup.horizon else -1
    dmax = N + params.rollout_depth if horizon <= 0 else horizon
    rmax = max(params.rollout_depth, horizon, 1)
    q = problem.info.root.LD.shape[0]
    return 8 * (N + rmax + 1) * M * (q + M * (min(dmax, DEPTH0) + rmax + 2))


def supports(problem, params) -> bool:
    """Whether the compiled core runs this search: a PathProblem with its own selection rule
    (UCB1 on [ARV], Pareto-UCB on [hotspot, ARV]), no time budget (the core has no clock: the
    reference search checks it every iteration) and a
    tree whose first reservation fits in MAX_TREE_BYTES (:func:`tree_bytes`: about 450,000
    iterations with the default primitives and window)."""
    from stmcts.planners.problem import PathProblem
    from stmcts.planners.search import Selection

    if type(problem) is not PathProblem or params.time_budget_ms is not None:
        return False
    if tree_bytes(problem, params) > MAX_TREE_BYTES:
        return False
    D = problem.n_objectives
    return (params.selection is Selection.ucb1 and D == 1) or (params.selection is Selection.pareto_ucb and D == 2)


def search(problem, pose, params, rng):
    """:func:`stmcts.planners.search.search` for a PathProblem (see :func:`supports`), compiled.
    Raises OutsideAnchors as the reference does when the tree leaves the compressed data's box.
    The search runs in chunks (CHUNK_ITERATIONS, CHUNK_WORK) with Python in between, so that
    SIGINT and SIGTERM land within one chunk."""
    from stmcts.planners.search import Backup, FinalRule, SearchResult, Selection
    from stmcts.rewards import OutsideAnchors

    lib, info = problem.library, problem.info
    root = info.root
    D = problem.n_objectives
    floor = np.zeros(D)
    for i, f in enumerate(params.span_floor[:D]):
        floor[i] = f
    if problem._hotspot is not None:
        h = problem._hotspot
        table, tlo, tsp, tn = h.table, float(h.lo), float(h.spacing), int(h.n)
    else:
        table, tlo, tsp, tn = np.zeros((1, 4)), 0.0, 1.0, 2
    wtable, weighted = np.zeros((1, 4)), info.weights is not None
    if weighted:  # the interest, tabulated on the hotspot field's grid
        w = info.weights
        if problem._hotspot is None or (w.lo, w.spacing, w.n) != (tlo, tsp, tn):
            raise ValueError("the interest weights need the hotspot field's grid")
        wtable = w.table
    box = np.array(info.box if info.box is not None else (0.0, 0.0, 0.0), dtype=float)
    horizon = params.horizon_edges() if params.backup is Backup.horizon else -1  # -1: the sum backup
    final = {FinalRule.pareto_front: FINAL_FRONT, FinalRule.most_visited: FINAL_MOST_VISITED,
             FinalRule.best_mean: FINAL_BEST_MEAN}[params.final]
    K = lib.size
    result = np.zeros(5, dtype=np.int64)
    means, visits, rewards = np.empty((K, D)), np.empty(K, dtype=np.int64), np.empty((K, D))
    with _compiling():
        chunks = search_core(
            rng, np.asarray(pose, dtype=float), int(params.iterations), int(params.rollout_depth),
            UCB1 if params.selection is Selection.ucb1 else PARETO_UCB, final, float(params.exploration), int(horizon),
            float(params.tie_tolerance), floor,
            np.ascontiguousarray(lib.points), np.asarray(lib.counts, dtype=np.int64), np.ascontiguousarray(lib.ends),
            float(lib.reach), float(problem.lo), float(problem.hi), box,
            np.ascontiguousarray(root.LD), np.ascontiguousarray(root.P), info.axes, info.blocks, info.pairs, float(info.noise_var),
            float(info.out_scale), 0.5 / (info.lengthscale * info.lengthscale), float(info.signal_var),
            bool(problem.condition_on_path), table, tlo, tsp, tn, wtable, bool(weighted), D,
            CHUNK_ITERATIONS, CHUNK_WORK, result, means, visits, rewards,
        )
        stopped = None
        try:
            for _ in chunks:  # Python between chunks: a SIGINT or SIGTERM is raised here
                pass
        except BaseException as e:  # noqa: BLE001 - raised again below
            stopped = e
        if stopped is not None:
            # let the suspended compiled generator go with no exception in flight (Numba's
            # generators have crashed when finalised while one unwinds), then raise it again
            del chunks
            raise stopped
    action, front_size, nodes, max_depth, outside = result.tolist()
    if outside:
        raise OutsideAnchors("the tree left the anchors' box")
    return SearchResult(int(action), int(front_size), int(params.iterations), int(nodes), int(max_depth), means, visits, rewards)


def splat(field, velocity, spacing, med, out) -> None:
    """:func:`median_shift_splat`, compiled (on first use) as the search is."""
    with _compiling():
        median_shift_splat(field, velocity, spacing, med, out)


# ---------------------------------------------------------------------------------------------
# The compile, on two cores
# ---------------------------------------------------------------------------------------------


def _ahead_signatures() -> dict:
    """The argument types :func:`search_core` calls its four heaviest helpers with (2.4 s of its
    compile; the driver meets them last): what a second process compiles them for while this
    one types the driver. A mismatch would only cost the time (the driver compiles its own);
    tests/test_core.py checks that they match."""
    from numba import types as t

    f, i = t.float64, t.int64
    F1, F2, F3, I1 = t.float64[::1], t.float64[:, ::1], t.float64[:, :, ::1], t.int64[::1]
    blocks = t.Array(f, 3, "C", readonly=True)  # the compressed data's, read-only
    return {
        _project: (I1, i, I1, F3, F3, F2, F2, F2, F2, i, f, f, F2, F2, F2, F2),
        _posterior_block: (blocks, i, i, F2, i, F2, i, F2),
        _arv_of: (F2, i, f, f, F2, F2),
        _extend_block: (F2, i, f, F2, i, F2, i, I1, i, I1, F3, i, F2, F2, F2),
    }


def compile_ahead() -> None:
    """Compile (into Numba's cache) the helpers of :func:`_ahead_signatures`: the job of the
    second process of :func:`warm_up`."""
    with _compiling():
        for dispatcher, signature in _ahead_signatures().items():
            dispatcher.compile(signature)


def _cached() -> bool:
    """Whether Numba's cache holds a current compile of the search (False if it cannot tell)."""
    try:
        return bool(search_core._cache._cache_file._load_index())  # {} when absent or stale
    except Exception:  # noqa: BLE001 - Numba's private cache API: without it, compile in one process
        return True


def _usable_cores() -> int:
    """The cores this process may use: its affinity, and a cgroup v2 CPU quota if one is set
    (a container with --cpus=1 still shows every core in its affinity)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        with open("/sys/fs/cgroup/cpu.max") as f:
            quota, period = f.read().split()[:2]
        if quota != "max":
            cores = min(cores, max(1, int(float(quota) / float(period))))
    except (OSError, ValueError):
        pass
    return cores


def _clear_stale_cache() -> None:
    """Remove this module's stale entries from Numba's cache before a second process writes new
    ones. Numba saves an entry as two files, the index first and then the data, and a new
    version's data reuse the old one's file names: between the two writes, a reader would find
    the new index pointing at the old version's code. Without the old files it finds nothing
    there and compiles the function itself. Called only when the cache holds no current search."""
    try:
        folder = search_core._cache._cache_path
        prefix = os.path.splitext(os.path.basename(__file__))[0] + "."  # core.<function>-<line>.py311[.k].nb[ic]
        for name in os.listdir(folder):
            if name.startswith(prefix) and name.endswith((".nbi", ".nbc")):
                try:
                    os.remove(os.path.join(folder, name))
                except OSError:
                    pass
    except Exception:  # noqa: BLE001 - Numba's private cache API: then no second process
        raise OSError("cannot clear Numba's stale cache entries") from None


def _start_compile_ahead():
    """The second process of :func:`warm_up`, or None if it cannot be started. It imports the
    same package as this process (the package's folder first on its path), whatever the current
    directory holds."""
    import subprocess
    import sys
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[2])
    code = f"import sys; sys.path.insert(0, {root!r}); from stmcts.planners.core import compile_ahead; compile_ahead()"
    try:
        _clear_stale_cache()
        return subprocess.Popen([sys.executable, "-c", code],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:  # no process to spare (a process limit, no memory): compile in this one
        return None


def warm_up(ahead: bool = True) -> float:
    """Compile (or load from Numba's cache) every specialisation the planners use: UCT's
    [ARV] and the Pareto planners' [hotspot, ARV] searches, uncompressed and compressed. Returns
    the seconds it took. ``python -m stmcts.planners.core`` runs it (``make`` does, after an
    install, so that the first mission does not pay for the compile).

    A compile (nothing current in the cache) uses two cores: with `ahead`, a second process
    compiles the heaviest helpers (:func:`compile_ahead`) while this one types the driver, which
    then loads them from the cache (9.25 s against 11.8 s, docs/speed.md). If that process is
    slow, fails or cannot start, the driver compiles them itself. Either way the driver links the
    helpers compiled from the same source (:func:`_clear_stale_cache`)."""
    import time

    from stmcts.config import Config
    from stmcts.gp import GaussianProcess
    from stmcts.mission import make_library
    from stmcts.planners.problem import PathProblem
    from stmcts.planners.search import SearchParams, Selection
    from stmcts.rewards import PathInformation
    from stmcts.world.grid import Grid

    start = time.perf_counter()
    helper = None
    if ahead and _usable_cores() > 1 and not _cached():  # (on one core the second process would only add its start-up)
        helper = _start_compile_ahead()
    try:
        lib = make_library(Config())
        rng = np.random.default_rng(0)
        X = rng.uniform(-10, 10, (300, 2))
        grid = Grid(-20, 20, 1.0)
        field = np.zeros(grid.shape)
        splat(np.ones((3, 3)), np.zeros((3, 3, 2)), 1.0, 0.5, np.zeros((3, 3)))
        for n in (20, 300):
            gp = GaussianProcess().fit(X[:n], rng.standard_normal(n))
            info = PathInformation(gp, lib, centre=np.zeros(2), compress_above=256)
            for f, sel in ((None, Selection.ucb1), (field, Selection.pareto_ucb)):
                problem = PathProblem(lib, (-20.0, 20.0), info, f, grid)
                search(problem, np.zeros(3), SearchParams(iterations=3, selection=sel), rng)
    finally:
        if helper is not None:  # done by now, unless it was too slow to help (or this is an interrupt)
            helper.kill()  # a killed second process may leave an index without its data: a load
            helper.wait()  # then finds no file and compiles (Numba's IndexDataCacheFile.load)
    return time.perf_counter() - start


if __name__ == "__main__":
    print(f"stmcts: compiled search ready in {warm_up():.1f} s")
