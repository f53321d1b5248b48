"""Pareto fronts, near-ties and the scaled means the rules compare.

The compiled twins of :func:`stmcts.pareto.snap_ties`, :func:`stmcts.pareto.pareto_front_small`
(its two-objective sweep) and, in :mod:`stmcts.planners.search`, ``_top`` and ``_Scale``.
"""

from __future__ import annotations

import numpy as np

from stmcts.planners.core.arrays import ZERO, ints
from stmcts.planners.core.jit import jit


@jit
def snap(U, n, D, tol, out):
    """stmcts.pareto.snap_ties for n rows of U (n, D) into out."""
    for d in range(D):
        order = ints(n, ZERO)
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


@jit
def front2(U, n, keep):
    """Sorted indices of the non-dominated rows of U (n, 2), ties all kept (pareto._sweep_2d);
    NaN rows dropped. Returns the count written into keep."""
    order = ints(n, ZERO)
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


@jit
def top(u, n, tol, keep):
    """Indices of u[:n] within tol of the largest into keep (search._top); returns their count."""
    best = -np.inf
    for i in range(n):
        if u[i] > best:
            best = u[i]
    nk = 0
    for i in range(n):
        if u[i] >= best - tol:
            keep[nk] = i
            nk += 1
    return nk


@jit
def spans(lo, hi, edges, depth, D, tol, floor, out_lo, out_span):
    """The low end and the floored span of the returns backed up at `depth`, per objective
    (search._Scale)."""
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


@jit
def scaled_means(kids, nk, returns, visits, D, lo_d, span, out):
    """The mean returns of the children kids[:nk] mapped by (r̄ − lo) / span, 0 where the span is
    0, into out (nk, D) (search._Scale.means)."""
    for t in range(nk):
        c = kids[t]
        n = float(visits[c])
        for i in range(D):
            s = span[i]
            out[t, i] = (returns[c, i] / n - lo_d[i]) / s if s > 0 else 0.0
