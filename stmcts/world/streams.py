"""Random streams: one ``SeedSequence`` per component, spawned from ``SeedSequence(seed)``, and
generators keyed by indices below it.

A keyed generator is a function of (seed, component, key) only. Drawing the forecast error of
step t, or the sensor noise of action s at step t, from its own keyed generator (rather than
consuming one stream in order) makes the draw independent of what happened before: two planners
that chose different paths still see the same noise on the i-th sample of action s at step t.
"""

from __future__ import annotations

import numpy as np

# Stream indices spawned from SeedSequence(seed): one independent stream per component. The
# i-th child of a SeedSequence does not depend on how many are spawned, so a stream added at the
# end leaves the others' draws as they were.
STREAM_FORECAST, STREAM_SENSOR, STREAM_PLANNER, STREAM_WORLD = 0, 1, 2, 3
N_STREAMS = 4


def spawn_streams(seed: int) -> list[np.random.SeedSequence]:
    """Independent seed sequences for the forecast, the sensor, the planner and the world (the
    hotspots' scattered starts)."""
    return np.random.SeedSequence(seed).spawn(N_STREAMS)


def keyed_generator(parent: np.random.SeedSequence, *key: int) -> np.random.Generator:
    """A generator that depends on `parent` and the integer `key` only (not on any draw made
    from `parent` or from other keys)."""
    ss = np.random.SeedSequence(parent.entropy, spawn_key=(*parent.spawn_key, *key))
    return np.random.Generator(np.random.PCG64(ss))
