"""One Monte Carlo tree search for all three planners (Sec. IV-D).

UCT, Pareto MCTS and MPTS differ only in the reward vector the :class:`Problem` returns and in
the child-selection rule; the loop below (selection, expansion, simulation, backpropagation) is
shared. The tree is a set of flat lists indexed by node id (node 0 is the root), one node
created per iteration; with about ten children a node, plain Python floats beat numpy's
per-call overhead, with the same IEEE arithmetic. The problem supplies the rollout
(:class:`RandomRollout` is the default policy built from ``valid`` and ``step``).

This is the reference. Its compiled twin, :mod:`stmcts.planners.core`, runs the same search on a
:class:`~stmcts.planners.problem.PathProblem` with the same draws and decisions; each function
below that it mirrors names its twin there.

Reward scale. UCB assumes returns in [0, 1]. Each objective is therefore normalised by the
running min and max of the returns backed up at the same depth in this search, so siblings,
which are always compared at one depth, span the full range. The span has two floors:

* ``span_floor`` (per objective, per edge, in the objective's own units): a spread of returns
  smaller than that is not worth steering for, so it maps to less than [0, 1]. The planners
  set it for the hotspot objective from the sensor's noise (``planner.scale_floor``); without it
  the chain of normalisations is invariant to the data's amplitude, and an objective fitted to
  pure sensor noise spans [0, 1] like a real hotspot.
* ``tie_tolerance`` times the objective's magnitude there: a spread at the level of rounding
  is no spread.

Near-ties. Normalised means, UCB values and their Pareto fronts are compared with the relative
tolerance ``tie_tolerance``: values closer than that are equal, and the tie is broken by the
planner's rng. Rounding (another BLAS build, a reordered sum) then cannot decide a decision.
With ``tie_tolerance=0`` and no floor the comparisons are exact, as in the paper.

Backup. ``sum`` (the paper): each node adds the return from its own edge to the end of the
rollout, so nodes with deeper subtrees sum more edges. ``horizon``: every simulation covers
exactly ``horizon`` edges from the root (nodes at that depth are leaves, the rollout fills the
rest), so all returns backed up at one depth sum the same number of edges.

Without floors, the decision is invariant under multiplying an objective by a positive constant;
a test checks it.
"""

from __future__ import annotations

import bisect
import math
import time
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from stmcts.pareto import pareto_front, pareto_front_small, snap_ties


class Selection(StrEnum):
    """The child-selection rule: one function here (:func:`_ucb1`, :func:`_pareto_ucb`) and its
    twin of the same name in the compiled core (:mod:`stmcts.planners.core.rules`)."""

    ucb1 = "ucb1"  # Eq. (11), scalar reward (UCT)
    pareto_ucb = "pareto_ucb"  # Eq. (5) + Pareto front + uniform pick (Pareto MCTS, MPTS)


class Backup(StrEnum):
    sum = "sum"  # the paper: edge rewards from the node's own edge to the end of the rollout
    horizon = "horizon"  # a fixed number of edges from the root: returns of equal length per depth


class FinalRule(StrEnum):
    """The final-action rule: one function here (``_final_<rule>``) and its twin in the compiled
    core (:mod:`stmcts.planners.core.rules`)."""

    pareto_front = "pareto_front"  # uniform pick from the front of the root children's means
    most_visited = "most_visited"
    best_mean = "best_mean"  # highest mean return (summed over normalised objectives if D > 1)


#: Each rule's number, which the compiled core dispatches on (:mod:`stmcts.planners.core.rules`):
#: defined here only.
SELECTION_CODE = {Selection.ucb1: 0, Selection.pareto_ucb: 1}
FINAL_CODE = {FinalRule.pareto_front: 0, FinalRule.most_visited: 1, FinalRule.best_mean: 2}


class Problem(Protocol):
    """What the search needs from a domain; states are opaque to it."""

    n_actions: int
    n_objectives: int

    def valid(self, state: Any) -> np.ndarray:
        """(n_actions,) bool: the actions allowed in state."""

    def step(self, state: Any, action: int) -> tuple[np.ndarray, Any]:
        """Reward vector (n_objectives,) of taking action in state, and the next state."""

    def rollout(self, state: Any, depth: int, rng: np.random.Generator) -> np.ndarray:
        """Return (n_objectives,) of up to `depth` uniformly random valid actions from state
        (see :class:`RandomRollout`)."""


