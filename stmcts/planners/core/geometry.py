"""Primitives placed at a pose, their validity, and the tabulated fields the rewards read.

The compiled twins of :meth:`stmcts.primitives.PrimitiveLibrary.place_points`, ``end_pose``,
``valid`` and ``all_inside``, of :meth:`stmcts.world.land.Land.hits`, and of
:class:`stmcts.world.grid.Bilinear`'s look-up and mean.
"""

from __future__ import annotations

import math

import numpy as np

from stmcts.planners.core.jit import inline, jit


@jit
def place(local, count, pose, out):
    """World points of one primitive (local (M, 2) robot frame, first `count`) at pose -> out."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    for j in range(count):
        x, y = local[j, 0], local[j, 1]
        out[j, 0] = x * c - y * s + pose[0]
        out[j, 1] = x * s + y * c + pose[1]


@jit
def end_pose(ends, k, pose, out):
    """The pose (3,) primitive k ends at (ends (K, 3) in the robot frame) from pose -> out."""
    x, y, th = pose[0], pose[1], pose[2]
    dx, dy, dth = ends[k, 0], ends[k, 1], ends[k, 2]
    c, s = math.cos(th), math.sin(th)
    out[0] = x + c * dx - s * dy
    out[1] = y + s * dx + c * dy
    h = (th + dth + math.pi) % (2 * math.pi) - math.pi
    out[2] = h


@jit
def nonzero(valid, out):
    """The indices of valid's True entries into out (np.flatnonzero); returns their count."""
    n = 0
    for k in range(valid.size):
        if valid[k]:
            out[n] = k
            n += 1
    return n


@inline
def cell(v, lo, spacing, n):
    """The index in [0, n) of the grid line nearest to the coordinate v, ties to even, as
    np.rint and the clamp of :meth:`stmcts.world.land.Land.index` have it."""
    u = (v - lo) / spacing
    u = 0.0 if u < 0.0 else (n - 1.0 if u > n - 1.0 else u)
    i = np.int64(u)
    d = u - i
    if d > 0.5 or (d == 0.5 and i % 2 == 1):
        i += 1
    return i


@jit
def valid_primitives(local, counts, pose, lo, hi, reach, land, clear, land_lo, land_spacing, out, scratch):
    """Validity (K,) of every primitive at pose: each point inside [lo, hi]² and on no land cell
    (land (n, n), its first line at land_lo, land_spacing apart; Land.hits). True for all,
    unplaced, when pose is reach from the edges and its cell is `clear` (n, n)
    (PrimitiveLibrary.all_inside); returns whether it was."""
    K = counts.shape[0]
    n = land.shape[0]
    r = reach + 1e-9  # PrimitiveLibrary's PLACE_SLACK
    if lo + r <= pose[0] <= hi - r and lo + r <= pose[1] <= hi - r:
        if clear[cell(pose[1], land_lo, land_spacing, n), cell(pose[0], land_lo, land_spacing, n)]:
            for k in range(K):
                out[k] = True
            return True
    for k in range(K):
        place(local[k], counts[k], pose, scratch)
        ok = True
        for j in range(counts[k]):
            x, y = scratch[j, 0], scratch[j, 1]
            if not (lo <= x <= hi and lo <= y <= hi) or land[cell(y, land_lo, land_spacing, n),
                                                             cell(x, land_lo, land_spacing, n)]:
                ok = False
                break
        out[k] = ok
    return False


@inline
def outside_box(X, m, box):
    """Whether a point of X[:m] lies outside the square box = (x, y, half width)
    (PathInformation._check_box)."""
    for j in range(m):
        if abs(X[j, 0] - box[0]) > box[2] or abs(X[j, 1] - box[1]) > box[2]:
            return True
    return False


@inline
def bilinear(table, lo, spacing, n, x, y):
    """The tabulated bilinear interpolant (stmcts.world.grid.Bilinear) at the point (x, y)."""
    u = (x - lo) / spacing
    v = (y - lo) / spacing
    u = 0.0 if u < 0.0 else (n - 1.0 if u > n - 1.0 else u)  # (no min/max/int: each compiles)
    v = 0.0 if v < 0.0 else (n - 1.0 if v > n - 1.0 else v)
    i0 = np.int64(u)
    j0 = np.int64(v)
    i0 = n - 2 if i0 > n - 2 else i0
    j0 = n - 2 if j0 > n - 2 else j0
    fu, fv = u - i0, v - j0
    c = j0 * (n - 1) + i0
    return table[c, 0] + table[c, 1] * fu + table[c, 2] * fv + table[c, 3] * fu * fv


@jit
def hotspot_mean(table, lo, spacing, n, X, m):
    """Mean over points X[:m] of the tabulated bilinear interpolant (Bilinear.mean), Eq. (3)."""
    total = 0.0
    for j in range(m):
        total += bilinear(table, lo, spacing, n, X[j, 0], X[j, 1])
    return total / m
