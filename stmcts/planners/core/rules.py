"""The selection rules and the final-action rules: one function each, as in the reference search.

Each rule here is the compiled twin of the function of the same name, with a leading underscore,
in :mod:`stmcts.planners.search` (``_ucb1``, ``_pareto_ucb``; ``_final_pareto_front``,
``_final_most_visited``, ``_final_best_mean``). The search picks one by the rule's number
(``_select`` and ``_final_action`` in :mod:`.tree`), which only
:data:`stmcts.planners.search.SELECTION_CODE` and ``FINAL_CODE`` define, next to the enums; the
constants below are read from those tables (and frozen into the compiled code, so the tables'
file is part of the core's cache key, :func:`stmcts.planners.core.jit.core_files`).
"""

from __future__ import annotations

import math

from stmcts.planners.core.fronts import front2, snap, top
from stmcts.planners.core.jit import inline
from stmcts.planners.search import FINAL_CODE, SELECTION_CODE, FinalRule, Selection

UCB1 = SELECTION_CODE[Selection.ucb1]
PARETO_UCB = SELECTION_CODE[Selection.pareto_ucb]
PARETO_FRONT = FINAL_CODE[FinalRule.pareto_front]
MOST_VISITED = FINAL_CODE[FinalRule.most_visited]
BEST_MEAN = FINAL_CODE[FinalRule.best_mean]
#: The objectives each selection rule here is written for: UCB1 on [ARV], Pareto-UCB on [hotspot, ARV].
OBJECTIVES = {Selection.ucb1: 1, Selection.pareto_ucb: 2}


# ---------------------------------------------------------------------------------------------
# Selection: the children to pick from, into keep; each rule returns their count
# ---------------------------------------------------------------------------------------------


@inline
def ucb1(U, kids, nk, visits, ln_n, c, tol, u1, keep):
    """UCB1, Eq. (11) (UCT; search._ucb1): the children within tol of the largest
    U[t, 0] + c sqrt(2 ln n / n_t), U (nk, 1) their scaled means, kids (nk,) their nodes."""
    for t in range(nk):
        u1[t] = U[t, 0] + c * math.sqrt(2.0 * ln_n / visits[kids[t]])
    return top(u1, nk, tol, keep)


@inline
def pareto_ucb(U, kids, nk, visits, ln_n, D, tol, Us, keep):
    """Pareto-UCB, Eq. (5) (Pareto MCTS, MPTS; search._pareto_ucb): the Pareto front of the
    scaled means U (nk, 2) plus sqrt((4 ln n + ln D) / 2n_t), values within tol tied (U is
    overwritten with them)."""
    num = 4.0 * ln_n + math.log(D)
    for t in range(nk):
        b = math.sqrt(num / (2.0 * visits[kids[t]]))
        for i in range(D):
            U[t, i] += b
    if tol > 0.0:
        snap(U, nk, D, tol, Us)
        return front2(Us, nk, keep)
    return front2(U, nk, keep)


# ---------------------------------------------------------------------------------------------
# The final action: the root children to pick from (indices into kids[:nk]), into keep
# ---------------------------------------------------------------------------------------------


@inline
def final_pareto_front(front, nf, keep):
    """The front of the root children's means (search._final_pareto_front)."""
    for t in range(nf):
        keep[t] = front[t]
    return nf


@inline
def final_most_visited(kids, nk, visits, keep):
    """The most visited root children (search._final_most_visited)."""
    mv = 0
    for t in range(nk):
        mv = visits[kids[t]] if visits[kids[t]] > mv else mv
    nb = 0
    for t in range(nk):
        if visits[kids[t]] == mv:
            keep[nb] = t
            nb += 1
    return nb


@inline
def final_best_mean(nk, U, raw, exact, D, tol, u1, keep):
    """The root children of the highest mean (search._final_best_mean): the raw mean when the
    comparisons are exact and D = 1, else the sum of the scaled means U (nk, D), within tol."""
    if D == 1 and exact:
        for t in range(nk):
            u1[t] = raw[t, 0]
        return top(u1, nk, 0.0, keep)
    for t in range(nk):
        s = 0.0
        for i in range(D):
            s += U[t, i]
        u1[t] = s
    return top(u1, nk, tol, keep)