class RandomRollout:
    """The default policy (Sec. IV-D) from ``valid`` and ``step``: up to `depth` actions, each
    drawn uniformly from the valid ones with ``rng.integers``, their rewards summed in order.

    A problem can override ``rollout`` with a cheaper equivalent, but to keep runs comparable it
    must draw from `rng` in exactly this way.
    """

    n_objectives: int

    def rollout(self, state: Any, depth: int, rng: np.random.Generator) -> np.ndarray:
        G = np.zeros(self.n_objectives)
        for _ in range(depth):
            acts = np.flatnonzero(self.valid(state))
            if acts.size == 0:
                break
            r, state = self.step(state, int(acts[rng.integers(acts.size)]))
            G += r
        return G


@dataclass(frozen=True)
class SearchParams:
    iterations: int = 200
    rollout_depth: int = 2
    selection: Selection = Selection.pareto_ucb
    final: FinalRule = FinalRule.pareto_front
    exploration: float = 1.0  # c in UCB1's c·sqrt(2 ln n / n_k)
    time_budget_ms: float | None = None
    backup: Backup = Backup.sum
    horizon: int | None = None  # edges from the root with Backup.horizon; None: 1 + rollout_depth
    tie_tolerance: float = 1e-6  # relative; 0: exact comparisons (planner.tie_tolerance)
    span_floor: tuple[float, ...] = ()  # per objective, per edge, in its units; () or 0: none

    def horizon_edges(self) -> int:
        return self.horizon if self.horizon is not None else 1 + self.rollout_depth


@dataclass(frozen=True)
class SearchResult:
    """The decision and the root's statistics.

    action: the chosen root action, or -1 if no action is valid at the root.
    front_size: size of the Pareto front of the root children's mean returns.
    child_means: (n_actions, D) mean return of each root child (NaN where never expanded).
    child_visits: (n_actions,) visit counts.
    child_rewards: (n_actions, D) reward vector of each root child's own edge (NaN if unexpanded).
    """

    action: int
    front_size: int
    iterations: int
    nodes: int
    max_depth: int
    child_means: np.ndarray
    child_visits: np.ndarray
    child_rewards: np.ndarray


class _Tree:
    """Node statistics in plain Python lists: with ~10 children a node, list and float
    arithmetic beats numpy's per-call overhead by far, and gives the same IEEE results."""

    def __init__(self, n_objectives: int, max_depth: int):
        self.n_objectives = n_objectives
        self.parent: list[int] = []
        self.depth: list[int] = []
        self.visits: list[int] = []
        self.returns: list[list[float]] = []  # cumulative return vectors r_k
        self.edge_reward: list[list[float]] = []
        self.kids: list[list[int]] = []  # the expanded children, in action order
        self.action: list[int] = []  # the action that led to each node
        self.untried: list[list[int]] = []  # valid actions not yet expanded, pop() is random
        self.has_valid: list[bool] = []
        self.states: list[Any] = []
        # Running min and max of the returns backed up at each depth, per objective, and the
        # most edges any of those returns summed.
        self.lo = [[math.inf] * n_objectives for _ in range(max_depth + 1)]
        self.hi = [[-math.inf] * n_objectives for _ in range(max_depth + 1)]
        self.edges = [0] * (max_depth + 1)

    @property
    def size(self) -> int:
        return len(self.parent)

    def add(self, parent: int, action: int, state: Any, valid: np.ndarray, rng: np.random.Generator, leaf: bool = False) -> int:
        """A new node reached from `parent` (−1: the root) by `action`; a `leaf` is never expanded."""
        i = len(self.parent)
        self.parent.append(parent)
        self.depth.append(self.depth[parent] + 1 if parent >= 0 else 0)
        self.visits.append(0)
        self.returns.append([0.0] * self.n_objectives)
        self.edge_reward.append([0.0] * self.n_objectives)
        self.kids.append([])
        self.action.append(action)
        if parent >= 0:
            bisect.insort(self.kids[parent], i, key=self.action.__getitem__)
        acts = np.flatnonzero(valid)
        self.has_valid.append(acts.size > 0 and not leaf)
        self.untried.append([] if leaf else rng.permutation(acts).tolist())
        self.states.append(state)
        return i

    def backup(self, node: int, G: list[float], rollout_edges: int) -> None:
        """Each node up to the root adds one visit and the return from its own edge down.
        Compiled twin: ``_backup`` in :mod:`stmcts.planners.core.tree`."""
        edges = rollout_edges
        while node > 0:
            G = [g + e for g, e in zip(G, self.edge_reward[node])]
            edges += 1
            d = self.depth[node]
            ret = self.returns[node]
            lo, hi = self.lo[d], self.hi[d]
            for i, g in enumerate(G):
                ret[i] += g
                if g < lo[i]:
                    lo[i] = g
                if g > hi[i]:
                    hi[i] = g
            if edges > self.edges[d]:
                self.edges[d] = edges
            self.visits[node] += 1
            node = self.parent[node]
        self.visits[0] += 1


