"""The compiled search: :func:`stmcts.planners.search.search` on a :class:`PathProblem`, in Numba.

The Python search is the reference and the generic path (any :class:`Problem`, a user's
planner); this package runs the same algorithm for the informative-path-planning problem of one
decision with the tree in preallocated arrays, in the style of mctx. It draws from the planner's
``numpy.random.Generator`` exactly as the reference does (Numba implements NumPy's algorithms
for ``integers``, and :func:`.arrays.shuffle` draws as ``permutation`` does), so with the same
rng the two make the same decisions; their arithmetic differs in the last bits (Cholesky factors
and solves written out here instead of LAPACK's), and the search's tie tolerance keeps that
from deciding anything (tested on the benchmark's decisions and on whole missions).

Each module is the compiled twin of a part of the reference, and says which:

* :mod:`.tree`: the tree, the phases of an iteration and the final action
  (:mod:`stmcts.planners.search`, :meth:`PathProblem.rollout`);
* :mod:`.rules`: the selection and final-action rules, one function each (search's ``_ucb1``,
  ``_pareto_ucb``, ``_final_*``);
* :mod:`.arv`: the ARV given the data and the path (:class:`stmcts.rewards.PathInformation`);
* :mod:`.linalg`: the kernel, Cholesky factors and solves; :mod:`.fronts`: Pareto fronts and
  ties (:mod:`stmcts.pareto`); :mod:`.geometry`: primitives and tabulated fields;
* :mod:`.arrays`: allocation and the rng's draws; :mod:`.packs`: the named tuples the phases
  take; :mod:`.jit`: the compile's options and the cache's key; :mod:`.cache`: the compile on
  two cores and the cache's check.

Here: :func:`search`, which packs a :class:`PathProblem` for :func:`.tree.search_core`. The
compile, once (:func:`stmcts.warmup.warm_up`, on two cores), is cached on disk; later imports
load it in under a second.
"""

from __future__ import annotations

import numpy as np

from stmcts.jitcache import compiling
from stmcts.planners.core.cache import _ahead_signatures, _cached, _clear_stale_cache, compile_ahead, helper_process
from stmcts.planners.core.packs import DEPTH0, Data, Hotspot, Library, Settings, tree_shape
from stmcts.planners.core.rules import OBJECTIVES
from stmcts.planners.core.tree import iterate, search_core
from stmcts.planners.search import FINAL_CODE, SELECTION_CODE, Backup, SearchResult

__all__ = [  # and, for the warm-up and the tests, the compile's and the cache's
    "CHUNK_ITERATIONS", "CHUNK_WORK", "DEPTH0", "MAX_TREE_BYTES", "search", "search_core", "supports", "tree_bytes",
    "_ahead_signatures", "_cached", "_clear_stale_cache", "compile_ahead", "helper_process", "iterate",
]

#: The compiled search comes back to Python, where a signal's handler runs, after this many
#: iterations, or sooner once they have done CHUNK_WORK multiply-adds (:func:`.arv.cost`; about
#: 0.1 s): a decision of the paper's 200 iterations runs in one piece, a longer one in pieces of
#: about 15 ms, a deep one in pieces of one iteration, 0.2 s at the deepest allowed
#: (stmcts.planners.tree.MAX_PATH_SAMPLES). Where the search is cut changes nothing: the tree, the
#: draws and the decision are the same (tests/test_hostile_plugins.py).
CHUNK_ITERATIONS = 256
CHUNK_WORK = 1e8

MAX_TREE_BYTES = 4 * 1024**3  # what the core may reserve for one decision's tree at first (np.empty: only
# the pages a tree touches become memory); past it the Python search takes over


def tree_bytes(problem, params) -> int:
    """The bytes :func:`search_core` first reserves for the conditioning blocks of its nodes:
    DEPTH0 edges deep per node (or the budget's horizon), widened only if a tree goes deeper,
    so they grow with planner.iterations (2 MB at the paper's 200, 116 MB at 12,800)."""
    M = problem.library.points.shape[1]
    horizon = params.horizon_edges() if params.backup is Backup.horizon else -1
    _, NN, _, _, width = tree_shape(params.iterations, params.rollout_depth, horizon, M, problem.info.root.LD.shape[0])
    return 8 * NN * M * width


