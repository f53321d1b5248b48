"""The search: the four phases of an iteration, the final action, a decision in chunks.

The compiled twin of :func:`stmcts.planners.search.search` on a
:class:`stmcts.planners.problem.PathProblem`. :func:`search_core` makes the tree
(:func:`.packs.new_tree`, search's ``_Tree``) and runs :func:`iterate` chunk by chunk: the root
(:func:`_root`, the tree's first ``add``), then iterations of :func:`_select` (search's loop and
``_select_child``, the rules in :mod:`.rules`), :func:`_expand` (``PathProblem.step`` and
``_Tree.add``), :func:`_rollout` (``PathProblem.rollout``) and :func:`_backup`
(``_Tree.backup``), and at the end :func:`_final_action` (search's ``_final_action``). Between
chunks Python has control back (where a signal lands) every tenth of a second or so, and the
tree stays in its arrays. The phases take the named tuples of :mod:`.packs`.
"""

from __future__ import annotations

import math

import numpy as np

from stmcts.planners.core.arrays import ZERO, draw, filled, ints, shuffle, widen
from stmcts.planners.core.arv import (
    arv_of,
    chain,
    cost,
    extend_block,
    interest_arv,
    keep_factors,
    posterior_block,
    project,
    schur_after,
)
from stmcts.planners.core.fronts import front2, scaled_means, snap, spans, top
from stmcts.planners.core.geometry import end_pose, hotspot_mean, nonzero, outside_box, place, valid_primitives
from stmcts.planners.core.jit import entry, inline
from stmcts.planners.core.packs import new_tree
from stmcts.planners.core.rules import (
    BEST_MEAN,
    MOST_VISITED,
    UCB1,
    final_best_mean,
    final_most_visited,
    final_pareto_front,
    pareto_ucb,
    ucb1,
)

NAN = np.nan


@inline
def longest_rollout(s):
    """The most edges a rollout can take: the rollout depth, or the horizon's (packs.tree_shape)."""
    rmax = s.rollout_depth if s.rollout_depth > s.horizon else s.horizon
    return rmax if rmax > 1 else 1


# Each phase reads the fields it uses from the named tuples once, at its top, and hands arrays to
# its helpers: Numba loads a whole tuple for every read of a field outside the block that defines
# it, and copies (increfs) every array of a tuple passed to an inlined function. Reading fields
# where they are used, and helpers taking the tuples, made the compile 15% longer.


@inline
def _untried(rng, lib, valid, acts, place_scratch, untried, nuntried, has_valid, node, pose, leaf):
    """The node's valid primitives at pose, shuffled as rng.permutation shuffles them, as its
    untried ones (none for a leaf) (_Tree.add)."""
    local, counts, lo, hi, reach = lib.local, lib.counts, lib.lo, lib.hi, lib.reach
    land, clear, land_lo, land_spacing = lib.land, lib.clear, lib.land_lo, lib.land_spacing
    valid_primitives(local, counts, pose, lo, hi, reach, land, clear, land_lo, land_spacing, valid, place_scratch)
    na = nonzero(valid, acts)
    has_valid[node] = na > 0 and not leaf
    if not leaf:
        shuffle(rng, acts, na)  # = rng.permutation(acts)
        nuntried[node] = na
        for t in range(na):
            untried[node, t] = acts[t]


@inline
def _root(rng, pose0, s, lib, tree, work):
    """Node 0 at pose0, its valid primitives shuffled."""
    poses = tree.poses
    for i in range(3):
        poses[0, i] = pose0[i]
    _untried(rng, lib, work.valid, work.acts, work.place_scratch, tree.untried, tree.nuntried, tree.has_valid, 0, pose0,
             s.horizon == 0)


@inline
def _conditional(a, m, X, state, lib, data, parent, cnode, m_of, Xbuf, Hbuf, nodes, Pp, Kp, VD, VA, S, counters):
    """Primitive a's points X (m, 2) and their posterior S = Σ(X | P) given the
    conditioning of the tree row `state` (PathInformation.single); flags a point outside the
    anchors' box in counters[3]. Returns the chain's length, the path points and the work done."""
    has_box, box = lib.has_box, lib.box
    LD, Pd, axes, inv2l2, sf2, blocks = data.LD, data.Pd, data.axes, data.inv2l2, data.sf2, data.blocks
    q = LD.shape[0]
    if has_box and outside_box(X, m, box):
        counters[3] = 1
    nc = chain(state, parent, cnode, nodes)
    npath = project(nodes, nc, m_of, Hbuf, Xbuf, LD, Pd, axes, X, m, inv2l2, sf2, Pp, Kp, VD, VA)
    spent = cost(m, q, Pd.shape[0], npath)
    posterior_block(blocks, a, m, VD, q, VA, npath, S)
    return nc, npath, spent