class _Scale:
    """How the returns at one depth are mapped to [0, 1]: (r̄ − lo) / span per objective, the
    span floored (module docstring); 0 where the span is 0. Compiled twins:
    :func:`stmcts.planners.core.fronts.spans` and :func:`~stmcts.planners.core.fronts.scaled_means`."""

    def __init__(self, tree: _Tree, depth: int, params: SearchParams):
        self.lo = tree.lo[depth]
        tol, floor = params.tie_tolerance, params.span_floor
        spans = []
        for i, (l, h) in enumerate(zip(self.lo, tree.hi[depth])):
            s = h - l
            if tol > 0.0:
                s = max(s, tol * max(abs(l), abs(h)))
            if floor and floor[i] > 0.0:
                s = max(s, floor[i] * tree.edges[depth])
            spans.append(s)
        self.span = spans

    def means(self, tree: _Tree, kids: list[int]) -> list[list[float]]:
        out = []
        for c in kids:
            n = float(tree.visits[c])
            out.append([(r / n - l) / s if s > 0 else 0.0 for r, l, s in zip(tree.returns[c], self.lo, self.span)])
        return out


def _pick(rng: np.random.Generator, best: list[int]) -> int:
    """Uniform among ties; no draw when there is only one."""
    return best[int(rng.integers(len(best)))] if len(best) > 1 else best[0]


def _top(values: list[float], tol: float) -> list[int]:
    """Indices of the values within `tol` of the largest (compiled: :func:`stmcts.planners.core.fronts.top`)."""
    top = max(values)
    return [i for i, v in enumerate(values) if v >= top - tol]


def _front(U: list[list[float]], tol: float) -> list[int]:
    """Pareto front of the rows of U, values within `tol` of each other counted as equal
    (compiled: :func:`stmcts.planners.core.fronts.snap`, :func:`~stmcts.planners.core.fronts.front2`)."""
    if tol > 0.0:
        U = snap_ties(U, tol)
    return pareto_front_small(U)


# The selection rules: from the scaled means (k, D) of a node's k children (:class:`_Scale`), their
# nodes and ln n of the parent's visits, the children to pick from, uniformly (indices into kids).


def _ucb1(means: list[list[float]], kids: list[int], visits: list[int], ln_n: float, params: SearchParams) -> list[int]:
    """UCB1, Eq. (11) (UCT): the children within tie_tolerance of the largest
    mean + c sqrt(2 ln n / n_k), on the one objective. Compiled twin:
    :func:`stmcts.planners.core.rules.ucb1`."""
    c = params.exploration
    u = [m[0] + c * math.sqrt(2.0 * ln_n / visits[k]) for m, k in zip(means, kids)]
    return _top(u, params.tie_tolerance)


def _pareto_ucb(means: list[list[float]], kids: list[int], visits: list[int], ln_n: float, params: SearchParams) -> list[int]:
    """Pareto-UCB, Eq. (5) (Pareto MCTS, MPTS): the Pareto front of the means plus
    sqrt((4 ln n + ln D) / 2n_k), values within tie_tolerance tied. Compiled twin:
    :func:`stmcts.planners.core.rules.pareto_ucb`."""
    num = 4.0 * ln_n + math.log(len(means[0]))
    U = []
    for m, k in zip(means, kids):
        b = math.sqrt(num / (2.0 * visits[k]))
        U.append([v + b for v in m])
    return _front(U, params.tie_tolerance)


_SELECTION_RULES = {Selection.ucb1: _ucb1, Selection.pareto_ucb: _pareto_ucb}


def _select_child(tree: _Tree, node: int, params: SearchParams, rng: np.random.Generator) -> int:
    """The child of a fully expanded node the selection rule picks, uniformly among its ties.
    Compiled twin: ``_select`` in :mod:`stmcts.planners.core.tree`."""
    kids = tree.kids[node]
    means = _Scale(tree, tree.depth[node] + 1, params).means(tree, kids)
    ln_n = math.log(max(float(tree.visits[node]), 1.0))
    best = _SELECTION_RULES[params.selection](means, kids, tree.visits, ln_n, params)
    return kids[_pick(rng, best)]


# The final-action rules: from the root's children (their nodes), their scaled means and the
# Pareto front of their means, the children to pick from (indices into nodes).


def _final_pareto_front(tree: _Tree, nodes: list[int], scaled: list[list[float]], front: list[int],
                        params: SearchParams) -> list[int]:
    """The front (compiled twin: :func:`stmcts.planners.core.rules.final_pareto_front`)."""
    return front


def _final_most_visited(tree: _Tree, nodes: list[int], scaled: list[list[float]], front: list[int],
                        params: SearchParams) -> list[int]:
    """The most visited (compiled twin: :func:`stmcts.planners.core.rules.final_most_visited`)."""
    v = [tree.visits[c] for c in nodes]
    return [i for i, x in enumerate(v) if x == max(v)]


