"""Configuration schemas (one dataclass per component), stored in Hydra's ConfigStore.

YAML files in ``conf/`` only select and override; every key, type and default lives here, and
every range check is in a ``__post_init__`` that runs when :func:`to_config` converts the
composed config to these objects. Errors are :class:`ConfigError`: one line naming the key, the
bad value and what is allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Optional

from stmcts.planners import Backup, FinalRule, PlannerKind
from stmcts.predictor import PredictorKind
from stmcts.world.forecast import ForecastError


class ConfigError(ValueError):
    """A bad configuration value; the message is one line a user can act on."""


def _check(ok: bool, key: str, value: Any, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"{key}={value!r} is not allowed: {allowed}")


def _finite(x: float) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def _positive(key: str, value: float) -> None:
    _check(_finite(value) and value > 0, key, value, "must be a finite number > 0")


MAX_LOOKAHEAD = 1000  # steps; each step of look-ahead keeps one forecast field (~0.4 MB on the paper's grid)
MAX_HORIZON = 1000  # edges


class CurrentKind(StrEnum):
    rotating = "rotating"  # the paper's uniform current turning once per period
    vortex = "vortex"  # a steady, spatially varying solid-body vortex


@dataclass
class HotspotConfig:
    mean0: list[float] = field(default_factory=lambda: [0.0, -50.0])
    variance: float = 53.673  # σ² [m²]; gives the paper's all-zero RMSE of 2.55e-4

    def __post_init__(self) -> None:
        _check(len(self.mean0) == 2 and all(_finite(v) for v in self.mean0), "env.hotspot.mean0", self.mean0, "two finite numbers [x, y]")
        _positive("env.hotspot.variance", self.variance)


@dataclass
class CurrentConfig:
    kind: CurrentKind = CurrentKind.rotating
    speed: float = 5.0  # [m per time step]
    period: int = 60  # [time steps per revolution]
    max_speed: float = 10.0  # vortex only: speed cap [m per time step]

    def __post_init__(self) -> None:
        _check(_finite(self.speed) and self.speed >= 0, "env.current.speed", self.speed, "must be a finite number >= 0")
        _check(self.period >= 1, "env.current.period", self.period, "must be an integer >= 1")
        _positive("env.current.max_speed", self.max_speed)


@dataclass
class EnvConfig:
    bounds: list[float] = field(default_factory=lambda: [-75.0, 75.0])  # the field is bounds² [m]
    grid_spacing: float = 1.0  # evaluation / prediction grid [m]
    hotspot: HotspotConfig = field(default_factory=HotspotConfig)
    current: CurrentConfig = field(default_factory=CurrentConfig)

    def __post_init__(self) -> None:
        b = self.bounds
        _check(len(b) == 2 and all(_finite(v) for v in b) and b[0] < b[1], "env.bounds", b, "[lo, hi] with finite lo < hi")
        _positive("env.grid_spacing", self.grid_spacing)
        _check(self.grid_spacing <= (b[1] - b[0]) / 2, "env.grid_spacing", self.grid_spacing, "at most half the field's width")


@dataclass
class ForecastConfig:
    # The paper's N(0, 0.2) read as variance 0.2: std = sqrt(0.2) [m per time step], per component.
    noise_std: float = 0.4472135954999579
    # cell: i.i.d. per grid cell and step (the paper's literal reading, +experiment=paper);
    # field: a smooth Gaussian random field with correlation length error_lengthscale; bias: one
    # vector per step. Default field: measured, cell error averages out over the hotspot and
    # barely moves its predicted centre, whatever noise_std is (docs/forecast-error.md).
    error: ForecastError = ForecastError.field
    error_lengthscale: float = 30.0  # [m], field only
    error_persistence: float = 0.0  # AR(1) ρ between steps, marginal std kept; 0: independent steps

    def __post_init__(self) -> None:
        _check(_finite(self.noise_std) and self.noise_std >= 0, "forecast.noise_std", self.noise_std, "must be a finite number >= 0")
        _positive("forecast.error_lengthscale", self.error_lengthscale)
        p = self.error_persistence
        _check(_finite(p) and 0 <= p < 1, "forecast.error_persistence", p, "a number in [0, 1)")


@dataclass
class RobotConfig:
    start: list[float] = field(default_factory=lambda: [-20.0, -40.0])  # [m]
    heading: float = 1.5707963267948966  # [rad]; north, i.e. not pointed at the hotspot

    def __post_init__(self) -> None:
        _check(len(self.start) == 2 and all(_finite(v) for v in self.start), "robot.start", self.start, "two finite numbers [x, y]")
        _check(_finite(self.heading), "robot.heading", self.heading, "a finite angle in radians")


@dataclass
class PrimitivesConfig:
    count: int = 11  # primitives kept (those nearest straight ahead)
    divisions: int = 16  # endpoints evenly dividing the circle before the ones behind are dropped
    radius: float = 2.5  # endpoint circle [m]
    turning_radius: float = 0.5  # Dubins minimum turning radius [m]; keeps paths at 2.5-3.1 m
    sample_spacing: float = 0.5  # [m] between samples along a path

    def __post_init__(self) -> None:
        _check(self.divisions >= 2, "primitives.divisions", self.divisions, "an integer >= 2")
        _check(1 <= self.count < self.divisions, "primitives.count", self.count, f"an integer in [1, primitives.divisions={self.divisions})")
        _positive("primitives.radius", self.radius)
        _positive("primitives.turning_radius", self.turning_radius)
        _positive("primitives.sample_spacing", self.sample_spacing)


@dataclass
class SensorConfig:
    noise_std: float = 1e-5  # next to a peak density of 3e-3

    def __post_init__(self) -> None:
        _check(_finite(self.noise_std) and self.noise_std >= 0, "sensor.noise_std", self.noise_std, "must be a finite number >= 0")


@dataclass
class MissionConfig:
    steps: int = 60
    actions_per_step: int = 5

    def __post_init__(self) -> None:
        _check(self.steps >= 1, "mission.steps", self.steps, "an integer >= 1")
        _check(self.actions_per_step >= 1, "mission.actions_per_step", self.actions_per_step, "an integer >= 1")


@dataclass
class PlannerConfig:
    kind: PlannerKind = PlannerKind.mpts
    iterations: int = 200
    rollout_depth: int = 2
    exploration: float = 1.0  # UCT's c
    final: FinalRule = FinalRule.pareto_front
    # 'action_index' (the paper: τ = s from the estimate), 'data_age' (to t + s from the time of
    # the model's data), or a fixed integer τ
    lookahead: str = "action_index"
    arv_condition_on_path: bool = True
    time_budget_ms: Optional[float] = None
    # sum (the paper): a node's return sums the edges from its own down to the end of the rollout;
    # horizon: every simulation covers `horizon` edges from the root (null: 1 + rollout_depth)
    backup: Backup = Backup.sum
    horizon: Optional[int] = None
    # Values the search compares (normalised returns, UCB values) that differ by less than this
    # are ties, broken by the planner's rng; 0: exact comparisons.
    tie_tolerance: float = 1e-6
    # Floor on the hotspot objective's span per edge, in units of sensor.noise_std: spreads of the
    # (predicted) field below it are not worth steering for. 0: none (scale-free, the paper).
    scale_floor: float = 0.0

    def __post_init__(self) -> None:
        _check(self.iterations >= 1, "planner.iterations", self.iterations, "an integer >= 1")
        _check(self.rollout_depth >= 0, "planner.rollout_depth", self.rollout_depth, "an integer >= 0")
        _check(_finite(self.exploration) and self.exploration >= 0, "planner.exploration", self.exploration, "a finite number >= 0")
        la = self.lookahead
        _check(la in ("action_index", "data_age") or (la.isdigit() and int(la) <= MAX_LOOKAHEAD), "planner.lookahead", la,
               f"'action_index', 'data_age' or an integer in [0, {MAX_LOOKAHEAD}]")
        if self.horizon is not None:
            _check(1 <= self.horizon <= MAX_HORIZON, "planner.horizon", self.horizon, f"null or an integer in [1, {MAX_HORIZON}]")
        t = self.tie_tolerance
        _check(_finite(t) and 0 <= t <= 0.01, "planner.tie_tolerance", t, "a number in [0, 0.01]")
        _check(_finite(self.scale_floor) and self.scale_floor >= 0, "planner.scale_floor", self.scale_floor, "a finite number >= 0")
        if self.time_budget_ms is not None:
            _check(_finite(self.time_budget_ms) and self.time_budget_ms >= 0, "planner.time_budget_ms", self.time_budget_ms, "null or a finite number >= 0")


@dataclass
class PredictorConfig:
    kind: PredictorKind = PredictorKind.median_shift


@dataclass
class GPConfig:
    window: Optional[int] = 5  # model memory in actions; null keeps every sample
    # Refit (σ_f², l, σ_n²) by maximum likelihood after every action (the paper's reading).
    # Off by default: measured, it loses the hotspot for every planner (README, "Reading the
    # paper"); the initial values below are then the model's hyperparameters.
    optimize: bool = False
    lengthscale: float = 10.0  # initial l [m]
    signal_var: float = 1.0  # initial σ_f² (normalised units)
    noise_var: float = 0.01  # initial σ_n² (normalised units)
    normalize_y: bool = True
    center_y: bool = False  # False: scale only, so far from data the estimate reverts to 0
    lengthscale_bounds: list[float] = field(default_factory=lambda: [0.5, 150.0])
    signal_var_bounds: list[float] = field(default_factory=lambda: [1e-3, 1e3])
    noise_var_bounds: list[float] = field(default_factory=lambda: [1e-6, 10.0])

    def __post_init__(self) -> None:
        if self.window is not None:
            _check(self.window >= 1, "gp.window", self.window, "null or an integer >= 1")
        for key in ("lengthscale", "signal_var", "noise_var"):
            _positive(f"gp.{key}", getattr(self, key))
            lo_hi = getattr(self, f"{key}_bounds")
            _check(
                len(lo_hi) == 2 and all(_finite(v) for v in lo_hi) and 0 < lo_hi[0] <= lo_hi[1],
                f"gp.{key}_bounds", lo_hi, "[lo, hi] with 0 < lo <= hi",
            )


@dataclass
class OutputConfig:
    snapshot_steps: list[int] = field(default_factory=lambda: [15, 30, 45, 59])
    progress: Optional[bool] = None  # null: a progress bar only in an interactive terminal
    # A job whose folder already holds a completed run with the same overrides is skipped, so
    # rerunning a sweep into the same hydra.sweep.dir finishes only what is missing.
    resume: bool = True


@dataclass
class Config:
    seed: int = 0
    env: EnvConfig = field(default_factory=EnvConfig)
    forecast: ForecastConfig = field(default_factory=ForecastConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    primitives: PrimitivesConfig = field(default_factory=PrimitivesConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    predictor: PredictorConfig = field(default_factory=PredictorConfig)
    gp: GPConfig = field(default_factory=GPConfig)
    output: OutputConfig = field(default_factory=OutputConfig)

    def __post_init__(self) -> None:
        _check(self.seed >= 0, "seed", self.seed, "an integer >= 0")
        lo, hi = self.env.bounds
        x, y = self.robot.start
        _check(lo <= x <= hi and lo <= y <= hi, "robot.start", self.robot.start, f"a point inside env.bounds=[{lo}, {hi}]²")
        mx, my = self.env.hotspot.mean0
        _check(lo <= mx <= hi and lo <= my <= hi, "env.hotspot.mean0", self.env.hotspot.mean0, f"a point inside env.bounds=[{lo}, {hi}]²")
        # Snapshot steps past the end of a shorter mission are simply not reached.
        _check(all(s >= 0 for s in self.output.snapshot_steps), "output.snapshot_steps", self.output.snapshot_steps, "integers >= 0")


def register_configs() -> None:
    """Store the schema at the root of the ConfigStore (a schema inside a group would show up
    as a selectable option)."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name="schema", node=Config)


