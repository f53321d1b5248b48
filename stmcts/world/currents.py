"""Ocean currents v(t, x) [m per time step]."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class Current(Protocol):
    """A vector field v(t, x) [m per time step]; xy is (n, 2), the result (n, 2)."""

    def __call__(self, t: int, xy: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class RotatingUniformCurrent:
    """The paper's current (Eq. 9 without noise): the same everywhere, turning once per period.

    v(t) = speed * (cos 2π(t mod P)/P, sin 2π(t mod P)/P).
    """

    speed: float = 5.0
    period: int = 60

    def __call__(self, t: int, xy: np.ndarray) -> np.ndarray:
        a = 2.0 * np.pi * (t % self.period) / self.period
        n = np.asarray(xy).reshape(-1, 2).shape[0]
        return np.broadcast_to(self.speed * np.array([np.cos(a), np.sin(a)]), (n, 2)).copy()


@dataclass(frozen=True)
class VortexCurrent:
    """A steady solid-body vortex about `centre`: v(x) = ω ẑ × (x − c), capped at `max_speed`.

    A spatially varying example; with centre (0, 0) and ω = 2π/60 it carries a hotspot at
    radius 50 m round the same circle as the paper's current, but shears a wide blob.
    """

    centre: tuple[float, float] = (0.0, 0.0)
    omega: float = 2.0 * np.pi / 60.0
    max_speed: float = 10.0

    def __call__(self, t: int, xy: np.ndarray) -> np.ndarray:
        d = np.asarray(xy, dtype=float).reshape(-1, 2) - np.asarray(self.centre)
        v = self.omega * np.column_stack([-d[:, 1], d[:, 0]])
        speed = np.linalg.norm(v, axis=1, keepdims=True)
        return v * np.minimum(1.0, self.max_speed / np.maximum(speed, 1e-300))
