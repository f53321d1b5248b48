"""Numerics inside the allowed ranges: formulas checked against independent references over the
whole range, ranges that end where the numbers stop meaning anything, and the pre-run check
catching what would overflow (one line, exit 2, nothing written). Then two of `stmcts plot`'s:
a failed call leaves no folder behind, and "(default)" marks only the package's defaults."""

import json
import math
import warnings
from decimal import Decimal, localcontext
from fractions import Fraction

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers import TINY, one_line, run_cli
from stmcts.models.transport import position_variance_steps

# ---------------------------------------------------------------------------------------------
# 1. S(a), the variance of a transported sample's position under persistent forecast errors
# ---------------------------------------------------------------------------------------------


def s_reference(rho: float, a_max: int) -> list[float]:
    """S(a) = Σ_{i,j<a} ρ^|i−j| for a = 0..a_max, summed term by term in 60-digit decimals from
    the float ρ converted exactly: S(a+1) = S(a) + 1 + 2 Σ_{j=1}^{a} ρ^j, all terms positive."""
    with localcontext() as ctx:
        ctx.prec = 60
        r, s, g, p = Decimal(rho), Decimal(0), Decimal(0), Decimal(1)
        out = [0.0]
        for _ in range(a_max):
            s += 1 + 2 * g
            out.append(float(s))
            p *= r
            g += p
    return out


def test_the_reference_is_the_double_sum():
    for rho in (0.0, 0.3, 0.9999999999):
        brute = [sum(Fraction(rho) ** abs(i - j) for i in range(a) for j in range(a)) for a in range(7)]
        assert s_reference(rho, 6) == [float(b) for b in brute]


RHOS = [0.0, 5e-324, 1e-300, 1e-10, 0.1, 0.5, 0.7, 0.9, 0.99, 0.999, 1 - 1e-6, 1 - 1e-8, 0.9999999999, 1 - 1e-12,
        1 - 1e-14, float(np.nextafter(1.0, 0.0))]
AGES = np.array([0, 1, 2, 3, 5, 10, 29, 30, 31, 100, 1000, 10_000])


@pytest.mark.parametrize("rho", RHOS)
def test_position_variance_is_exact_to_a_few_ulps_over_the_whole_range(rho):
    ref = np.array(s_reference(rho, int(AGES.max())))[AGES]
    got = position_variance_steps(AGES, "field", rho)
    np.testing.assert_allclose(got, ref, rtol=1e-15, atol=0)


def test_the_closed_form_alone_loses_the_digits_the_reference_sees():
    """What the test above would catch: at ρ = 1 − 1e−10 and a 30-step memory, the textbook
    closed form a + 2ρ(aε − (1 − ρ^a))/ε² keeps 3% of S(30) = 900."""
    rho, a = 0.9999999999, 30.0
    closed = a + 2 * rho * (a * (1 - rho) - (1 - rho**a)) / (1 - rho) ** 2
    ref = s_reference(rho, 30)[30]
    assert ref == pytest.approx(900.0, rel=1e-8)
    assert abs(closed - ref) / ref > 0.9
    assert position_variance_steps(np.array([30]), "bias", rho)[0] == pytest.approx(ref, rel=1e-15)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 1.0, exclude_max=True), st.floats(0.0, 1.0, exclude_max=True), st.integers(0, 5000))
def test_position_variance_lies_between_independent_and_identical_errors_and_grows_with_rho(r1, r2, a):
    lo, hi = sorted((r1, r2))
    s_lo, s_hi = position_variance_steps(np.array([a, a]), "field", lo), position_variance_steps(np.array([a]), "field", hi)
    assert a * (1 - 1e-15) <= s_lo[0] <= s_hi[0] * (1 + 1e-15) <= a * a * (1 + 1e-15) + 1e-300
    assert s_lo[0] == s_lo[1]


