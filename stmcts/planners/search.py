"""One Monte Carlo tree search for all three planners (Sec. IV-D).

UCT, Pareto MCTS and MPTS differ only in the reward vector the :class:`Problem` returns and in
the child-selection rule; the loop below (selection, expansion, simulation, backpropagation) is
shared. The tree lives in preallocated arrays indexed by node id (node 0 is the root), as in
mctx: one node is created per iteration, so ``iterations + 1`` rows always suffice.

Reward scale. UCB assumes returns in [0, 1]. Each objective is therefore normalised by the
running min and max of the returns backed up at the same depth in this search, so siblings,
which are always compared at one depth, span the full range. The decision is invariant under
multiplying an objective by a positive constant (or adding one); a test checks it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from stmcts.pareto import pareto_front


class Selection(StrEnum):
    ucb1 = "ucb1"  # Eq. (11), scalar reward (UCT)
    pareto_ucb = "pareto_ucb"  # Eq. (5) + Pareto front + uniform pick (Pareto MCTS, MPTS)


class FinalRule(StrEnum):
    pareto_front = "pareto_front"  # uniform pick from the front of the root children's means
    most_visited = "most_visited"
    best_mean = "best_mean"  # highest mean return (summed over normalised objectives if D > 1)


class Problem(Protocol):
    """What the search needs from a domain; states are opaque to it."""

    n_actions: int
    n_objectives: int

    def valid(self, state: Any) -> np.ndarray:
        """(n_actions,) bool: the actions allowed in state."""

    def step(self, state: Any, action: int, need_next: bool) -> tuple[np.ndarray, Any]:
        """Reward vector (n_objectives,) of taking action in state, and the next state
        (may be None when need_next is False)."""


@dataclass(frozen=True)
class SearchParams:
    iterations: int = 200
    rollout_depth: int = 2
    selection: Selection = Selection.pareto_ucb
    final: FinalRule = FinalRule.pareto_front
    exploration: float = 1.0  # c in UCB1's c·sqrt(2 ln n / n_k)
    time_budget_ms: float | None = None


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
    def __init__(self, capacity: int, n_actions: int, n_objectives: int):
        self.parent = np.full(capacity, -1, dtype=np.intp)
        self.depth = np.zeros(capacity, dtype=np.intp)
        self.visits = np.zeros(capacity, dtype=np.int64)
        self.returns = np.zeros((capacity, n_objectives))  # cumulative return vectors r_k
        self.edge_reward = np.zeros((capacity, n_objectives))
        self.children = np.full((capacity, n_actions), -1, dtype=np.intp)
        self.untried: list[list[int]] = []  # valid actions not yet expanded, per node
        self.has_valid = np.zeros(capacity, dtype=bool)
        self.states: list[Any] = []
        self.size = 0

    def add(self, parent: int, state: Any, valid: np.ndarray, rng: np.random.Generator) -> int:
        i = self.size
        self.size += 1
        self.parent[i] = parent
        self.depth[i] = self.depth[parent] + 1 if parent >= 0 else 0
        acts = np.flatnonzero(valid)
        self.has_valid[i] = acts.size > 0
        self.untried.append(list(rng.permutation(acts)))  # pop() then picks uniformly at random
        self.states.append(state)
        return i


class _Normaliser:
    """Running per-depth, per-objective min/max of backed-up returns."""

    def __init__(self, max_depth: int, n_objectives: int):
        self.lo = np.full((max_depth + 1, n_objectives), np.inf)
        self.hi = np.full((max_depth + 1, n_objectives), -np.inf)

    def update(self, depth: int, G: np.ndarray) -> None:
        np.minimum(self.lo[depth], G, out=self.lo[depth])
        np.maximum(self.hi[depth], G, out=self.hi[depth])

    def __call__(self, depth: int, means: np.ndarray) -> np.ndarray:
        lo, hi = self.lo[depth], self.hi[depth]
        span = hi - lo
        safe = np.where(span > 0, span, 1.0)
        return np.where(span > 0, (means - lo) / safe, 0.0)


def _select_child(tree: _Tree, node: int, norm: _Normaliser, params: SearchParams, rng: np.random.Generator) -> int:
    kids = tree.children[node]
    kids = kids[kids >= 0]
    n_k = tree.visits[kids].astype(float)
    means = norm(tree.depth[node] + 1, tree.returns[kids] / n_k[:, None])
    ln_n = math.log(max(float(tree.visits[node]), 1.0))
    if params.selection is Selection.ucb1:
        u = means[:, 0] + params.exploration * np.sqrt(2.0 * ln_n / n_k)
        best = np.flatnonzero(u == u.max())
    else:
        D = means.shape[1]
        U = means + np.sqrt((4.0 * ln_n + math.log(D)) / (2.0 * n_k))[:, None]  # Eq. (5)
        best = pareto_front(U)
    return int(kids[best[rng.integers(best.size)] if best.size > 1 else best[0]])


def _final_action(tree: _Tree, norm: _Normaliser, params: SearchParams, rng: np.random.Generator) -> tuple[int, int]:
    kids = tree.children[0]
    acts = np.flatnonzero(kids >= 0)
    if acts.size == 0:
        return -1, 0
    nodes = kids[acts]
    means = tree.returns[nodes] / tree.visits[nodes][:, None]
    front = pareto_front(means)
    if params.final is FinalRule.pareto_front:
        best = front
    elif params.final is FinalRule.most_visited:
        v = tree.visits[nodes]
        best = np.flatnonzero(v == v.max())
    else:
        score = norm(1, means).sum(axis=1) if means.shape[1] > 1 else means[:, 0]
        best = np.flatnonzero(score == score.max())
    return int(acts[best[rng.integers(best.size)]]), int(front.size)


def search(problem: Problem, root_state: Any, params: SearchParams, rng: np.random.Generator) -> SearchResult:
    """Run MCTS from root_state and return the chosen root action.

    Anytime: stops at ``params.iterations`` or ``params.time_budget_ms``, whichever comes
    first, but always after at least one iteration, so even a zero time budget returns a valid
    action whenever the root has one.
    """
    D, K = problem.n_objectives, problem.n_actions
    tree = _Tree(params.iterations + 1, K, D)
    tree.add(-1, root_state, problem.valid(root_state), rng)
    norm = _Normaliser(params.iterations + 1 + params.rollout_depth, D)
    deadline = None
    if params.time_budget_ms is not None:
        deadline = time.perf_counter() + params.time_budget_ms / 1000.0
    done = 0
    max_depth = 0
    zero = np.zeros(D)
    while done < params.iterations:
        if deadline is not None and done > 0 and time.perf_counter() >= deadline:
            break
        # 1. Selection: descend through fully expanded nodes.
        node = 0
        while not tree.untried[node] and tree.has_valid[node]:
            node = _select_child(tree, node, norm, params, rng)
        # 2. Expansion: a random untried valid action.
        if tree.untried[node]:
            a = int(tree.untried[node].pop())
            r, state = problem.step(tree.states[node], a, need_next=True)
            child = tree.add(node, state, problem.valid(state), rng)
            tree.children[node, a] = child
            tree.edge_reward[child] = r
            node = child
        max_depth = max(max_depth, int(tree.depth[node]))
        # 3. Simulation: rollout_depth random valid actions from the new node.
        G = zero.copy()
        state = tree.states[node]
        for j in range(params.rollout_depth):
            acts = np.flatnonzero(problem.valid(state))
            if acts.size == 0:
                break
            a = int(acts[rng.integers(acts.size)])
            r, state = problem.step(state, a, need_next=j + 1 < params.rollout_depth)
            G += r
        # 4. Backpropagation: each node adds one visit and the return from its own edge down.
        while node > 0:
            G = G + tree.edge_reward[node]
            tree.returns[node] += G
            tree.visits[node] += 1
            norm.update(int(tree.depth[node]), G)
            node = int(tree.parent[node])
        tree.visits[0] += 1
        done += 1
    action, front_size = _final_action(tree, norm, params, rng)
    kids = tree.children[0]
    child_means = np.full((K, D), np.nan)
    child_visits = np.zeros(K, dtype=np.int64)
    have = kids >= 0
    child_visits[have] = tree.visits[kids[have]]
    child_means[have] = tree.returns[kids[have]] / child_visits[have][:, None]
    child_rewards = np.full((K, D), np.nan)
    child_rewards[have] = tree.edge_reward[kids[have]]
    return SearchResult(action, front_size, done, tree.size, max_depth, child_means, child_visits, child_rewards)