def supports(problem, params) -> bool:
    """Whether the compiled core runs this search: a PathProblem with its own selection rule
    (UCB1 on [ARV], Pareto-UCB on [hotspot, ARV]), no time budget (the core has no clock: the
    reference search checks it every iteration) and a
    tree whose first reservation fits in MAX_TREE_BYTES (:func:`tree_bytes`: about 450,000
    iterations with the default primitives and window)."""
    from stmcts.planners.problem import PathProblem

    if type(problem) is not PathProblem or params.time_budget_ms is not None:
        return False
    if tree_bytes(problem, params) > MAX_TREE_BYTES:
        return False
    return OBJECTIVES.get(params.selection) == problem.n_objectives


def _packs(problem, params) -> tuple[Settings, Library, Data, Hotspot]:
    """What :func:`search_core` takes of a PathProblem and SearchParams (:mod:`.packs`)."""
    lib, info = problem.library, problem.info
    root = info.root
    D = problem.n_objectives
    floor = np.zeros(D)
    for i, f in enumerate(params.span_floor[:D]):
        floor[i] = f
    if problem._hotspot is not None:
        h = problem._hotspot
        table, tlo, tsp, tn = h.table, float(h.lo), float(h.spacing), int(h.n)
    else:
        table, tlo, tsp, tn = np.zeros((1, 4)), 0.0, 1.0, 2
    wtable, weighted = np.zeros((1, 4)), info.weights is not None
    if weighted:  # the interest, tabulated on the hotspot field's grid
        w = info.weights
        if problem._hotspot is None or (w.lo, w.spacing, w.n) != (tlo, tsp, tn):
            raise ValueError("the interest weights need the hotspot field's grid")
        wtable = w.table
    box = np.array(info.box if info.box is not None else (0.0, 0.0, 0.0), dtype=float)
    land = problem.land
    if land is not None:
        cells, clear = land.cells.astype(np.uint8), (land.clearance > lib.land_clearance(land)).astype(np.uint8)
        land_lo, land_spacing = float(land.grid.lo), float(land.grid.spacing)
    else:
        cells, clear, land_lo, land_spacing = np.zeros((1, 1), np.uint8), np.ones((1, 1), np.uint8), 0.0, 1.0
    settings = Settings(
        iterations=int(params.iterations), rollout_depth=int(params.rollout_depth),
        selection=SELECTION_CODE[params.selection], final=FINAL_CODE[params.final],
        exploration=float(params.exploration),
        horizon=int(params.horizon_edges() if params.backup is Backup.horizon else -1),  # -1: the sum backup
        tol=float(params.tie_tolerance), floor=floor, D=D,
    )
    library = Library(
        local=np.ascontiguousarray(lib.points), counts=np.asarray(lib.counts, dtype=np.int64),
        ends=np.ascontiguousarray(lib.ends), lo=float(problem.lo), hi=float(problem.hi), reach=float(lib.reach),
        has_box=bool(box[2] > 0.0), box=box, land=cells, clear=clear, land_lo=land_lo, land_spacing=land_spacing,
    )
    data = Data(
        LD=np.ascontiguousarray(root.LD), Pd=np.ascontiguousarray(root.P), axes=info.axes,
        inv2l2=0.5 / (info.lengthscale * info.lengthscale), sf2=float(info.signal_var),
        condition_on_path=bool(problem.condition_on_path), blocks=info.blocks, pairs=info.pairs,
        noise=float(info.noise_var), out_scale=float(info.out_scale),
    )
    hot = Hotspot(table=table, lo=tlo, spacing=tsp, n=tn, wtable=wtable, weighted=bool(weighted))
    return settings, library, data, hot


def search(problem, pose, params, rng):
    """:func:`stmcts.planners.search.search` for a PathProblem (see :func:`supports`), compiled.
    Raises OutsideAnchors as the reference does when the tree leaves the compressed data's box.
    The search runs in chunks (CHUNK_ITERATIONS, CHUNK_WORK) with Python in between, so that
    SIGINT and SIGTERM land within one chunk."""
    from stmcts.rewards import OutsideAnchors

    settings, library, data, hot = _packs(problem, params)
    K, D = problem.library.size, problem.n_objectives
    result = np.zeros(5, dtype=np.int64)
    means, visits, rewards = np.empty((K, D)), np.empty(K, dtype=np.int64), np.empty((K, D))
    with compiling():
        for _ in search_core(rng, np.asarray(pose, dtype=float), settings, library, data, hot,
                             CHUNK_ITERATIONS, CHUNK_WORK, result, means, visits, rewards):
            pass  # Python between chunks: a SIGINT or SIGTERM is raised here
    action, front_size, nodes, max_depth, outside = result.tolist()
    if outside:
        raise OutsideAnchors("the tree left the anchors' box")
    return SearchResult(int(action), int(front_size), int(params.iterations), int(nodes), int(max_depth), means, visits, rewards)
