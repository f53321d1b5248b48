"""The compiled search against the reference: the same decisions, visit counts and front, for
every rule it implements, near the field's edge, with compressed data; whole missions agree."""

import dataclasses

import numpy as np
import pandas as pd
import pytest

from helpers import decision_state, make_planner
from stmcts.config import Config, MissionConfig
from stmcts.io import tables
from stmcts.mission import run_mission
from stmcts.planners import Backup, FinalRule, View, search
from stmcts.planners.core import search as compiled
from stmcts.planners.core import supports

CASES = [
    dict(),
    dict(backup=Backup.horizon),
    dict(backup=Backup.horizon, horizon=5),
    dict(rollout_depth=3),
    dict(rollout_depth=0),
    dict(arv_condition_on_path=False),
    dict(final=FinalRule.most_visited),
    dict(final=FinalRule.best_mean),
    dict(tie_tolerance=0.0),
    dict(iterations=37),
]


@pytest.mark.parametrize("kind", ["uct", "pareto", "mpts"])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_compiled_search_makes_the_reference_decisions(kind, case):
    for seed, where in ((0, "hotspot"), (1, "empty"), (2, "edge")):
        cfg, lib, gp, pose, fc = decision_state(kind, seed, empty=where == "empty")
        if where == "edge":
            pose = np.array([73.0, -73.5, -0.8])  # facing out of a corner: few valid primitives
        changes = dict(CASES[case])
        if kind == "pareto":
            changes.setdefault("scale_floor", 2.0)
        planner = make_planner(cfg, lib, fc, **changes)
        problem = planner.problem(View(gp, pose, 0, 2))
        params = planner.search_params()
        assert supports(problem, params)
        a = search(problem, problem.root(pose), params, np.random.default_rng(seed))
        b = compiled(problem, pose, params, np.random.default_rng(seed))
        assert (a.action, a.front_size, a.nodes, a.max_depth) == (b.action, b.front_size, b.nodes, b.max_depth), (kind, case, where)
        np.testing.assert_array_equal(a.child_visits, b.child_visits)
        np.testing.assert_allclose(a.child_means, b.child_means, rtol=1e-10, atol=1e-300)
        np.testing.assert_allclose(a.child_rewards, b.child_rewards, rtol=1e-10, atol=1e-300)


def test_the_rng_is_left_where_the_reference_leaves_it():
    cfg, lib, gp, pose, fc = decision_state("mpts", 0)
    planner = make_planner(cfg, lib, fc)
    problem = planner.problem(View(gp, pose, 0, 1))
    r1, r2 = np.random.default_rng(3), np.random.default_rng(3)
    search(problem, problem.root(pose), planner.search_params(), r1)
    compiled(problem, pose, planner.search_params(), r2)
    assert r1.integers(1 << 62) == r2.integers(1 << 62)


@pytest.mark.slow  # whole missions, twice each
@pytest.mark.parametrize("model", ["window", "transport"])
def test_whole_missions_agree(model):
    from stmcts.models.transport import TransportModel
    from stmcts.planners.mpts import MPTS

    out = {}
    for core in ("python", "compiled"):
        cfg = Config(seed=4, mission=MissionConfig(steps=6), planner=MPTS(core=core, iterations=60))
        if model == "transport":
            cfg = dataclasses.replace(cfg, model=TransportModel(memory=30), mission=MissionConfig(steps=12))
        out[core] = tables(run_mission(cfg))
    a, b = out["python"], out["compiled"]
    pd.testing.assert_series_equal(a["trajectory"]["primitive"], b["trajectory"]["primitive"])
    pd.testing.assert_frame_equal(a["metrics"].drop(columns=["plan_seconds"]), b["metrics"].drop(columns=["plan_seconds"]))
    pd.testing.assert_frame_equal(a["trajectory"], b["trajectory"], rtol=1e-10)


def test_compiled_median_shift_is_the_reference_bit_for_bit():
    from stmcts.predictor import median_shift, median_shift_reference
    from stmcts.world.grid import Grid

    rng = np.random.default_rng(0)
    for spacing, n in ((1.0, 151), (2.5, 41)):
        g = Grid(-(n - 1) * spacing / 2, (n - 1) * spacing / 2, spacing)
        for _ in range(5):
            field = rng.gamma(0.5, 1.0, g.shape) * (rng.random(g.shape) < 0.3)
            vel = rng.normal(0, 4, (*g.shape, 2))
            np.testing.assert_array_equal(median_shift(field, vel, g), median_shift_reference(field, vel, g))


