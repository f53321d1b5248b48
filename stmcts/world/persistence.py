"""The persistence forecast of a current read from files: the latest analysis, a latency old.

A daily analysis product (GlobCurrent, a model's nowcast) says what the current was; a robot
at sea has, at best, yesterday's. Holding the latest analysis it has is the simplest forecast
there is, and its error is the ocean's own change since, not a synthetic draw.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from stmcts.components import ConfigError
from stmcts.world.netcdf import FileCurrent, iso


class PersistenceForecast:
    """The persistence forecast of a file current: at each instant, the latest of its files'
    analyses that is at least `latency` seconds old, held unchanged.

    At step t (instant t · seconds_per_step from the truth's start) it is the truth's file field
    at the latest file time ≤ that instant − `latency`, bilinear in space, not interpolated in
    time. So the forecast of step t uses no analysis later than t's instant − `latency`: made at
    any instant from `latency` before t on, it reads only analyses already made. The truth
    interpolates the same analyses linearly in time, so the forecast's error is the change of the
    real current since the analysis it holds.
    """

    def __init__(self, truth: FileCurrent, latency: float):
        self.truth, self.latency = truth, float(latency)
        begin = truth.start_time - np.timedelta64(int(round(self.latency * 1e9)), "ns")
        try:  # the same steps from `begin`: step t of the mission reads the analyses up to step t of these
            self._history = replace(truth, start=iso(begin))
        except ConfigError as e:
            if e.key != "start":
                raise
            raise ConfigError("forecast.latency", self.latency,
                              f"a latency the files cover: their first analysis must be at least {self.latency:g} s before "
                              f"the mission's start, {iso(truth.start_time)} (a later env.current.start, or a shorter "
                              "latency)") from None
        self._times = self._history.analysis_times  # [s] from `begin`

    @property
    def start_time(self) -> np.datetime64:
        return self.truth.start_time

    def analysis(self, t: int) -> int:
        """The index, among the loaded analyses, of the one held at step t."""
        k = int(np.searchsorted(self._times, float(t) * self.truth.seconds_per_step + 1e-6, side="right")) - 1
        return max(k, 0)

    def analysis_time(self, t: int) -> np.datetime64:
        """The instant of the analysis held at step t."""
        return self._history.start_time + np.timedelta64(int(round(self._times[self.analysis(t)] * 1e9)), "ns")

    def __call__(self, t: int, xy: np.ndarray) -> np.ndarray:
        return self._history.analysis(self.analysis(t), xy)
