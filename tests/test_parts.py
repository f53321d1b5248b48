"""The pluggable parts: every scenario with every planner, planners from outside the package,
YAMLs that agree with their classes, the baselines, the double gyre, the NLPD."""

import dataclasses
import json
from importlib.resources import files

import numpy as np
import pandas as pd
import pytest

from helpers import ROOT, TINY, compose
from stmcts.components import ConfigError, build, import_target, to_node
from stmcts.config import OPTIONS, Config, ForecastConfig, MissionConfig
from stmcts.io import tables
from stmcts.mission import nlpd, run_mission
from stmcts.planners.mpts import MPTS
from stmcts.planners.oracle import Oracle

CONF = files("stmcts.conf")
SCENARIOS = sorted(p.name[:-5] for p in CONF.joinpath("scenario").iterdir() if p.name.endswith(".yaml"))
PLANNERS = sorted(OPTIONS["planner"])
PLANNERS = sorted(OPTIONS["planner"])
PLUGINS = ROOT / "tests" / "plugins"


def test_the_groups_hold_what_the_issue_names():
    assert SCENARIOS == ["agulhas", "diffusing", "double_gyre", "netcdf_example", "paper", "two_hotspots", "vortex"]
    assert PLANNERS == ["greedy", "lawnmower", "mpts", "oracle", "pareto", "uct"]


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_every_planner_runs_in_every_scenario(scenario):
    for planner in PLANNERS:
        cfg = compose([f"scenario={scenario}", f"planner={planner}", "mission.steps=2", "mission.actions_per_step=2"]
                      + ([] if planner in ("greedy", "lawnmower") else ["planner.iterations=5"]))
        t = tables(run_mission(cfg))
        assert len(t["metrics"]) == 2 and np.isfinite(t["metrics"][["rmse", "nlpd", "distance"]].to_numpy()).all(), planner
        assert (t["trajectory"]["primitive"] >= -1).all()


@pytest.mark.slow  # a mission per scenario and error model
@pytest.mark.parametrize("error", ["cell", "field", "bias"])
def test_every_error_model_in_every_scenario_with_mpts(error):
    for scenario in SCENARIOS:
        cfg = compose([f"scenario={scenario}", f"forecast.error={error}", "mission.steps=2", "planner.iterations=5"])
        assert np.isfinite(tables(run_mission(cfg))["metrics"]["rmse"]).all()


@pytest.mark.parametrize("group", sorted(OPTIONS))
def test_each_option_is_its_class_at_its_defaults(group):
    """The options are made from their classes: built, each is the class's default instance
    (the keys wired to the rest of the config aside), every field through the round trip."""
    import hydra.utils

    for name, (target, wiring) in OPTIONS[group].items():
        cfg = compose([f"{group}={name}"])
        part = {"planner": cfg.planner, "model": cfg.model, "env/current": cfg.env.current, "env/field": cfg.env.field}[group]
        cls = import_target(target, "_target_")
        built = build(part, group, object, target)
        default = hydra.utils.get_class(target)(**{k: getattr(built, k) for k in wiring})
        assert type(built) is cls and repr(to_node(built)) == repr(to_node(default)), (group, name)


@pytest.mark.parametrize("group", ["env/field", "scenario", "experiment"])
def test_each_yaml_option_composes_and_names_only_known_keys(group):
    for p in CONF.joinpath(*group.split("/")).iterdir():
        if p.name.endswith(".yaml"):
            compose([f"{'+' if group == 'experiment' else ''}{group}={p.name[:-5]}"])