@inline
def _information(m, X, noise, out_scale, hot, S, Lw, Xw):
    """The ARV of the points X (m, 2) from S, weighted by the interest or not."""
    weighted, wtable, lo, spacing, n = hot.weighted, hot.wtable, hot.lo, hot.spacing, hot.n
    if weighted:
        return interest_arv(S, m, noise, out_scale, Lw, Xw, wtable, lo, spacing, n, X)
    return arv_of(S, m, noise, out_scale, Lw, Xw)


@inline
def _extend(slot, m, X, nc, npath, noise, q, S, VD, VA, nodes, m_of, cnode, Hbuf, Xbuf, Ls, Lsi, B):
    """Row `slot` conditions on its parent's conditioning plus the points X (m, 2) of the edge
    into it (PathInformation.extend)."""
    extend_block(S, m, noise, VD, q, VA, npath, nodes, nc, m_of, Hbuf, slot, Ls, Lsi, B)
    for j in range(m):
        Xbuf[slot, j, 0] = X[j, 0]
        Xbuf[slot, j, 1] = X[j, 1]
    m_of[slot] = m
    cnode[slot] = slot


@inline
def _select(rng, s, tree, work):
    """1. Selection: from the root down through fully expanded nodes, each time to the child the
    selection rule picks, uniformly among its ties (search's loop and _select_child)."""
    nuntried, has_valid, kids_of, nkids, depth = tree.nuntried, tree.has_valid, tree.kids, tree.nkids, tree.depth
    visits, returns, lo_d, hi_d, edges = tree.visits, tree.returns, tree.lo_d, tree.hi_d, tree.edges
    U, Us, u1, keep, lo_tmp, span_tmp = work.U, work.Us, work.u1, work.keep, work.lo_tmp, work.span_tmp
    selection, exploration, tol, floor, D = s.selection, s.exploration, s.tol, s.floor, s.D
    node = 0
    while nuntried[node] == 0 and has_valid[node]:
        nk = nkids[node]
        kids = kids_of[node]
        spans(lo_d, hi_d, edges, depth[node] + 1, D, tol, floor, lo_tmp, span_tmp)
        scaled_means(kids, nk, returns, visits, D, lo_tmp, span_tmp, U)
        ln_n = math.log(float(visits[node]) if visits[node] > 1 else 1.0)
        if selection == UCB1:
            nb = ucb1(U, kids, nk, visits, ln_n, exploration, tol, u1, keep)
        else:
            nb = pareto_ucb(U, kids, nk, visits, ln_n, D, tol, Us, keep)
        pick = keep[draw(rng, nb)] if nb > 1 else keep[0]
        node = kids[pick]
    return node