def _final_best_mean(tree: _Tree, nodes: list[int], scaled: list[list[float]], front: list[int],
                     params: SearchParams) -> list[int]:
    """The highest mean: exact on the raw means when D = 1 and the comparisons are exact, else the
    sum of the scaled means within tie_tolerance (compiled twin:
    :func:`stmcts.planners.core.rules.final_best_mean`)."""
    tol = params.tie_tolerance
    if tree.n_objectives == 1 and tol == 0.0 and not any(f > 0.0 for f in params.span_floor):
        return _top([tree.returns[c][0] / tree.visits[c] for c in nodes], 0.0)
    return _top([sum(m) for m in scaled], tol)


_FINAL_RULES = {FinalRule.pareto_front: _final_pareto_front, FinalRule.most_visited: _final_most_visited,
                FinalRule.best_mean: _final_best_mean}


def _final_action(tree: _Tree, params: SearchParams, rng: np.random.Generator) -> tuple[int, int]:
    """The root action the final rule picks, uniformly among its ties, and the size of the front
    of the root children's means. Compiled twin: ``_final_action`` in
    :mod:`stmcts.planners.core.tree`."""
    nodes = tree.kids[0]
    if not nodes:
        return -1, 0
    acts = [tree.action[c] for c in nodes]
    tol = params.tie_tolerance
    scaled = _Scale(tree, 1, params).means(tree, nodes)
    if tol > 0.0 or any(f > 0.0 for f in params.span_floor):
        front = _front(scaled, tol)
    else:  # exact, on the raw means (the paper)
        front = pareto_front(np.array(tree.returns)[nodes] / np.array(tree.visits)[nodes][:, None]).tolist()
    best = np.asarray(_FINAL_RULES[params.final](tree, nodes, scaled, front, params))
    return acts[int(best[rng.integers(best.size)])], len(front)


def search(problem: Problem, root_state: Any, params: SearchParams, rng: np.random.Generator) -> SearchResult:
    """Run MCTS from root_state and return the chosen root action. Compiled twin, for a
    PathProblem: :func:`stmcts.planners.core.search` (its loop: ``_iterate`` in
    :mod:`stmcts.planners.core.tree`).

    Anytime: stops at ``params.iterations`` or ``params.time_budget_ms``, whichever comes
    first, but always after at least one iteration, so even a zero time budget returns a valid
    action whenever the root has one.
    """
    D, K = problem.n_objectives, problem.n_actions
    horizon = params.horizon_edges() if params.backup is Backup.horizon else None
    tree = _Tree(D, params.iterations + 1 + params.rollout_depth if horizon is None else horizon)
    tree.add(-1, -1, root_state, problem.valid(root_state), rng, leaf=horizon == 0)
    deadline = None
    if params.time_budget_ms is not None:
        deadline = time.perf_counter() + params.time_budget_ms / 1000.0
    done = 0
    max_depth = 0
    while done < params.iterations:
        if deadline is not None and done > 0 and time.perf_counter() >= deadline:
            break
        # 1. Selection: descend through fully expanded nodes.
        node = 0
        while not tree.untried[node] and tree.has_valid[node]:
            node = _select_child(tree, node, params, rng)
        # 2. Expansion: a random untried valid action.
        if tree.untried[node]:
            a = tree.untried[node].pop()
            r, state = problem.step(tree.states[node], a)
            leaf = horizon is not None and tree.depth[node] + 1 >= horizon
            child = tree.add(node, a, state, problem.valid(state), rng, leaf=leaf)
            tree.edge_reward[child] = [float(v) for v in r]
            node = child
        max_depth = max(max_depth, tree.depth[node])
        # 3. Simulation: random valid actions from the new node (up to the horizon, if any).
        depth = params.rollout_depth if horizon is None else max(0, horizon - tree.depth[node])
        G = problem.rollout(tree.states[node], depth, rng) if depth > 0 else [0.0] * D
        # 4. Backpropagation.
        tree.backup(node, [float(g) for g in G], depth)
        done += 1
    action, front_size = _final_action(tree, params, rng)
    child_means = np.full((K, D), np.nan)
    child_visits = np.zeros(K, dtype=np.int64)
    child_rewards = np.full((K, D), np.nan)
    for c in tree.kids[0]:
        a = tree.action[c]
        child_visits[a] = tree.visits[c]
        child_means[a] = np.array(tree.returns[c]) / tree.visits[c]
        child_rewards[a] = tree.edge_reward[c]
    return SearchResult(action, front_size, done, tree.size, max_depth, child_means, child_visits, child_rewards)