def test_a_signal_during_the_compile_is_an_interrupt_not_a_failed_compile(monkeypatch):
    """SIGINT/SIGTERM arrive as the runner's interrupt, wherever the mission is; in the compile
    (or its load from the cache) it must end the run, not switch it to the Python search."""
    from stmcts import warmup
    from stmcts.planners import tree
    from stmcts.runner import _Interrupted

    def interrupted():
        raise _Interrupted(2)

    monkeypatch.setattr(warmup, "warm_up", interrupted)
    monkeypatch.setattr(tree, "_COMPILED", [])
    with pytest.raises(_Interrupted):
        tree.compiled_search()
    assert tree._COMPILED == []  # nothing decided: the next run tries again


@pytest.mark.slow  # a long search in Python
def test_a_budget_too_big_for_the_compiled_tree_runs_the_python_search(monkeypatch):
    """Past MAX_TREE_BYTES of first reservation (about 450,000 iterations here; lowered for the
    test) the core is not used, and the planner's decision is the Python search's."""
    from stmcts.planners import core
    from stmcts.planners.core import tree_bytes

    cfg, lib, gp, pose, fc = decision_state("mpts", 0)
    small, big = make_planner(cfg, lib, fc, iterations=200), make_planner(cfg, lib, fc, iterations=1000)
    problem = big.problem(View(gp, pose, 0, 2))
    limit = (tree_bytes(problem, small.search_params()) + tree_bytes(problem, big.search_params())) // 2
    monkeypatch.setattr(core, "MAX_TREE_BYTES", limit)
    assert supports(problem, small.search_params()) and not supports(problem, big.search_params())
    reference = search(problem, problem.root(pose), big.search_params(), np.random.default_rng(3))
    assert big._search(problem, pose, np.random.default_rng(3)).action == reference.action


@pytest.mark.slow  # deep searches, both twins
def test_deep_trees_widen_the_compiled_tree_and_make_the_reference_decisions():
    """A budget whose tree goes deeper than the DEPTH0 edges first reserved per node: the core
    widens its buffers as it goes and still makes the Python search's decision, visit counts
    and means."""
    from stmcts.planners.core import DEPTH0

    for kind, seed in (("uct", 0), ("uct", 1)):  # UCB1 digs deeper than the Pareto front's uniform pick
        cfg, lib, gp, pose, fc = decision_state(kind, seed)
        planner = make_planner(cfg, lib, fc, iterations=3000, rollout_depth=0)
        problem = planner.problem(View(gp, pose, 0, 2))
        params = planner.search_params()
        a = search(problem, problem.root(pose), params, np.random.default_rng(seed))
        b = compiled(problem, pose, params, np.random.default_rng(seed))
        assert a.max_depth > DEPTH0, a.max_depth
        assert (a.action, a.nodes, a.max_depth) == (b.action, b.nodes, b.max_depth)
        np.testing.assert_array_equal(a.child_visits, b.child_visits)
        np.testing.assert_allclose(a.child_means, b.child_means, rtol=1e-10, atol=1e-300)


@pytest.mark.slow  # the compiled cache, in fresh processes
def test_the_helpers_compiled_ahead_are_the_ones_the_driver_calls(tmp_path):
    """warm_up's second process compiles four helpers for the types of _ahead_signatures; the
    driver, in another process, must load exactly those from the cache, or it compiles them
    again (which only costs time, so only a test sees it). With an empty cache: compile_ahead
    in one process, then the driver in a second, where each of the four is loaded from the
    cache once and compiled never."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    first = "from stmcts.planners import core\nassert not core._cached()\ncore.compile_ahead()\n"
    second = ("from stmcts.planners import core\n"
              "from stmcts.warmup import warm_up\n"
              "warm_up(ahead=False)\n"
              "assert core._cached()\n"
              "print([(sum(d.stats.cache_hits.values()), sum(d.stats.cache_misses.values())) for d in core._ahead_signatures()])\n")
    for code in (first, second):
        r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[(1, 0), (1, 0), (1, 0), (1, 0)]", r.stdout


@pytest.mark.slow  # the compiled cache, in a fresh process
def test_a_stale_cache_is_cleared_of_this_modules_entries_only(tmp_path):
    """Before a second process compiles into a stale cache, the old entries of the core's module
    go (a new index must not point at an old version's data file); other modules' stay."""
    import os
    import subprocess
    import sys

    code = ("import os\n"
            "from stmcts.planners import core\n"
            "d = core.iterate._cache._cache_path\n"
            "os.makedirs(d, exist_ok=True)\n"
            "names = ['arv.project-1.py311.nbi', 'tree._iterate-1.py311.1.nbc', 'core.notes.txt', 'other.f-1.py311.nbi']\n"
            "for n in names: open(os.path.join(d, n), 'w').close()\n"
            "core._clear_stale_cache()\n"
            "print(sorted(set(os.listdir(d)) & set(names)))\n")
    r = subprocess.run([sys.executable, "-c", code], env={**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)},
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "['core.notes.txt', 'other.f-1.py311.nbi']", r.stdout