def test_a_planner_from_the_users_own_package_runs_through_the_cli(cli, tmp_path):
    env = {"PYTHONPATH": str(PLUGINS)}
    r = cli(["run", "--config-dir", str(PLUGINS / "conf"), "planner=straight", "planner.turn_penalty=2.0", *TINY[:2],
             "hydra.run.dir=out"], env=env)
    assert r.returncode == 0, r.stderr
    man = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert man["status"] == "completed" and man["planner"] == "straight" and man["baseline"] is False
    traj = pd.read_parquet(tmp_path / "out" / "trajectory.parquet")
    assert set(traj["primitive"]) == {5}  # straight ahead, the middle of 11
    r = cli(["run", "--config-dir", str(PLUGINS / "conf"), "planner=straight", "planner.iterations=3"], env=env)
    assert r.returncode == 2 and "unknown key 'planner.iterations'; allowed: planner.turn_penalty" in r.stderr


@pytest.mark.parametrize("args, needle", [
    (["planner=broken"], "planner._target_: broken_planner.NotAPlanner does not implement Planner (missing: plan)"),
    (["planner=straight", "planner._target_=straight_planner.Nope"], "planner._target_: module 'straight_planner' has no 'Nope'"),
    (["planner=straight", "planner._target_=straight_planer.Straight"], "cannot import module 'straight_planer'"),
    (["planner=straight", "planner.turn_penalty=abc"], "planner.turn_penalty='abc' is not allowed: a finite number"),
])
def test_a_bad_plugged_planner_is_one_line_and_exit_2(cli, tmp_path, args, needle):
    r = cli(["run", "--config-dir", str(PLUGINS / "conf"), *args], env={"PYTHONPATH": str(PLUGINS)})
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and needle in lines[0], r.stderr
    assert not (tmp_path / "outputs").exists()


def test_build_checks_instances_and_nodes():
    from stmcts.planners.protocol import Planner

    p = MPTS(iterations=3)
    assert build(p, "planner", Planner, "x") is p
    with pytest.raises(ConfigError, match="planner: int does not implement Planner"):
        build(3, "planner", Planner, "x")
    with pytest.raises(ConfigError, match="planner._target_: missing"):
        build({"iterations": 3}, "planner", Planner, "stmcts.planners.mpts.MPTS")
    with pytest.raises(ConfigError, match=r"planner.iterations=0 is not allowed"):
        build({"_target_": "stmcts.planners.mpts.MPTS", "iterations": 0}, "planner", Planner, "x")


def test_the_oracle_is_mpts_when_the_forecast_is_perfect():
    base = Config(seed=3, mission=MissionConfig(steps=4, actions_per_step=3), forecast=ForecastConfig(noise_std=0.0))
    a = tables(run_mission(dataclasses.replace(base, planner=MPTS(iterations=30))))
    b = tables(run_mission(dataclasses.replace(base, planner=Oracle(iterations=30))))
    pd.testing.assert_frame_equal(a["trajectory"], b["trajectory"])
    # with a noisy forecast they part
    noisy = dataclasses.replace(base, forecast=ForecastConfig(noise_std=3.0, error="bias"))
    c = tables(run_mission(dataclasses.replace(noisy, planner=MPTS(iterations=30))))
    d = tables(run_mission(dataclasses.replace(noisy, planner=Oracle(iterations=30))))
    assert not c["trajectory"]["primitive"].equals(d["trajectory"]["primitive"])


def test_lawnmower_sweeps_lanes_30_m_apart():
    cfg = compose(["planner=lawnmower", "mission.steps=40"])
    traj = tables(run_mission(cfg))["trajectory"]
    y = traj["y"].to_numpy()
    lanes = -75 + 15 + 30 * np.arange(5)
    on_lane = np.min(np.abs(y[:, None] - lanes[None, :]), axis=1) < 3.0
    assert on_lane.mean() > 0.6  # most of the time on a lane, the rest turning between lanes
    assert np.ptp(traj["x"]) > 100  # lanes span the field