# ---------------------------------------------------------------------------------------------
# 2. gp.noise_var below the noise the sensor leaves in the data
# ---------------------------------------------------------------------------------------------


def one_steps_samples():
    """A step's samples as a mission takes them (5 primitives, 0.5 m apart, the end of one a few
    millimetres from the start of the next) on the paper's hotspot, with the sensor's noise."""
    from stmcts.primitives import PrimitiveLibrary
    from stmcts.world.fields import hotspot_density

    lib = PrimitiveLibrary.build(11, 2.5, 0.5, 0.5, 16)
    pose, X = np.array([-5.0, -45.0, 0.3]), []
    for k in (5, 3, 7, 5, 4):
        X.append(lib.place_points(pose, k))
        pose = lib.end_pose(pose, k)
    X = np.vstack(X)
    y = hotspot_density(X, np.array([0.0, -50.0])) + 1e-5 * np.random.default_rng(0).standard_normal(len(X))
    return X, y


def sklearn_mean(X, y, noise_var, pts):
    """scikit-learn's posterior mean with our scale-only normalisation (σ_f² = 1, l = 10 m)."""
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    s2 = np.mean(y**2)
    k = ConstantKernel(s2, "fixed") * RBF(10.0, "fixed") + WhiteKernel(noise_var * s2, "fixed")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # sklearn warns of the conditioning at 1e-12
        return GaussianProcessRegressor(k, alpha=0.0, optimizer=None).fit(X, y).predict(pts)


def test_below_the_sensor_floor_the_exact_posterior_fits_the_noise_and_above_it_matches_sklearn():
    """Why gp.noise_var has a floor: at 1e-12 the estimate is about 1,000 times the all-zero
    estimate's RMSE, and scikit-learn's independent GP gives the same (the model, not the solve);
    from the floor on, the estimate beats the all-zero one and agrees with scikit-learn's to 1e-8."""
    from stmcts.gp import GaussianProcess
    from stmcts.world.fields import CALIBRATED_VARIANCE, hotspot_density

    X, y = one_steps_samples()
    axis = np.linspace(-75.0, 75.0, 151)
    gx, gy = np.meshgrid(axis, axis)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    truth = hotspot_density(pts, np.array([0.0, -50.0]))
    zero = np.sqrt(np.mean(truth**2))
    peak = 1.0 / (2.0 * math.pi * CALIBRATED_VARIANCE)
    floor = 1e-10 / (peak**2 + 1e-10)

    def fit(nv):
        m = GaussianProcess(10.0, 1.0, nv, True).fit(X, y).predict_mean_grid(axis).ravel()
        return m, np.sqrt(np.mean((m - truth) ** 2))

    m, rmse = fit(1e-12)
    ref = sklearn_mean(X, y, 1e-12, pts)
    assert rmse > 300 * zero and np.sqrt(np.mean((ref - truth) ** 2)) > 300 * zero
    np.testing.assert_allclose(m, ref, atol=1e-2 * np.abs(ref).max())  # condition number 3e13
    for nv in (floor, 1e-3, 0.01):
        m, rmse = fit(nv)
        assert rmse < zero, nv
        np.testing.assert_allclose(m, sklearn_mean(X, y, nv, pts), rtol=1e-8, atol=1e-8 * np.abs(m).max())


def config(*overrides):
    """The checked Config of these overrides (as the pre-run check builds it), or its ConfigError."""
    from hydra import compose, initialize_config_module

    from stmcts.config import register_configs, to_config

    register_configs()
    with initialize_config_module("stmcts.conf", version_base="1.3"):
        return to_config(compose("config", overrides=list(overrides), return_hydra_config=True))


