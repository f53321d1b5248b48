"""The shared tree search on problems whose optimum is known."""

import numpy as np
import pytest

from stmcts.planners import FinalRule, RandomRollout, SearchParams, Selection, search

PLANNERS = {
    "uct": dict(selection=Selection.ucb1, final=FinalRule.best_mean),
    "pareto": dict(selection=Selection.pareto_ucb, final=FinalRule.pareto_front),
}


class Bandit(RandomRollout):
    """Arm k leads to state k; any action there pays mean[k] + N(0, noise²) per objective and
    ends the episode. Edge rewards in the tree are deterministic (as path rewards are), so the
    noise enters through the one-step rollout, which is what the search must average over."""

    def __init__(self, means, noise=0.0, seed=0):
        self.means = np.atleast_2d(np.asarray(means, dtype=float))
        if self.means.shape[0] == 1:
            self.means = self.means.T
        self.n_actions, self.n_objectives = self.means.shape
        self.noise = noise
        self.rng = np.random.default_rng(seed)

    def valid(self, state):
        return np.ones(self.n_actions, bool) if state != "end" else np.zeros(self.n_actions, bool)

    def step(self, state, a):
        if state == "root":
            if self.noise == 0:  # deterministic bandit: pay at once
                return self.means[a], "end"
            return np.zeros(self.n_objectives), a
        r = self.means[state] + self.noise * self.rng.standard_normal(self.n_objectives)
        return r, "end"


class TwoStep(RandomRollout):
    """Depth-2 trap: action 0 pays 0.6 now and nothing after; action 1 pays 0 now, then
    action 0 pays 1.0. The best plan is (1, 0) with return 1.0."""

    n_actions = 2

    def __init__(self, n_objectives=1):
        self.n_objectives = n_objectives

    def valid(self, state):
        return np.ones(2, bool) if len(state) < 2 else np.zeros(2, bool)

    def step(self, state, a):
        if len(state) == 0:
            r = 0.6 if a == 0 else 0.0
        else:
            r = 1.0 if (state == (1,) and a == 0) else 0.0
        return np.full(self.n_objectives, r), state + (a,)


@pytest.mark.parametrize("planner", PLANNERS)
def test_bandit_best_arm(planner):
    means = [0.2, 0.5, 0.35, 0.8, 0.1, 0.7]
    D = 1 if planner == "uct" else 2
    m = np.array(means)[:, None].repeat(D, axis=1)
    wins = 0
    for seed in range(10):
        prob = Bandit(m, noise=0.05, seed=seed)
        params = SearchParams(iterations=400, rollout_depth=1, **PLANNERS[planner])
        res = search(prob, "root", params, np.random.default_rng(seed))
        wins += res.action == 3
        assert res.child_visits.sum() == 400
        assert res.child_visits[3] == res.child_visits.max()
    assert wins == 10  # the best arm beats the runner-up by 0.1 at noise 0.05


def test_pareto_bandit_front_is_the_non_dominated_arms():
    # arms 0 and 2 trade off; arm 1 is dominated by arm 0
    prob = Bandit([[1.0, 0.0], [0.9, -0.1], [0.0, 1.0]])
    picks = set()
    for seed in range(20):
        res = search(prob, "root", SearchParams(iterations=60, rollout_depth=0, **PLANNERS["pareto"]), np.random.default_rng(seed))
        assert res.front_size == 2
        picks.add(res.action)
    assert picks == {0, 2}


@pytest.mark.parametrize("planner", PLANNERS)
def test_depth_two_problem(planner):
    D = 1 if planner == "uct" else 2
    for seed in range(5):
        res = search(TwoStep(D), (), SearchParams(iterations=300, rollout_depth=0, **PLANNERS[planner]), np.random.default_rng(seed))
        assert res.action == 1
        assert res.child_means[1, 0] > res.child_means[0, 0]
        assert res.max_depth == 2


@pytest.mark.parametrize("planner", PLANNERS)
def test_depth_two_problem_with_rollouts(planner):
    D = 1 if planner == "uct" else 2
    res = search(TwoStep(D), (), SearchParams(iterations=300, rollout_depth=1, **PLANNERS[planner]), np.random.default_rng(0))
    assert res.action == 1


class Scaled(RandomRollout):
    def __init__(self, base, scale, shift=0.0):
        self.base, self.scale, self.shift = base, np.asarray(scale, float), shift
        self.n_actions, self.n_objectives = base.n_actions, base.n_objectives

    def valid(self, state):
        return self.base.valid(state)

    def step(self, state, a):
        r, s = self.base.step(state, a)
        return r * self.scale + self.shift, s


class Grid2(RandomRollout):
    """Depth-3 tree, 4 actions, two conflicting objectives that depend on the whole path."""

    n_actions, n_objectives = 4, 2

    def valid(self, state):
        return np.ones(4, bool) if len(state) < 3 else np.zeros(4, bool)

    def step(self, state, a):
        h = hash(state + (a,)) % 1000 / 1000.0
        return np.array([a / 3.0 + 0.3 * h, 1.0 - a / 3.0 + 0.3 * (1 - h)]), state + (a,)


@pytest.mark.parametrize("final", list(FinalRule))
@pytest.mark.parametrize("selection", list(Selection))
def test_scaling_an_objective_leaves_the_decision_unchanged(selection, final):
    params = SearchParams(iterations=150, rollout_depth=1, selection=selection, final=final)
    base = search(Grid2(), (), params, np.random.default_rng(3))
    for scale, shift in (([1000.0, 1.0], 0.0), ([1.0, 1e-6], 0.0), ([7.0, 7.0], 0.0)):
        res = search(Scaled(Grid2(), scale, shift), (), params, np.random.default_rng(3))
        assert res.action == base.action
        np.testing.assert_array_equal(res.child_visits, base.child_visits)


def test_same_rng_same_plan():
    params = SearchParams(iterations=200, rollout_depth=2)
    a = search(Grid2(), (), params, np.random.default_rng(11))
    b = search(Grid2(), (), params, np.random.default_rng(11))
    assert a.action == b.action
    np.testing.assert_array_equal(a.child_visits, b.child_visits)
    np.testing.assert_array_equal(a.child_means, b.child_means)


def test_no_valid_action_budget_of_one_and_zero_time():
    class Dead(Bandit):
        def valid(self, state):
            return np.zeros(self.n_actions, bool)

    res = search(Dead([[1.0, 1.0]]), "root", SearchParams(iterations=10), np.random.default_rng(0))
    assert res.action == -1 and res.front_size == 0
    one = search(Bandit([0.1, 0.9, 0.5]), "root", SearchParams(iterations=1, **PLANNERS["uct"]), np.random.default_rng(0))
    assert one.iterations == 1 and one.child_visits.sum() == 1 and one.action >= 0
    zero = search(Bandit([0.1, 0.9]), "root", SearchParams(iterations=1000, time_budget_ms=0.0), np.random.default_rng(0))
    assert zero.iterations == 1 and zero.action >= 0


def test_time_budget_stops_early():
    class Slow(Grid2):
        def step(self, state, a):
            import time

            time.sleep(0.002)
            return super().step(state, a)

    res = search(Slow(), (), SearchParams(iterations=10_000, rollout_depth=1, time_budget_ms=50.0), np.random.default_rng(0))
    assert 1 <= res.iterations < 100
