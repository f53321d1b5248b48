"""The ``forecast_error`` column of metrics.parquet: the planner's velocity at the nearest
hotspot's centre against the true current's there; and short missions with the transport
model's correlated displacement errors."""

import dataclasses

import numpy as np
import pytest

from stmcts.config import Config, ForecastConfig, MissionConfig
from stmcts.mission import run_mission
from stmcts.models.transport import TransportModel
from stmcts.planners.mpts import MPTS
from stmcts.world.currents import RotatingUniformCurrent


def cfg(error="bias", std=0.0, rho=0.0, model=None, steps=3):
    return Config(seed=2, mission=MissionConfig(steps=steps, actions_per_step=2), planner=MPTS(iterations=10),
                  forecast=ForecastConfig(noise_std=std, error=error, error_persistence=rho),
                  model=model if model is not None else {"_target_": "stmcts.models.window.WindowModel"})


@pytest.mark.parametrize("error", ["cell", "field", "bias"])
def test_zero_with_a_perfect_forecast(error):
    m = run_mission(cfg(error, 0.0)).metrics
    assert [r["forecast_error"] for r in m] == [0.0] * len(m)


def test_bias_is_the_norm_of_the_steps_error():
    """With ``bias`` the error is one vector a step, e_t: its norm, whatever the point; the AR(1)
    recursion e_t = ρ e_{t−1} + √(1 − ρ²) ξ_t recomputed here from the innovations."""
    from stmcts.world.forecast import ForecastCurrent
    from stmcts.world.grid import Grid
    from stmcts.world.streams import STREAM_FORECAST, spawn_streams

    rho, std = 0.8, 2.0
    m = run_mission(cfg("bias", std, rho, steps=4)).metrics
    fc = ForecastCurrent(RotatingUniformCurrent(), Grid(), spawn_streams(2)[STREAM_FORECAST], std, "bias", 30.0, rho)
    e = np.zeros(2)
    for t, row in enumerate(m):
        xi = fc.innovation(t)[0, 0]
        e = xi if t == 0 else rho * e + np.sqrt(1 - rho * rho) * xi
        assert row["forecast_error"] == pytest.approx(np.linalg.norm(e), rel=1e-12)


@pytest.mark.parametrize("error", ["cell", "field", "bias"])
def test_missions_with_correlated_displacement(error):
    """A short mission of each error model runs and is reproducible; its metrics differ from the
    age noise's."""
    def metrics(displacement):
        return run_mission(cfg(error, 1.0, 0.5, TransportModel(memory=3, displacement=displacement))).metrics

    def untimed(rows):
        return [{k: v for k, v in r.items() if k != "plan_seconds"} for r in rows]

    a, b, c = metrics("correlated"), metrics("correlated"), metrics("independent")
    assert untimed(a) == untimed(b)
    assert all(np.isfinite(r["nlpd"]) for r in a)
    assert [r["rmse"] for r in a] != [r["rmse"] for r in c]


def test_the_oracle_plans_with_the_truth():
    """The column is the velocity the planner uses: the oracle's is the true current's."""
    from stmcts.planners.oracle import Oracle

    c = cfg("bias", 2.0, 0.9)
    m = run_mission(dataclasses.replace(c, planner=Oracle(iterations=10))).metrics
    assert [r["forecast_error"] for r in m] == [0.0] * len(m)
    assert all(r["forecast_error"] > 0.0 for r in run_mission(c).metrics)