def test_the_sensor_floor_is_the_sensors_variance_over_the_peaks_square():
    from stmcts.config import build_field, sensor_noise_floor
    from stmcts.world.fields import CALIBRATED_VARIANCE

    peak = 1.0 / (2.0 * math.pi * CALIBRATED_VARIANCE)
    for sensor in (1e-5, 1e-3, 10.0):
        cfg = config(f"sensor.noise_std={sensor}", "gp.noise_var=1e6")
        assert sensor_noise_floor(cfg, build_field(cfg)) == pytest.approx(sensor**2 / (peak**2 + sensor**2), rel=1e-12)
    cfg = config("env/field=two_hotspots")  # the stronger hotspot's peak
    assert sensor_noise_floor(cfg, build_field(cfg)) == pytest.approx(1e-10 / (peak**2 + 1e-10), rel=1e-6)
    cfg = config("gp.normalize_y=false", "gp.noise_var=1e-9")
    assert sensor_noise_floor(cfg, build_field(cfg)) == pytest.approx(1e-10, rel=1e-12)


@pytest.mark.parametrize("overrides", [
    ["sensor.noise_std=0", "gp.noise_var=1e-12"],  # exact data: interpolate them
    ["gp.noise_var=1.2e-5"],  # just above the floor, 1.14e-5
    ["sensor.noise_std=1e-3", "gp.noise_var=0.11"],  # floor 0.102
    ["gp.optimize=true", "gp.noise_var=1e-12"],  # the refit chooses the noise
])
def test_a_noise_the_data_can_have_is_accepted(overrides):
    config(*overrides)


@pytest.mark.parametrize("args, needle", [
    (["gp.noise_var=1e-12"], "gp.noise_var=1e-12 is not allowed: at least 1.14e-05, the noise sensor.noise_std=1e-05"),
    (["gp.noise_var=1e-6"], "gp.noise_var=1e-06 is not allowed: at least 1.14e-05"),
    (["sensor.noise_std=1e-3"], "gp.noise_var=0.01 is not allowed: at least 0.102, the noise sensor.noise_std=0.001"),
    (["gp.signal_var=1e12"], "gp.noise_var=0.01 is not allowed: at least 1e-12 x gp.signal_var=1e+12"),
])
def test_a_noise_below_the_datas_is_one_line(tmp_path, args, needle):
    r = run_cli(["run", *args], tmp_path)
    assert needle in one_line(r)
    assert not (tmp_path / "outputs").exists()


# ---------------------------------------------------------------------------------------------
# 3. Values whose squares and sums would leave floating point's range
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("args, needle", [
    # forecast errors [m per step]: squared and summed over a sample's age by the transport model
    (["forecast.noise_std=1e300"], "forecast.noise_std=1e+300 is not allowed: a speed in [0, 1e+06] m per time step"),
    (["model=transport", "forecast.noise_std=1e154"], "forecast.noise_std=1e+154 is not allowed"),
    # currents [m per step]: positions summed over the mission, squared in every kernel
    (["env.current.speed=1e300"], "env.current.speed=1e+300 is not allowed: a speed in [0, 1e+06]"),
    (["env/current=vortex", "env.current.max_speed=1e300"], "env.current.max_speed=1e+300 is not allowed: a speed in (0, 1e+06]"),
    (["env/current=double_gyre", "env.current.peak_speed=1e200"], "env.current.peak_speed=1e+200 is not allowed"),
    # a current's own constants: an infinite velocity or period before (a traceback for omega)
    (["env/current=double_gyre", "env.current.A=1e300"], "env.current.A=1e+300 is not allowed: a number in [1e-6, 1e6]"),
    (["env/current=double_gyre", "env.current.omega=1e-310"], "env.current.omega=1e-310 is not allowed"),
    (["env/current=vortex", "env.current.period=1e-323"], "env.current.period=1e-323 is not allowed"),
    # the GP's bounds, which a refit reaches: the same ranges as the values
    (["gp.optimize=true", "gp.lengthscale_bounds=[1e-300,10]"],
     "gp.lengthscale_bounds=[1e-300, 10.0] is not allowed: [lo, hi] with 0.001 <= lo"),
    (["gp.optimize=true", "gp.signal_var_bounds=[1,1e300]"], "gp.signal_var_bounds=[1.0, 1e+300] is not allowed"),
    # the hotspot's mass (squared in the RMSE)
    (["env.field.hotspots=[{mean:[0,-50],variance:53.673,amplitude:1e300}]"], "env.field.hotspots.0.amplitude=1e+300 is not allowed"),
    # primitives: a traceback and a failed run before
    (["primitives.sample_spacing=1e-300"], "primitives.sample_spacing=1e-300 is not allowed"),
    (["primitives.turning_radius=1e-300"], "primitives.turning_radius=1e-300 is not allowed: at least 1e-6 m"),
    (["planner=lawnmower", "planner.spacing=1e-300"], "planner.spacing=1e-300 is not allowed: a distance in [1, 1e6] m"),
])
def test_what_would_overflow_is_one_line_before_anything_is_written(tmp_path, args, needle):
    r = run_cli(["run", *args, *TINY[:2]], tmp_path)
    assert needle in one_line(r)
    assert not (tmp_path / "outputs").exists()


