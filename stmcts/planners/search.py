"""One Monte Carlo tree search for all three planners (Sec. IV-D).

UCT, Pareto MCTS and MPTS differ only in the reward vector the :class:`Problem` returns and in
the child-selection rule; the loop below (selection, expansion, simulation, backpropagation) is
shared. The tree is a set of flat lists indexed by node id (node 0 is the root), one node
created per iteration; with about ten children a node, plain Python floats beat numpy's
per-call overhead, with the same IEEE arithmetic. The problem supplies the rollout
(:class:`RandomRollout` is the default policy built from ``valid`` and ``step``).

Reward scale. UCB assumes returns in [0, 1]. Each objective is therefore normalised by the
running min and max of the returns backed up at the same depth in this search, so siblings,
which are always compared at one depth, span the full range. The decision is invariant under
multiplying an objective by a positive constant (or adding one); a test checks it.
"""

from __future__ import annotations

import bisect
import math
import time
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from stmcts.pareto import pareto_front, pareto_front_small


_LOG2 = math.log(2)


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
        # Running min and max of the returns backed up at each depth, per objective.
        self.lo = [[math.inf] * n_objectives for _ in range(max_depth + 1)]
        self.hi = [[-math.inf] * n_objectives for _ in range(max_depth + 1)]

    @property
    def size(self) -> int:
        return len(self.parent)

    def add(self, parent: int, action: int, state: Any, valid: np.ndarray, rng: np.random.Generator) -> int:
        """A new node reached from `parent` (−1: the root) by `action`."""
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
        self.has_valid.append(acts.size > 0)
        self.untried.append(rng.permutation(acts).tolist())
        self.states.append(state)
        return i

    def normalised_means(self, kids: list[int], depth: int) -> list[list[float]]:
        """Mean returns of kids, each objective mapped to [0, 1] by the min and max of the
        returns seen at their depth (0 while that span is still empty)."""
        lo, hi = self.lo[depth], self.hi[depth]
        spans = [h - l for l, h in zip(lo, hi)]
        out = []
        for c in kids:
            n = float(self.visits[c])
            out.append([(r / n - l) / s if s > 0 else 0.0 for r, l, s in zip(self.returns[c], lo, spans)])
        return out

    def backup(self, node: int, G: list[float]) -> None:
        """Each node up to the root adds one visit and the return from its own edge down."""
        while node > 0:
            G = [g + e for g, e in zip(G, self.edge_reward[node])]
            ret = self.returns[node]
            lo, hi = self.lo[self.depth[node]], self.hi[self.depth[node]]
            for i, g in enumerate(G):
                ret[i] += g
                if g < lo[i]:
                    lo[i] = g
                if g > hi[i]:
                    hi[i] = g
            self.visits[node] += 1
            node = self.parent[node]
        self.visits[0] += 1


def _pick(rng: np.random.Generator, best: list[int]) -> int:
    """Uniform among ties; no draw when there is only one."""
    return best[int(rng.integers(len(best)))] if len(best) > 1 else best[0]


def _select_child(tree: _Tree, node: int, params: SearchParams, rng: np.random.Generator) -> int:
    kids = tree.kids[node]
    d = tree.depth[node] + 1
    lo, hi, visits, returns = tree.lo[d], tree.hi[d], tree.visits, tree.returns
    ln_n = math.log(max(float(visits[node]), 1.0))
    if params.selection is Selection.ucb1:
        c, l0, s0 = params.exploration, lo[0], hi[0] - lo[0]
        u = [((returns[k][0] / visits[k] - l0) / s0 if s0 > 0 else 0.0) + c * math.sqrt(2.0 * ln_n / visits[k]) for k in kids]
        top = max(u)
        best = [i for i, v in enumerate(u) if v == top]
    elif tree.n_objectives == 2:  # the Pareto planners' case, unrolled
        num = 4.0 * ln_n + _LOG2
        l0, l1, s0, s1 = lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1]
        U = []
        for k in kids:
            n, r = visits[k], returns[k]
            b = math.sqrt(num / (2.0 * n))  # Eq. (5)
            U.append((((r[0] / n - l0) / s0 if s0 > 0 else 0.0) + b, ((r[1] / n - l1) / s1 if s1 > 0 else 0.0) + b))
        best = pareto_front_small(U)
    else:
        num = 4.0 * ln_n + math.log(tree.n_objectives)
        U = []
        for m, k in zip(tree.normalised_means(kids, d), kids):
            b = math.sqrt(num / (2.0 * visits[k]))
            U.append([v + b for v in m])
        best = pareto_front_small(U)
    return kids[_pick(rng, best)]


def _final_action(tree: _Tree, params: SearchParams, rng: np.random.Generator) -> tuple[int, int]:
    nodes = tree.kids[0]
    if not nodes:
        return -1, 0
    acts = [tree.action[c] for c in nodes]
    means = np.array(tree.returns)[nodes] / np.array(tree.visits)[nodes][:, None]
    front = pareto_front(means)
    if params.final is FinalRule.pareto_front:
        best = front
    elif params.final is FinalRule.most_visited:
        v = np.array(tree.visits)[nodes]
        best = np.flatnonzero(v == v.max())
    else:
        score = np.array(tree.normalised_means(nodes, 1)).sum(axis=1) if means.shape[1] > 1 else means[:, 0]
        best = np.flatnonzero(score == score.max())
    return acts[int(best[rng.integers(best.size)])], int(front.size)


def search(problem: Problem, root_state: Any, params: SearchParams, rng: np.random.Generator) -> SearchResult:
    """Run MCTS from root_state and return the chosen root action.

    Anytime: stops at ``params.iterations`` or ``params.time_budget_ms``, whichever comes
    first, but always after at least one iteration, so even a zero time budget returns a valid
    action whenever the root has one.
    """
    D, K = problem.n_objectives, problem.n_actions
    tree = _Tree(D, params.iterations + 1 + params.rollout_depth)
    tree.add(-1, -1, root_state, problem.valid(root_state), rng)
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
            child = tree.add(node, a, state, problem.valid(state), rng)
            tree.edge_reward[child] = [float(v) for v in r]
            node = child
        max_depth = max(max_depth, tree.depth[node])
        # 3. Simulation: rollout_depth random valid actions from the new node.
        G = problem.rollout(tree.states[node], params.rollout_depth, rng)
        # 4. Backpropagation.
        tree.backup(node, [float(g) for g in G])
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
