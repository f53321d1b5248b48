"""Ocean currents v(t, x) [m per time step].

A current is any object with ``__call__(t, xy) -> (n, 2)``; the built-in ones are frozen
dataclasses whose fields are their config keys (``env.current.*``, chosen with
``env/current=NAME`` or a scenario).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from stmcts.components import check, finite, speed


class Current(Protocol):
    """A vector field v(t, x) [m per time step]; xy is (n, 2), the result (n, 2)."""

    def __call__(self, t: int, xy: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class RotatingUniformCurrent:
    """The paper's current (Eq. 9 without noise): the same everywhere, turning once per period.

    v(t) = speed * (cos 2π(t mod P)/P, sin 2π(t mod P)/P).
    """

    speed: float = 5.0  # [m per time step]
    period: int = 60  # [time steps per revolution]

    def __post_init__(self) -> None:
        speed("speed", self.speed, zero=True)
        check(isinstance(self.period, int) and self.period >= 1, "period", self.period, "an integer >= 1")

    def __call__(self, t: int, xy: np.ndarray) -> np.ndarray:
        a = 2.0 * np.pi * (t % self.period) / self.period
        n = np.asarray(xy).reshape(-1, 2).shape[0]
        return np.broadcast_to(self.speed * np.array([np.cos(a), np.sin(a)]), (n, 2)).copy()


@dataclass(frozen=True)
class VortexCurrent:
    """A steady solid-body vortex about `centre`: v(x) = ω ẑ × (x − c), ω = 2π/period, capped at
    `max_speed`.

    A spatially varying example; with centre (0, 0) and a period of 60 steps it carries a
    hotspot at radius 50 m round the same circle as the paper's current, but shears a wide blob.
    """

    centre: tuple[float, float] = (0.0, 0.0)  # [m]
    period: float = 60.0  # [time steps per revolution]
    max_speed: float = 10.0  # [m per time step]

    def __post_init__(self) -> None:
        check(all(finite(v) for v in self.centre), "centre", self.centre, "two finite numbers [x, y]")
        check(finite(self.period) and self.period >= 1e-6, "period", self.period, "a number of steps >= 1e-6")  # ω = 2π/period stays finite
        speed("max_speed", self.max_speed)

    @property
    def omega(self) -> float:
        return 2.0 * np.pi / self.period

    def __call__(self, t: int, xy: np.ndarray) -> np.ndarray:
        d = np.asarray(xy, dtype=float).reshape(-1, 2) - np.asarray(self.centre)
        v = self.omega * np.column_stack([-d[:, 1], d[:, 0]])
        speed = np.linalg.norm(v, axis=1, keepdims=True)
        return v * np.minimum(1.0, self.max_speed / np.maximum(speed, 1e-300))


def peak_speed(current: Current, bounds: tuple[float, float], times: range, n: int = 61) -> float:
    """Largest speed [m per step] of a current on an n × n grid over the field, at the given times."""
    axis = np.linspace(bounds[0], bounds[1], n)
    gx, gy = np.meshgrid(axis, axis)
    xy = np.column_stack([gx.ravel(), gy.ravel()])
    return max(float(np.max(np.hypot(*current(t, xy).T))) for t in times)