#: (the options the key needs, the key): every real-valued key of the fixed sections and the
#: shipped parts (counts such as steps, iterations and grid cells have bounds of their own)
NUMERIC_KEYS = [
    ([], "forecast.noise_std"), ([], "forecast.error_lengthscale"), ([], "forecast.error_persistence"),
    (["model=transport"], "forecast.noise_std"), (["model=transport", "forecast.error=bias", "forecast.error_persistence=0.99"],
                                                   "forecast.noise_std"),
    (["planner.predictor=advect", "forecast.error=cell"], "forecast.noise_std"), ([], "sensor.noise_std"),
    ([], "env.current.speed"), (["env/current=vortex"], "env.current.max_speed"), (["env/current=vortex"], "env.current.period"),
    (["env/current=double_gyre"], "env.current.peak_speed"), (["env/current=double_gyre"], "env.current.A"),
    (["env/current=double_gyre"], "env.current.omega"), (["env/current=double_gyre"], "env.current.epsilon"),
    ([], "env.field.diffusion"), ([], "env.field.hotspots.0.amplitude"), ([], "env.field.hotspots.0.variance"),
    ([], "gp.lengthscale"), ([], "gp.signal_var"), ([], "gp.noise_var"), (["gp.optimize=true"], "gp.noise_var_bounds"),
    (["gp.optimize=true"], "gp.lengthscale_bounds"), (["gp.optimize=true"], "gp.signal_var_bounds"),
    ([], "robot.heading"), (["robot.relocate_at=1"], "robot.relocate_distance"),
    ([], "primitives.radius"), ([], "primitives.turning_radius"), ([], "primitives.sample_spacing"),
    (["model=spacetime"], "model.time_lengthscale"), (["model=spacetime"], "model.min_correlation"),
    (["planner=uct"], "planner.exploration"), ([], "planner.scale_floor"), ([], "planner.reach_radius"),
    ([], "planner.tie_tolerance"), ([], "planner.time_budget_ms"), (["planner=lawnmower"], "planner.spacing"),
]
MAGNITUDES = st.one_of(
    st.floats(1e3, 1.7e308),  # large
    st.floats(-1.7e308, -1e3),  # large, negative
    st.floats(5e-324, 1e-3),  # tiny
    st.sampled_from([1e300, 1e154, 1e100, 1e30, 1e12, 1e6 + 1.0, 1e6]),
)


def _override(key: str, v: float) -> str:
    if key.startswith("env.field.hotspots.0."):
        spot = {"mean": "[0,-50]", "variance": "53.673", "amplitude": "1"} | {key.rsplit(".", 1)[1]: repr(v)}
        return "env.field.hotspots=[{" + ",".join(f"{k}:{x}" for k, x in spot.items()) + "}]"
    if key.endswith("_bounds"):
        return f"{key}=[{min(v, 1.0)!r},{max(v, 1.0)!r}]"
    return f"{key}={v!r}"


