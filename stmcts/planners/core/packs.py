"""What the phases of the compiled search take, as named tuples (Numba passes them as structs).

K primitives of at most M points each; D objectives; N = iterations + 1 nodes, NN = N + rmax + 1
rows for the nodes and the states of the longest rollout (rmax edges) after them, dmax the
deepest a node can be. All are made in Python: Settings, Library, Data and Hotspot by
:func:`stmcts.planners.core.search`, Tree and Work by :func:`new_tree`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Settings(NamedTuple):
    """The search's settings (:class:`stmcts.planners.search.SearchParams`)."""

    iterations: int
    rollout_depth: int
    selection: int  # the rule's number, stmcts.planners.search.SELECTION_CODE
    final: int  # stmcts.planners.search.FINAL_CODE
    exploration: float  # c of UCB1
    horizon: int  # edges from the root with the horizon backup; -1: the sum backup
    tol: float  # the tie tolerance
    floor: np.ndarray  # (D,) span floor per objective and edge
    D: int  # objectives: 1 [ARV] or 2 [hotspot, ARV]


class Library(NamedTuple):
    """The primitives (:class:`stmcts.primitives.PrimitiveLibrary`), the field's bounds and its
    land (:class:`stmcts.world.land.Land`; without land, 1 × 1 rasters: nothing is land, every
    pose inside the bounds by reach is clear)."""

    local: np.ndarray  # (K, M, 2) sample points in the robot frame [m], padded past counts
    counts: np.ndarray  # (K,) samples per primitive
    ends: np.ndarray  # (K, 3) end pose in the robot frame [m, m, rad]
    lo: float  # the field's bounds [m], the same on both axes
    hi: float
    reach: float  # the farthest any sample lies from the start [m]
    has_box: bool  # whether the data are compressed onto anchors, accurate in `box` only
    box: np.ndarray  # (3,) the anchors' square: centre x, y and half width [m]
    land: np.ndarray  # (n, n) uint8: 1 on a land cell, indexed [iy, ix]
    clear: np.ndarray  # (n, n) uint8: 1 where Land.clearance exceeds PrimitiveLibrary.land_clearance
    land_lo: float  # the land grid's first line on both axes [m]
    land_spacing: float  # [m]


class Data(NamedTuple):
    """The GP's data, as the ARV conditions on them (:class:`stmcts.rewards.PathInformation`)."""

    LD: np.ndarray  # (q, nD) L_D^{-1}, or the compressed data's factor
    Pd: np.ndarray  # (nD, 2) the data's points, or the anchors
    axes: np.ndarray  # (2, n) the anchors' lattice axes (compressed data), else (2, 0)
    inv2l2: float  # 1 / 2l² [m⁻²]
    sf2: float  # σ_f²
    condition_on_path: bool  # whether an edge's ARV is conditioned on the path above it
    blocks: np.ndarray  # (K, M, M) K(X_k, X_k) of each primitive's points
    pairs: np.ndarray  # (K, M, K, M) K(X_b, X_a) of primitive a placed after b
    noise: float  # σ_n²
    out_scale: float  # the targets' scale squared: the ARV in units of y²


class Hotspot(NamedTuple):
    """The hotspot field and the interest weights, tabulated bilinearly on one grid
    (:class:`stmcts.world.grid.Bilinear`): (n − 1)² cells of 4 coefficients."""

    table: np.ndarray  # ((n − 1)², 4) the hotspot field (a dummy when D = 1)
    lo: float  # the grid's first coordinate on both axes [m]
    spacing: float  # [m]
    n: int  # grid points a side
    wtable: np.ndarray  # ((n − 1)², 4) the interest w(x) in [0, 1] (a dummy unless weighted)
    weighted: bool  # whether the ARV weights each point by its interest


class Tree(NamedTuple):
    """The tree in preallocated arrays, node 0 the root, one node per iteration (as mctx's
    Tree). Rows past N hold the states of a rollout."""

    parent: np.ndarray  # (NN,) −1 for the root
    depth: np.ndarray  # (NN,) edges from the root
    visits: np.ndarray  # (NN,)
    action: np.ndarray  # (NN,) the primitive of the edge into the node, −1 for the root
    cnode: np.ndarray  # (NN,) the node whose chain is this node's conditioning (0: the data only)
    m_of: np.ndarray  # (NN,) the points of the node's own conditioning block (0: none)
    returns: np.ndarray  # (N, D) summed returns
    edge: np.ndarray  # (N, D) the reward vector of the edge into the node
    kids: np.ndarray  # (N, K) the expanded children, in action order
    nkids: np.ndarray  # (N,)
    untried: np.ndarray  # (N, K) the untried valid primitives, shuffled, popped from the end
    nuntried: np.ndarray  # (N,)
    has_valid: np.ndarray  # (N,) whether the node has a valid primitive and is not a leaf
    poses: np.ndarray  # (NN, 3) the robot's pose at the node
    Xbuf: np.ndarray  # (NN, M, 2) the points of the node's conditioning block
    lo_d: np.ndarray  # (dmax + 2, D) the lowest return backed up at each depth
    hi_d: np.ndarray  # (dmax + 2, D) the highest
    edges: np.ndarray  # (dmax + 2,) the most edges a return backed up at each depth summed


