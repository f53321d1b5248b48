"""The hotspot ground truth and its motion with the current."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stmcts.world.currents import Current

#: Σ = σ² I with σ² chosen so that an all-zero estimate of the hotspot at m_0 = (0, -50) has RMSE
#: 2.55e-4 on the 1 m grid over [-75, 75]², the paper's "0.000255" (Sec. V-B).
CALIBRATED_VARIANCE = 53.673


@dataclass(frozen=True)
class Hotspot:
    """f_t(x) = N(x; m_t, σ² I): a normalised 2-D Gaussian density [1/m²]."""

    variance: float = CALIBRATED_VARIANCE

    def __call__(self, xy: np.ndarray, mean: np.ndarray) -> np.ndarray:
        """Density at points xy (..., 2) for hotspot centre `mean` (2,)."""
        d = np.asarray(xy, dtype=float) - np.asarray(mean, dtype=float)
        r2 = np.sum(d * d, axis=-1)
        return np.exp(-0.5 * r2 / self.variance) / (2.0 * np.pi * self.variance)


def advance(mean: np.ndarray, current: Current, t: int) -> np.ndarray:
    """Hotspot motion, Eq. (10): m_{t+1} = m_t + v(t, m_t)."""
    mean = np.asarray(mean, dtype=float)
    return mean + current(t, mean[None, :])[0]