@inline
def _expand(rng, s, lib, data, hot, tree, Hbuf, work, node, counters):
    """2. Expansion: a new child by node's last untried primitive, its edge's rewards and
    conditioning, and its own untried primitives (PathProblem.step, _Tree.add). counters[1]
    counts the nodes. Returns the child and the work done."""
    D, horizon = s.D, s.horizon
    local, counts, ends = lib.local, lib.counts, lib.ends
    noise, q, condition_on_path = data.noise, data.LD.shape[0], data.condition_on_path
    table, tlo, tspacing, tn = hot.table, hot.lo, hot.spacing, hot.n
    parent, depth, action, cnode, m_of, edge = tree.parent, tree.depth, tree.action, tree.cnode, tree.m_of, tree.edge
    kids, nkids, untried, nuntried, has_valid = tree.kids, tree.nkids, tree.untried, tree.nuntried, tree.has_valid
    poses, Xbuf = tree.poses, tree.Xbuf
    X, nodes, Pp, Kp, VD, VA, S = work.X, work.chain, work.Pp, work.Kp, work.VD, work.VA, work.S
    Lw, Xw, Ls, Lsi, B = work.Lw, work.Xw, work.Ls, work.Lsi, work.B
    valid, acts, place_scratch, next_pose = work.valid, work.acts, work.place_scratch, work.next_pose
    nuntried[node] -= 1
    a = untried[node, nuntried[node]]
    m = counts[a]
    place(local[a], m, poses[node], X)
    nc, npath, spent = _conditional(a, m, X, node, lib, data, parent, cnode, m_of, Xbuf, Hbuf, nodes, Pp, Kp, VD, VA, S,
                                    counters)
    arv = _information(m, X, noise, data.out_scale, hot, S, Lw, Xw)
    child = counters[1]
    counters[1] += 1
    parent[child] = node
    depth[child] = depth[node] + 1
    action[child] = a
    if D == 2:  # Eq. (3) and the ARV
        edge[child, 0] = hotspot_mean(table, tlo, tspacing, tn, X, m)
        edge[child, 1] = arv
    else:
        edge[child, 0] = arv
    end_pose(ends, a, poses[node], next_pose)
    for i in range(3):
        poses[child, i] = next_pose[i]
    if condition_on_path:  # the parent's conditioning plus this edge's block
        _extend(child, m, X, nc, npath, noise, q, S, VD, VA, nodes, m_of, cnode, Hbuf, Xbuf, Ls, Lsi, B)
    else:
        cnode[child] = 0
    nk = nkids[node]  # a sorted insert into the parent's children
    pos = nk
    while pos > 0 and action[kids[node, pos - 1]] > a:
        kids[node, pos] = kids[node, pos - 1]
        pos -= 1
    kids[node, pos] = child
    nkids[node] = nk + 1
    leaf = horizon > 0 and depth[child] >= horizon
    _untried(rng, lib, valid, acts, place_scratch, untried, nuntried, has_valid, child, next_pose, leaf)
    return child, spent


@inline
def _rollout(rng, s, node, rd, lib, data, hot, tree, Hbuf, work, counters):
    """3. Simulation: `rd` random valid primitives from node, their rewards added into work.G
    (PathProblem.rollout, the same draws). Its states take the tree's rows from N = iterations
    + 1 on; the last step is conditioned on the one before by a Schur complement
    (PathInformation.arv_after). Returns the work done."""
    D, cur = s.D, s.iterations + 1  # the rollout's states: the rows past the nodes
    local, counts, ends, lo, hi, reach = lib.local, lib.counts, lib.ends, lib.lo, lib.hi, lib.reach
    land, clear, land_lo, land_spacing = lib.land, lib.clear, lib.land_lo, lib.land_spacing
    noise, out_scale, condition_on_path, pairs = data.noise, data.out_scale, data.condition_on_path, data.pairs
    q = data.LD.shape[0]
    table, tlo, tspacing, tn = hot.table, hot.lo, hot.spacing, hot.n
    poses, parent, cnode, m_of, Xbuf = tree.poses, tree.parent, tree.cnode, tree.m_of, tree.Xbuf
    X, nodes, Pp, Kp, VD, VA, S = work.X2, work.chain, work.Pp, work.Kp, work.VD, work.VA, work.S
    Lw, Xw, Ls, Lsi, B = work.Lw, work.Xw, work.Ls, work.Lsi, work.B
    VDb, VAb, Bb, C, G = work.VDb, work.VAb, work.Bb, work.C, work.G
    valid, acts, place_scratch, next_pose = work.valid, work.acts, work.place_scratch, work.next_pose
    spent = 0.0
    for i in range(3):
        poses[cur, i] = poses[node, i]
    parent[cur] = node
    cnode[cur] = cnode[node]
    m_of[cur] = 0
    b = -1
    mb = np.int64(0)
    for j in range(rd):
        valid_primitives(local, counts, poses[cur], lo, hi, reach, land, clear, land_lo, land_spacing, valid,
                         place_scratch)
        na = nonzero(valid, acts)
        if na == 0:
            break
        a = acts[draw(rng, na)]
        m = counts[a]
        place(local[a], m, poses[cur], X)
        nc, npath, step = _conditional(a, m, X, cur, lib, data, parent, cnode, m_of, Xbuf, Hbuf, nodes, Pp, Kp, VD, VA, S,
                                       counters)
        spent += step
        after_b = j > 0 and j + 1 == rd and condition_on_path  # the last step: after b
        if after_b:
            schur_after(pairs, b, mb, a, m, VDb, VAb, VD, VA, q, npath, Bb, Lw, Xw, C, S)
        arv = _information(m, X, noise, out_scale, hot, S, Lw, Xw)
        if not after_b:  # this primitive's factors, for the next step's Schur complement
            keep_factors(VD, VA, S, q, npath, m, noise, VDb, VAb, Bb)
        if D == 2:
            G[0] += hotspot_mean(table, tlo, tspacing, tn, X, m)
            G[1] += arv
        else:
            G[0] += arv
        if j + 1 < rd:
            end_pose(ends, a, poses[cur], next_pose)
            nxt = cur + 1
            for i in range(3):
                poses[nxt, i] = next_pose[i]
            parent[nxt] = cur
            if condition_on_path and j + 2 < rd:  # the next step is not the last: extend
                _extend(nxt, m, X, nc, npath, noise, q, S, VD, VA, nodes, m_of, cnode, Hbuf, Xbuf, Ls, Lsi, B)
            else:
                cnode[nxt] = cnode[cur]
                m_of[nxt] = 0
            cur = nxt
            b, mb = a, m
    return spent


