"""The one stateful loop: truth ↔ sensor ↔ model ↔ planner (Sec. V-A).

Each time step t: the truth is f_t for the whole step; the robot takes ``actions_per_step``
actions, each one plan → execute a primitive → sample along it → refit the model; then the
metrics of step t are recorded and the hotspot moves, m_{t+1} = m_t + v(t, m_t).
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from stmcts.config import Config, CurrentKind
from stmcts.world.currents import RotatingUniformCurrent, VortexCurrent
from stmcts.world.fields import Hotspot, advance
from stmcts.world.forecast import ForecastCurrent
from stmcts.world.grid import Grid, rmse
from stmcts.world.sensor import Sensor
from stmcts.world.streams import STREAM_FORECAST, STREAM_PLANNER, STREAM_SENSOR, spawn_streams
from stmcts.gp import Bounds, GaussianProcess
from stmcts.planners import SELECTION, Planner, PlannerKind, SearchParams
from stmcts.primitives import PrimitiveLibrary

class MissionError(RuntimeError):
    """The mission cannot go on (e.g. no primitive fits in the field); the message says why."""


@dataclass
class MissionLog:
    """Rows of the run's tables, appended as the mission goes (plain lists of dicts)."""

    metrics: list[dict] = field(default_factory=list)
    trajectory: list[dict] = field(default_factory=list)
    samples: list[dict] = field(default_factory=list)
    snapshots: dict[int, dict[str, np.ndarray]] = field(default_factory=dict)
    grid: Grid | None = None


def make_current(cfg: Config):
    c = cfg.env.current
    if c.kind is CurrentKind.rotating:
        return RotatingUniformCurrent(speed=c.speed, period=c.period)
    return VortexCurrent(omega=2.0 * np.pi / c.period, max_speed=c.max_speed)


def make_forecast(cfg: Config, current, grid: Grid, stream: np.random.SeedSequence) -> ForecastCurrent:
    f = cfg.forecast
    return ForecastCurrent(current, grid, stream, f.noise_std, f.error, f.error_lengthscale, f.error_persistence)


def make_gp(cfg: Config) -> GaussianProcess:
    g = cfg.gp
    bounds = Bounds(tuple(g.lengthscale_bounds), tuple(g.signal_var_bounds), tuple(g.noise_var_bounds))
    return GaussianProcess(g.lengthscale, g.signal_var, g.noise_var, g.normalize_y, center_y=g.center_y, bounds=bounds)


def make_library(cfg: Config) -> PrimitiveLibrary:
    p = cfg.primitives
    return PrimitiveLibrary.build(p.count, p.radius, p.turning_radius, p.sample_spacing, p.divisions)


def make_planner(cfg: Config, library: PrimitiveLibrary, grid: Grid, forecast: ForecastCurrent) -> Planner:
    p = cfg.planner
    hotspot_floor = p.scale_floor * cfg.sensor.noise_std  # per edge, in the field's units
    params = SearchParams(
        iterations=p.iterations, rollout_depth=p.rollout_depth, selection=SELECTION[p.kind], final=p.final,
        exploration=p.exploration, time_budget_ms=p.time_budget_ms, backup=p.backup, horizon=p.horizon,
        tie_tolerance=p.tie_tolerance, span_floor=(hotspot_floor, 0.0) if p.kind is not PlannerKind.uct else (),
    )
    return Planner(
        kind=p.kind, params=params, library=library, grid=grid, bounds=tuple(cfg.env.bounds),
        lookahead=p.lookahead, predictor=cfg.predictor.kind, condition_on_path=p.arv_condition_on_path,
        forecast_on_grid=forecast.on_grid if p.kind is PlannerKind.mpts else None,
    )


def _recover(library: PrimitiveLibrary, pose: np.ndarray, lo: float, hi: float, divisions: int) -> np.ndarray:
    """Turn in place by 2π/divisions until some primitive is valid."""
    for k in range(1, divisions + 1):
        turned = pose.copy()
        turned[2] = (pose[2] + 2.0 * np.pi * k / divisions + np.pi) % (2.0 * np.pi) - np.pi
        if library.valid(turned, lo, hi).any():
            return turned
    raise MissionError(
        f"no primitive is valid at ({pose[0]:g}, {pose[1]:g}) in any heading: env.bounds is too small for "
        "primitives.radius"
    )


