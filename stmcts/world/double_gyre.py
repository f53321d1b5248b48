"""The standard double gyre (Shadden et al. 2005), scaled onto the field.

In its own units, on [0, 2] × [0, 1]:

    ψ(x, y, τ) = A sin(π f(x, τ)) sin(π y),   f(x, τ) = ε sin(ωτ) x² + (1 − 2ε sin(ωτ)) x,
    u = −∂ψ/∂y = −πA sin(πf) cos(πy),          v = ∂ψ/∂x = πA cos(πf) sin(πy) ∂f/∂x,

A = 0.1, ε = 0.25, ω = 2π/10: two counter-rotating gyres whose dividing line sways left and
right with period 10.

Scaling. The field [lo, hi]² is mapped onto [0, 2] × [0, 1] axis by axis, x_nd = 2(x − lo)/W,
y_nd = (y − lo)/W with W = hi − lo, so each gyre fills half the field (W/2 wide, W tall), and
one unit of the flow's time τ lasts `time_scale` steps. Velocities are dx/dt: u scaled by
(W/2)/time_scale, v by W/time_scale. An affine map of the coordinates keeps the flow
divergence-free. The time scale is set from `peak_speed`, the largest speed over the field and
one period (5 m/step by default, the paper's current's speed); at W = 150 m that makes one
unit of τ about 15 steps, so the gyres sway with a period of about 150 steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stmcts.components import check, finite, speed


@dataclass(frozen=True)
class DoubleGyre:
    """v(t, x) of the double gyre on the field `domain` = [lo, hi] (applied to both axes)."""

    domain: tuple[float, float] = (-75.0, 75.0)  # [m]; scenarios set it to env.bounds
    peak_speed: float = 5.0  # [m per time step]: the largest speed over the field and a period
    A: float = 0.1
    epsilon: float = 0.25
    omega: float = 2.0 * math.pi / 10.0  # [rad per unit of the flow's own time]

    def __post_init__(self) -> None:
        lo, hi = self.domain
        check(finite(lo) and finite(hi) and lo < hi, "domain", self.domain, "[lo, hi] with lo < hi")
        speed("peak_speed", self.peak_speed)
        check(finite(self.A) and 1e-6 <= self.A <= 1e6, "A", self.A, "a number in [1e-6, 1e6]")  # the speeds scale with A, then by 1/A
        check(finite(self.epsilon) and 0 <= self.epsilon < 0.5, "epsilon", self.epsilon, "a number in [0, 0.5)")
        check(finite(self.omega) and 1e-6 <= self.omega <= 1e6, "omega", self.omega, "a number in [1e-6, 1e6] rad per unit of time")
        object.__setattr__(self, "_steps_per_unit", 1.0)
        raw = self._peak_raw()
        object.__setattr__(self, "_steps_per_unit", raw / self.peak_speed)

    @property
    def time_scale(self) -> float:
        """Steps per unit of the flow's own time τ."""
        return self._steps_per_unit

    def _peak_raw(self) -> float:
        """The peak speed with one step per unit of τ, over a fine grid and one period."""
        lo, hi = self.domain
        axis = np.linspace(lo, hi, 121)
        gx, gy = np.meshgrid(axis, axis)
        xy = np.column_stack([gx.ravel(), gy.ravel()])
        period = 2.0 * math.pi / self.omega
        return max(float(np.max(np.hypot(*self._velocity(tau, xy).T))) for tau in np.linspace(0, period, 41))

    def _velocity(self, tau: float, xy: np.ndarray) -> np.ndarray:
        lo, hi = self.domain
        W = hi - lo
        x = 2.0 * (xy[:, 0] - lo) / W
        y = (xy[:, 1] - lo) / W
        s = self.epsilon * math.sin(self.omega * tau)
        f = s * x * x + (1.0 - 2.0 * s) * x
        dfdx = 2.0 * s * x + 1.0 - 2.0 * s
        pa = math.pi * self.A
        u = -pa * np.sin(math.pi * f) * np.cos(math.pi * y)
        v = pa * np.cos(math.pi * f) * np.sin(math.pi * y) * dfdx
        k = 1.0 / self._steps_per_unit  # units of τ per step
        return np.column_stack([u * (W / 2.0) * k, v * W * k])

    def __call__(self, t: int, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return self._velocity(t / self._steps_per_unit, xy)

    def streamfunction(self, t: int, xy: np.ndarray) -> np.ndarray:
        """ψ [m² per step] at points xy (n, 2), in the field's units (for tests and plots)."""
        lo, hi = self.domain
        W = hi - lo
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        x = 2.0 * (xy[:, 0] - lo) / W
        y = (xy[:, 1] - lo) / W
        s = self.epsilon * math.sin(self.omega * t / self._steps_per_unit)
        f = s * x * x + (1.0 - 2.0 * s) * x
        return self.A * np.sin(math.pi * f) * np.sin(math.pi * y) * (W / 2.0) * W / self._steps_per_unit