@inline
def _backup(tree, node, rd, D, G):
    """4. Backpropagation: each node up to the root adds one visit and the return from its own
    edge down, and updates its depth's range of returns and most edges (_Tree.backup)."""
    edge, depth, returns, lo_d, hi_d, edges = tree.edge, tree.depth, tree.returns, tree.lo_d, tree.hi_d, tree.edges
    visits, parent = tree.visits, tree.parent
    nedges = rd
    u = node
    while u > 0:
        for i in range(D):
            G[i] += edge[u, i]
        nedges += 1
        d = depth[u]
        for i in range(D):
            g = G[i]
            returns[u, i] += g
            if g < lo_d[d, i]:
                lo_d[d, i] = g
            if g > hi_d[d, i]:
                hi_d[d, i] = g
        if nedges > edges[d]:
            edges[d] = nedges
        visits[u] += 1
        u = parent[u]
    visits[0] += 1


@inline
def _final_action(rng, s, tree, work, counters, result, child_means, child_visits, child_rewards):
    """The root children's statistics into child_means (K, D), child_visits (K,) and
    child_rewards (K, D), and result = (action, front_size, nodes, max_depth, outside)."""
    D, tol, floor, final = s.D, s.tol, s.floor, s.final
    action, visits, returns, edge = tree.action, tree.visits, tree.returns, tree.edge
    lo_d, hi_d, edges = tree.lo_d, tree.hi_d, tree.edges
    U, Us, u1, keep, lo_tmp, span_tmp = work.U, work.Us, work.u1, work.keep, work.lo_tmp, work.span_tmp
    K = child_visits.shape[0]
    kids = tree.kids[0]
    nk = tree.nkids[0]
    for k in range(K):
        child_visits[k] = 0
        for i in range(D):
            child_means[k, i] = NAN
            child_rewards[k, i] = NAN
    for t in range(nk):
        c = kids[t]
        child_visits[action[c]] = visits[c]
        for i in range(D):
            child_means[action[c], i] = returns[c, i] / visits[c]
            child_rewards[action[c], i] = edge[c, i]
    result[0] = -1
    result[1] = 0
    result[2] = counters[1]
    result[3] = counters[2]
    result[4] = counters[3]
    if nk == 0:
        return
    any_floor = False
    for i in range(D):
        if floor[i] != 0.0:
            any_floor = True
    spans(lo_d, hi_d, edges, np.int64(1), D, tol, floor, lo_tmp, span_tmp)
    scaled_means(kids, nk, returns, visits, D, lo_tmp, span_tmp, U)
    raw = filled(nk, D, 0.0)
    for t in range(nk):
        c = kids[t]
        for i in range(D):
            raw[t, i] = returns[c, i] / visits[c]
    front = ints(K, ZERO)  # the Pareto front of the means: snapped to ties, or exact on the raw means
    if tol > 0.0 or any_floor:
        if D == 2:
            snap(U, nk, D, tol, Us)
            nf = front2(Us, nk, front)
        else:
            snap(U, nk, D, tol, Us)
            for t in range(nk):
                u1[t] = Us[t, 0]
            nf = top(u1, nk, 0.0, front)
    else:
        if D == 2:
            nf = front2(raw, nk, front)
        else:
            for t in range(nk):
                u1[t] = raw[t, 0]
            nf = top(u1, nk, 0.0, front)
    if final == MOST_VISITED:  # the root children the final rule picks from, into keep
        nb = final_most_visited(kids, nk, visits, keep)
    elif final == BEST_MEAN:
        nb = final_best_mean(nk, U, raw, tol == 0.0 and not any_floor, D, tol, u1, keep)
    else:
        nb = final_pareto_front(front, nf, keep)
    pick = keep[draw(rng, nb)]
    result[0] = action[kids[pick]]
    result[1] = nf


