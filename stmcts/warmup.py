"""Compile the compiled code once (or load it from Numba's cache) before it is needed.

``python -m stmcts.warmup`` (or ``python -m stmcts.planners.core``) runs :func:`warm_up`; ``make``
does, after an install, so that the first mission does not pay for the compile, and so does a
sweep before its jobs start (:func:`stmcts.planners.tree.compiled_search`). It sits beside the
planners, which call it on first use, and imports nothing above them.
"""

from __future__ import annotations

import time

import numpy as np


def warm_up(ahead: bool = True) -> float:
    """Compile (or load from Numba's cache) every specialisation the planners use: UCT's [ARV]
    and the Pareto planners' [hotspot, ARV] searches, uncompressed and compressed, and the
    predictor's splatting. Returns the seconds it took. A compile uses two cores with `ahead`
    (:func:`stmcts.planners.core.helper_process`)."""
    from stmcts import splat
    from stmcts.gp import GaussianProcess
    from stmcts.planners import core
    from stmcts.planners.problem import PathProblem
    from stmcts.planners.search import SearchParams, Selection
    from stmcts.primitives import PrimitiveLibrary
    from stmcts.rewards import PathInformation
    from stmcts.world.grid import Grid

    start = time.perf_counter()
    with core.helper_process(ahead):
        lib = PrimitiveLibrary.build()  # the default primitives: Numba specialises on types, not sizes
        rng = np.random.default_rng(0)
        X = rng.uniform(-10, 10, (300, 2))
        grid = Grid(-20, 20, 1.0)
        field = np.zeros(grid.shape)
        splat.splat(np.ones((3, 3)), np.zeros((3, 3, 2)), 1.0, 0.5, np.zeros((3, 3)))
        for n in (20, 300):
            gp = GaussianProcess().fit(X[:n], rng.standard_normal(n))
            info = PathInformation(gp, lib, centre=np.zeros(2), compress_above=256)
            for f, sel in ((None, Selection.ucb1), (field, Selection.pareto_ucb)):
                problem = PathProblem(lib, (-20.0, 20.0), info, f, grid)
                core.search(problem, np.zeros(3), SearchParams(iterations=3, selection=sel), rng)
    return time.perf_counter() - start


def main() -> None:
    print(f"stmcts: compiled search ready in {warm_up():.1f} s")


if __name__ == "__main__":
    main()