def to_config(cfg: Any) -> Config:
    """Convert a composed DictConfig to :class:`Config`, running every range check."""
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    unknown = _unknown_keys(cfg, Config)
    if unknown:  # Hydra lets `+key=value` add keys even to a structured config
        raise ConfigError(unknown_key_message(unknown[0]))
    try:
        obj = OmegaConf.to_object(cfg)
    except OmegaConfBaseException as e:  # type errors, missing values
        raise ConfigError(_omegaconf_message(e)) from None
    if not isinstance(obj, Config):
        raise ConfigError("the composed config is not an stmcts Config")
    return obj


def unknown_key_message(dotted: str) -> str:
    """'unknown key X; allowed: ...' listing the schema's keys beside X."""
    import dataclasses

    node: type = Config
    parts = dotted.split(".")
    for p in parts[:-1]:
        f = {f.name: f for f in dataclasses.fields(node)}.get(p)
        sub = f.default_factory() if f is not None and callable(f.default_factory) else None
        if not dataclasses.is_dataclass(sub):
            return f"unknown key '{dotted}'"
        node = type(sub)
    prefix = ".".join(parts[:-1])
    allowed = ", ".join(f"{prefix + '.' if prefix else ''}{f.name}" for f in dataclasses.fields(node))
    return f"unknown key '{dotted}'; allowed: {allowed}"


def _unknown_keys(node: Any, schema: type, prefix: str = "") -> list[str]:
    """Dotted keys of a composed config that the dataclass schema does not define."""
    import dataclasses

    fields = {f.name: f for f in dataclasses.fields(schema)}
    out = []
    for key in node.keys():
        name = f"{prefix}{key}"
        f = fields.get(key)
        if f is None:
            out.append(name)
        elif callable(f.default_factory) and dataclasses.is_dataclass(sub := f.default_factory()):
            out.extend(_unknown_keys(node[key], type(sub), name + "."))
    return out


def _omegaconf_message(e: Exception) -> str:
    key = getattr(e, "full_key", None)
    msg = str(e).splitlines()[0] if str(e) else type(e).__name__
    return f"{key}: {msg}" if key and key not in msg else msg