class Work(NamedTuple):
    """The work arrays of one decision, written before they are read (a = the most path points
    a conditioning can hold)."""

    valid: np.ndarray  # (K,) bool
    acts: np.ndarray  # (K,) the valid primitives
    place_scratch: np.ndarray  # (M, 2)
    X: np.ndarray  # (M, 2) the expanded primitive's points
    X2: np.ndarray  # (M, 2) a rollout step's
    Pp: np.ndarray  # (a, 2) the path's points
    Kp: np.ndarray  # (a, M) K(path, X)
    VD: np.ndarray  # (q, M) the data rows of V = L_P^{-1} K(P, X)
    VA: np.ndarray  # (a, M) its path rows
    VDb: np.ndarray  # (q, M) VD of the rollout's previous step
    VAb: np.ndarray  # (a, M)
    Bb: np.ndarray  # (M, M) its S + σ² I
    S: np.ndarray  # (M, M) Σ(X | P)
    B: np.ndarray  # (M, M)
    Lw: np.ndarray  # (M, M)
    Xw: np.ndarray  # (M, M)
    Ls: np.ndarray  # (M, M)
    Lsi: np.ndarray  # (M, M)
    C: np.ndarray  # (M, M) Σ(X_b, X | P)
    chain: np.ndarray  # the nodes of a conditioning, root side first
    G: np.ndarray  # (D,) a simulation's return
    keep: np.ndarray  # (K,) the indices a rule picks from
    U: np.ndarray  # (K, D) the children's scaled means (plus their bonus)
    Us: np.ndarray  # (K, D) U snapped to ties
    u1: np.ndarray  # (K,) one value per child
    lo_tmp: np.ndarray  # (D,)
    span_tmp: np.ndarray  # (D,)
    next_pose: np.ndarray  # (3,)


#: Edges of conditioning reserved per node at first (trees of the paper's budget are 3-5 deep);
#: widened (doubled) when a tree goes deeper.
DEPTH0 = 4


def tree_shape(iterations: int, rollout_depth: int, horizon: int, M: int, q: int) -> tuple[int, int, int, int, int]:
    """N nodes, NN rows, dmax, rmax (the longest rollout) and the first width of the
    conditioning blocks Hbuf, for primitives of at most M points and q data rows (horizon ≤ 0:
    the sum backup)."""
    N = iterations + 1
    dmax = N + rollout_depth if horizon <= 0 else horizon
    rmax = max(rollout_depth, horizon, 1)
    return N, N + rmax + 1, dmax, rmax, q + M * (min(dmax, DEPTH0) + rmax + 2)


def new_tree(s: Settings, K: int, M: int, q: int) -> tuple[Tree, np.ndarray, Work]:
    """The tree (node 0 the root, nothing in it yet), the widenable conditioning blocks Hbuf
    (NN, M, width) and the work arrays of one decision. Arrays of one shape are rows of one
    allocation: numpy's cost per array is most of what a decision pays outside the search."""
    N, NN, dmax, rmax, width = tree_shape(s.iterations, s.rollout_depth, s.horizon, M, q)
    D, a = s.D, M * (dmax + rmax + 2)  # a: the most path points a conditioning holds
    rows = np.zeros((6, NN), dtype=np.int64)
    rows[0] = rows[3] = -1
    parent, depth, visits, action, cnode, m_of = rows
    returns, edge = np.zeros((2, N, D))
    kids, untried = np.zeros((2, N, K), dtype=np.int64)
    nkids, nuntried = np.zeros((2, N), dtype=np.int64)
    lo_d, hi_d = np.full((2, dmax + 2, D), np.inf)
    hi_d[:] = -np.inf
    tree = Tree(parent, depth, visits, action, cnode, m_of, returns, edge, kids, nkids, untried, nuntried,
                has_valid=np.zeros(N, dtype=bool), poses=np.zeros((NN, 3)), Xbuf=np.empty((NN, M, 2)), lo_d=lo_d, hi_d=hi_d,
                edges=np.zeros(dmax + 2, dtype=np.int64))
    acts, keep = np.zeros((2, K), dtype=np.int64)
    place_scratch, X, X2 = np.zeros((3, M, 2))
    Kp, VA, VAb = np.zeros((3, a, M))
    VD, VDb = np.zeros((2, q, M))
    Bb, S, B, Lw, Xw, Ls, Lsi, C = np.zeros((8, M, M))
    U, Us = np.zeros((2, K, D))
    G, lo_tmp, span_tmp = np.empty((3, D))
    work = Work(np.zeros(K, dtype=bool), acts, place_scratch, X, X2, np.zeros((a, 2)), Kp, VD, VA, VDb, VAb, Bb, S, B, Lw,
                Xw, Ls, Lsi, C, chain=np.zeros(dmax + rmax + 4, dtype=np.int64), G=G, keep=keep, U=U, Us=Us, u1=np.empty(K),
                lo_tmp=lo_tmp, span_tmp=span_tmp, next_pose=np.empty(3))
    return tree, np.empty((NN, M, width)), work