def run_mission(
    cfg: Config,
    on_step: Callable[[MissionLog], None] | None = None,
    progress: bool = False,
) -> MissionLog:
    """Run one mission from a validated :class:`Config` and return its tables.

    ``on_step`` is called with the log after every completed time step (the runner writes the
    parquet files there, so an interrupted run keeps what it finished).
    """
    lo, hi = cfg.env.bounds
    grid = Grid(lo, hi, cfg.env.grid_spacing)
    grid_pts = grid.points()
    ss = spawn_streams(cfg.seed)
    planner_rng = np.random.Generator(np.random.PCG64(ss[STREAM_PLANNER]))
    current = make_current(cfg)
    forecast = make_forecast(cfg, current, grid, ss[STREAM_FORECAST])
    hotspot = Hotspot(cfg.env.hotspot.variance)
    sensor = Sensor(cfg.sensor.noise_std, ss[STREAM_SENSOR])
    library = make_library(cfg)
    planner = make_planner(cfg, library, grid, forecast)
    gp = make_gp(cfg)

    pose = np.array([*cfg.robot.start, cfg.robot.heading], dtype=float)
    mean = np.array(cfg.env.hotspot.mean0, dtype=float)
    window: deque[tuple[np.ndarray, np.ndarray, int]] = deque(maxlen=cfg.gp.window)  # (X, y, step)
    kept = [0.0, 0]  # with gp.window=null: sum of the samples' steps, and their number
    log = MissionLog(grid=grid)
    snapshot_steps = set(cfg.output.snapshot_steps)
    planner_name = str(cfg.planner.kind)

    steps = range(cfg.mission.steps)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=cfg.mission.steps, desc=f"{planner_name} seed {cfg.seed}", unit="step", leave=False)
    for t in steps:
        plan_seconds = 0.0
        iterations = 0
        for s in range(cfg.mission.actions_per_step):
            tic = time.perf_counter()
            if cfg.gp.window is None:
                data_time = kept[0] / kept[1] if kept[1] else None
            else:
                n_kept = sum(w[0].shape[0] for w in window)
                data_time = sum(w[2] * w[0].shape[0] for w in window) / n_kept if n_kept else None
            decision = planner.plan(gp, pose, t, s, planner_rng, data_time=data_time)
            result = decision.result
            peak = decision.field_peak or (np.nan, np.nan)
            plan_seconds += time.perf_counter() - tic
            iterations += result.iterations
            if result.action < 0:
                pose = _recover(library, pose, lo, hi, cfg.primitives.divisions)
                X = np.zeros((0, 2))
                reward = np.full(2, np.nan)
            else:
                k = result.action
                X = library.place_points(pose, k)
                pose = library.end_pose(pose, k)
                r = result.child_rewards[k]
                reward = r if r.size == 2 else np.array([np.nan, r[0]])
            y = sensor.observe(hotspot(X, mean), t, s)
            kept[0] += t * X.shape[0]
            kept[1] += X.shape[0]
            if cfg.gp.window is None and not cfg.gp.optimize:
                gp.update(X, y)  # every sample kept, θ fixed: a rank-m update of the factor
            else:
                window.append((X, y, t))
                Xw = np.vstack([w[0] for w in window])
                yw = np.concatenate([w[1] for w in window])
                gp.fit(Xw, yw, optimize=cfg.gp.optimize and Xw.shape[0] > 0)
            log.trajectory.append(
                dict(
                    step=t, action=s, primitive=int(result.action), x=pose[0], y=pose[1], heading=pose[2],
                    reward_hotspot=float(reward[0]), reward_arv=float(reward[1]), front_size=result.front_size,
                    iterations=result.iterations, tree_nodes=result.nodes, tree_depth=result.max_depth,
                    n_samples=int(X.shape[0]), field_peak_x=float(peak[0]), field_peak_y=float(peak[1]),
                )
            )
            log.samples.extend(dict(step=t, action=s, x=float(a), y=float(b), value=float(v)) for (a, b), v in zip(X, y))
        estimate = gp.predict_mean_grid(grid.axis).ravel()
        truth = hotspot(grid_pts, mean)
        log.metrics.append(
            dict(
                planner=planner_name, seed=cfg.seed, step=t, rmse=rmse(estimate, truth),
                distance=float(np.hypot(pose[0] - mean[0], pose[1] - mean[1])),
                robot_x=pose[0], robot_y=pose[1], robot_heading=pose[2], hotspot_x=mean[0], hotspot_y=mean[1],
                n_samples=gp.n, lengthscale=gp.lengthscale, signal_var=gp.signal_var, noise_var=gp.noise_var,
                y_scale=gp.y_scale_, log_marginal_likelihood=gp.log_marginal_likelihood(),
                optimizer_ok=gp.optimizer_ok_, plan_seconds=plan_seconds, iterations=iterations,
            )
        )
        if t in snapshot_steps:
            log.snapshots[t] = dict(truth=truth.reshape(grid.shape), estimate=estimate.reshape(grid.shape))
        if on_step is not None:
            on_step(log)
        if bar is not None:
            bar.update(1)
        mean = advance(mean, current, t)
    if bar is not None:
        bar.close()
    return log