def test_double_gyre_is_the_streamfunction_flow_scaled_to_the_paper_speed():
    from stmcts.world.currents import peak_speed
    from stmcts.world.double_gyre import DoubleGyre

    g = DoubleGyre()
    rng = np.random.default_rng(0)
    xy = rng.uniform(-70, 70, (50, 2))
    h = 1e-4
    for t in (0, 7, 33):
        v = g(t, xy)
        dpsi_dx = (g.streamfunction(t, xy + [h, 0]) - g.streamfunction(t, xy - [h, 0])) / (2 * h)
        dpsi_dy = (g.streamfunction(t, xy + [0, h]) - g.streamfunction(t, xy - [0, h])) / (2 * h)
        np.testing.assert_allclose(v[:, 0], -dpsi_dy, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(v[:, 1], dpsi_dx, rtol=1e-6, atol=1e-9)
    assert peak_speed(g, (-75, 75), range(0, 160, 4), n=121) == pytest.approx(5.0, rel=0.01)
    # no flow through the walls y = lo, y = hi
    edge = np.column_stack([np.linspace(-75, 75, 9), np.full(9, -75.0)])
    np.testing.assert_allclose(g(3, edge)[:, 1], 0.0, atol=1e-12)


def test_grid_variance_and_nlpd_against_sklearn_and_scipy():
    from scipy.stats import norm
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    from stmcts.gp import GaussianProcess
    from stmcts.world.grid import Grid

    rng = np.random.default_rng(1)
    X = rng.uniform(-20, 20, (40, 2))
    y = np.sin(X[:, 0] / 5) + 0.05 * rng.standard_normal(40)
    gp = GaussianProcess(6.0, 1.5, 0.02, normalize_y=False).fit(X, y)
    g = Grid(-30, 30, 2.0)
    sk = GaussianProcessRegressor(ConstantKernel(1.5, "fixed") * RBF(6.0, "fixed"), alpha=0.02, optimizer=None).fit(X, y)
    mu, sd = sk.predict(g.points(), return_std=True)
    np.testing.assert_allclose(gp.predict_var_grid(g.axis).ravel(), sd**2, rtol=1e-8, atol=1e-12)
    truth = np.sin(g.points()[:, 0] / 5)
    var = sd**2 + 0.02
    assert nlpd(truth, mu, var) == pytest.approx(-np.mean(norm.logpdf(truth, mu, np.sqrt(var))), rel=1e-10)


def test_a_field_the_plugins_yaml_leaves_out_says_how_to_set_it(cli, tmp_path):
    """The README's plug-in: a YAML with only `_target_`. Its class's field is set with '+', and
    without the '+' the one line says so (it used to say 'unknown key X; allowed: X')."""
    conf = tmp_path / "myconf" / "planner"
    conf.mkdir(parents=True)
    (conf / "bare.yaml").write_text("_target_: straight_planner.Straight\n")
    env = {"PYTHONPATH": str(PLUGINS)}
    base = ["run", "--config-dir", str(tmp_path / "myconf"), "planner=bare", *TINY[:2]]
    r = cli([*base, "planner.turn_penalty=2", "hydra.run.dir=a"], env=env)
    assert r.returncode == 2 and r.stderr.strip() == (
        "stmcts: error: planner.turn_penalty is a field of Straight that its YAML does not list: "
        "add 'turn_penalty: ...' to the YAML, or write +planner.turn_penalty=..."), r.stderr
    assert cli([*base, "+planner.turn_penalty=2", "hydra.run.dir=b"], env=env).returncode == 0


@pytest.mark.parametrize("planner", ["uct", "pareto", "mpts", "greedy", "lawnmower", "oracle"])
def test_the_paper_experiment_plans_with_the_papers_objectives(planner):
    """MPTS's defaults find a lost hotspot again (beacon, interest); +experiment=paper keeps the
    paper's objectives for each of its planners."""
    from stmcts.config import build_planner

    default = build_planner(compose([f"planner={planner}"]))
    paper = build_planner(compose(["+experiment=paper", f"planner={planner}"]))
    assert (str(paper.reach), str(paper.information)) == ("none", "arv")
    expected = ("beacon", "interest") if planner in ("mpts", "greedy", "oracle") else ("none", "arv")
    assert (str(default.reach), str(default.information)) == expected
