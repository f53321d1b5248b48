"""Pareto dominance and the Pareto front (Sec. IV-D), maximisation.

Row i dominates row j when U[i] >= U[j] in every objective and U[i] > U[j] in at least one.
Identical rows do not dominate each other, so ties are all on the front.
"""

from __future__ import annotations

import numpy as np


def dominates(a: np.ndarray, b: np.ndarray) -> bool:
    """True if vector a Pareto-dominates vector b (maximisation)."""
    a, b = np.asarray(a), np.asarray(b)
    return bool(np.all(a >= b) and np.any(a > b))


def _front_2d(U: np.ndarray) -> np.ndarray:
    """Bi-objective sweep in the spirit of the paper's Algorithm 1, made exact for ties."""
    order = np.lexsort((-U[:, 1], -U[:, 0])).tolist()
    return np.asarray(_sweep_2d(order, U.tolist()), dtype=np.intp)


def _sweep_2d(order: list[int], U: list) -> list[int]:
    """Sorted indices of the non-dominated rows of U (rows of two numbers), given `order`: the
    rows sorted by the first objective descending, then the second descending.

    Walking that order, a row is dominated iff some earlier row has a strictly larger second
    objective, or an equal second and a strictly larger first objective. Compiled twin:
    :func:`stmcts.planners.core.fronts.front2`.
    """
    first = order[0]
    keep = [first]
    best2, best1_at_best2 = U[first][1], U[first][0]  # largest second so far; largest first with it
    for i in order[1:]:
        u1, u2 = U[i]
        if u2 > best2:
            keep.append(i)
            best2, best1_at_best2 = u2, u1
        elif u2 == best2 and not (best1_at_best2 > u1):
            keep.append(i)  # a duplicate of the row that set best2
    keep.sort()
    return keep


def _front_nd(U: np.ndarray) -> np.ndarray:
    """Vectorised O(K² D) non-dominance filter for any number of objectives."""
    ge = np.all(U[:, None, :] >= U[None, :, :], axis=2)  # ge[i, j]: i >= j everywhere
    gt = np.any(U[:, None, :] > U[None, :, :], axis=2)
    dominated = np.any(ge & gt, axis=0)  # some i dominates j
    return np.flatnonzero(~dominated)


def pareto_front_small(U: list[list[float]]) -> list[int]:
    """:func:`pareto_front` of a few rows given as Python lists, in plain Python.

    The tree search calls this once per selection step on ~10 children, where numpy's per-call
    overhead would cost more than the comparisons; the result is the same (tested).
    """
    if not U:
        return []
    if len(U[0]) != 2:
        return pareto_front(np.array(U, dtype=float)).tolist()
    rows = [i for i, (u1, u2) in enumerate(U) if u1 == u1 and u2 == u2]  # drop NaN rows
    if not rows:
        return []
    return _sweep_2d(sorted(rows, key=lambda i: (-U[i][0], -U[i][1])), U)


def snap_ties(U: list[list[float]], tol: float) -> list[list[float]]:
    """U with near-ties made exact, objective by objective: walking the values upwards, each
    value within `tol` of the first value of its run is replaced by that value (NaN left as is).

    The exact fronts of this module then treat values closer than `tol` as equal, so a last-bit
    difference between two values (rounding) cannot decide dominance. A run is cut where a
    value lies more than `tol` above the run's first value, so one run never spans more than
    `tol`. Compiled twin: :func:`stmcts.planners.core.fronts.snap`.
    """
    out = [list(row) for row in U]
    if not U:
        return out
    for d in range(len(U[0])):
        order = sorted((i for i in range(len(U)) if U[i][d] == U[i][d]), key=lambda i: U[i][d])
        start = None
        for i in order:
            v = U[i][d]
            if start is None or v - start > tol:
                start = v
            out[i][d] = start
    return out


def pareto_front(U: np.ndarray) -> np.ndarray:
    """Sorted row indices of the non-dominated rows of U (K, D), objectives maximised.

    NaN rows are never on the front (unless every row is NaN, when the front is empty).
    """
    U = np.asarray(U, dtype=float)
    if U.ndim == 1:
        U = U[:, None]
    if U.ndim != 2:
        raise ValueError(f"U must be (K, D), got shape {U.shape}")
    K, D = U.shape
    if K == 0:
        return np.zeros(0, dtype=np.intp)
    finite = ~np.any(np.isnan(U), axis=1)
    if not finite.all():
        idx = np.flatnonzero(finite)
        return idx[pareto_front(U[idx])] if idx.size else np.zeros(0, dtype=np.intp)
    if D == 1:
        return np.flatnonzero(U[:, 0] == U[:, 0].max())
    if D == 2:
        return _front_2d(U)
    return _front_nd(U)