@entry
def iterate(rng, pose0, s, lib, data, hot, tree, Hbuf, work, counters, chunk, chunk_work, result, child_means, child_visits,
            child_rewards):
    """Iterations of the search until all are done, or `chunk` of them, or once they have done
    `chunk_work` (:func:`.arv.cost`); the root at pose0 first, in a new tree (counters[1] = 0),
    and the final action once all are done (:func:`_final_action`). counters = [iterations
    done, nodes, max depth, outside] is read and left updated; returns Hbuf (widened if the tree
    went deeper)."""
    iterations, rollout_depth, horizon, D = s.iterations, s.rollout_depth, s.horizon, s.D
    depth, nuntried, G = tree.depth, tree.nuntried, work.G
    M = lib.local.shape[1]
    q = data.LD.shape[0]
    rmax = longest_rollout(s)
    if counters[1] == 0:
        _root(rng, pose0, s, lib, tree, work)
        counters[1] = 1
    done = counters[0]
    stop = done + chunk if done + chunk < iterations else iterations
    spent = 0.0
    while done < stop and spent < chunk_work:
        node = _select(rng, s, tree, work)
        need = q + M * (depth[node] + rmax + 3)  # the rows of the child's and its rollout's conditioning
        if need > Hbuf.shape[2]:
            wider = q + 2 * (Hbuf.shape[2] - q)
            Hbuf = widen(Hbuf, need if need > wider else wider)
        if nuntried[node] > 0:
            node, step = _expand(rng, s, lib, data, hot, tree, Hbuf, work, node, counters)
            spent += step
        if depth[node] > counters[2]:
            counters[2] = depth[node]
        rd = rollout_depth if horizon <= 0 else (horizon - depth[node] if horizon > depth[node] else 0)
        for i in range(D):
            G[i] = 0.0
        if rd > 0:
            spent += _rollout(rng, s, node, rd, lib, data, hot, tree, Hbuf, work, counters)
        _backup(tree, node, rd, D, G)
        done += 1
    counters[0] = done
    if done >= iterations:
        _final_action(rng, s, tree, work, counters, result, child_means, child_visits, child_rewards)
    return Hbuf


def search_core(rng, pose0, s, lib, data, hot, chunk, chunk_work, result, child_means, child_visits, child_rewards):
    """One decision, as a generator that yields the iterations done after each chunk of them
    (:func:`iterate`: at most `chunk`, and fewer once they have done `chunk_work`), so that the
    caller, Python, has control back between chunks (a signal's handler runs there); where the
    search is cut changes nothing. s, lib, data, hot: :mod:`.packs`' Settings, Library, Data,
    Hotspot. At the end it writes result = (action, front_size, nodes, max_depth, outside),
    where outside flags a point beyond the anchors' box (the caller then searches again without
    compression), and the root children's means (K, D), visits (K,) and edge rewards (K, D)
    into the arrays given. s.horizon ≤ 0: the sum backup.

    A Python generator over one compiled entry: a compiled generator, which this was, links
    (and so compiles to machine code) the whole search a second time, the 45% more compile that
    docs/speed.md measured for the chunks, and named tuples among its arguments made its compile
    another 35% longer."""
    tree, Hbuf, work = new_tree(s, lib.counts.shape[0], lib.local.shape[1], data.LD.shape[0])
    counters = np.zeros(4, dtype=np.int64)  # iterations done, nodes, max depth, outside
    while True:
        Hbuf = iterate(rng, pose0, s, lib, data, hot, tree, Hbuf, work, counters, chunk, chunk_work, result, child_means,
                       child_visits, child_rewards)
        if counters[0] >= s.iterations:
            return
        yield int(counters[0])