@pytest.mark.slow  # a long property search
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(NUMERIC_KEYS), MAGNITUDES)
def test_any_finite_value_runs_to_finite_metrics_or_is_one_line(case, value):
    """The contract for every numeric key: the pre-run check refuses the value with one line, or
    a mission with it ends with finite metrics."""
    from helpers import preflight
    from stmcts.mission import run_mission
    from stmcts.preflight import PreflightError

    group, key = case
    planner_iterations = [] if "planner=lawnmower" in group else ["planner.iterations=5"]
    overrides = [*group, _override(key, value), "mission.steps=3", "mission.actions_per_step=2", *planner_iterations]
    try:
        preflight(overrides)
    except PreflightError as e:
        assert str(e) and "\n" not in str(e)
        return
    with np.errstate(all="ignore"):
        log = run_mission(config(*overrides))
    m = pd.DataFrame(log.metrics)
    cols = ["rmse", "nlpd", "distance", "log_marginal_likelihood", "y_scale", "robot_x", "robot_y", "hotspot_x", "hotspot_y"]
    assert np.isfinite(m[cols].to_numpy(dtype=float)).all(), (overrides, m[cols])


# ---------------------------------------------------------------------------------------------
# 4. stmcts plot: a failed call leaves no folder; "(default)" only for the package's defaults
# ---------------------------------------------------------------------------------------------


def test_a_failed_plot_leaves_no_folder_it_made_and_keeps_the_users(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "manifest.json").write_text(json.dumps({"planner": "mpts", "seed": 0, "status": "completed"}))
    (run / "samples.parquet").write_bytes(b"not parquet")
    r = run_cli(["plot", str(run), "--out", str(tmp_path / "new" / "deeper"), "--animate", str(run)], tmp_path)
    assert "cannot animate" in one_line(r, prefix="stmcts plot: error:")
    assert not (tmp_path / "new").exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    for out in (mine, mine / "sub"):
        r = run_cli(["plot", str(run), "--out", str(out), "--animate", str(run)], tmp_path)
        assert "cannot animate" in one_line(r, prefix="stmcts plot: error:")
        assert mine.is_dir() and list(mine.iterdir()) == []  # the user's folder kept, nothing left in it
    (tmp_path / "empty").mkdir()
    r = run_cli(["plot", str(tmp_path / "empty"), "--out", str(tmp_path / "figs")], tmp_path)
    assert "no readable completed runs" in one_line(r, prefix="stmcts plot: error:")
    assert not (tmp_path / "figs").exists()


@pytest.mark.slow  # sweeps and plots
def test_default_marks_only_the_package_default_not_what_a_scenario_set(tmp_path):
    """A scenario of the user's that sets forecast.noise_std: that value is the scenario's, not
    the default, though neither run gave the key on the command line."""
    scenario = tmp_path / "conf" / "scenario"
    scenario.mkdir(parents=True)
    (scenario / "calm.yaml").write_text(
        "# @package _global_\ndefaults:\n  - override /env/current: rotating\n  - override /env/field: hotspot\n"
        "env:\n  name: calm\nforecast:\n  noise_std: 0.0\n")
    a = run_cli(["run", *TINY, "hydra.run.dir=A"], tmp_path)
    b = run_cli(["run", "--config-dir", str(tmp_path / "conf"), "scenario=calm", *TINY, "hydra.run.dir=B"], tmp_path)
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    r = run_cli(["plot", "A", "B", "--out", "figs"], tmp_path)
    assert r.returncode == 0, r.stderr
    groups = sorted(pd.read_csv(tmp_path / "figs" / "summary.csv")["group"].unique())
    assert groups == ["scenario=calm, noise_std=0", "scenario=paper (default), noise_std=0.447 (default)"]
