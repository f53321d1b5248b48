"""Bilinear splatting, compiled: the core of the paper's predictor (:func:`stmcts.predictor.median_shift`).

The compiled twin of :func:`stmcts.predictor.median_shift_reference`'s splatting, in its order of
operations, so the same bits (tested). Numba is imported with this module: the predictor falls
back to the reference where it is missing.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from stmcts.jitcache import cached_jit, compiling

_entry = cached_jit([Path(__file__), Path(__file__).with_name("jitcache.py")], error_model="numpy", no_cfunc_wrapper=True)


@_entry
def median_shift_splat(field, velocity, spacing, med, out):
    """The splatting of median_shift_reference: the cells of field (ny, nx) above the median
    `med` (row-major, as np.nonzero gives them) moved by the velocity (ny, nx, 2) [m/step] over
    the cell size `spacing` [m] and splatted bilinearly, pass by pass of the four neighbours,
    each pass summed on its own and then added (as the reference's bincounts are). `out` holds
    the field with the moved cells set to the median; covered cells get max(acc / wsum, med)."""
    ny, nx = field.shape
    size = ny * nx
    acc = np.empty(size)
    wsum = np.empty(size)
    ta = np.empty(size)
    tw = np.empty(size)
    for f in range(size):
        acc[f] = 0.0
        wsum[f] = 0.0
    for p in range(4):
        di = p % 2
        dj = p // 2
        for f in range(size):
            ta[f] = 0.0
            tw[f] = 0.0
        for iy in range(ny):
            for ix in range(nx):
                val = field[iy, ix]
                if not (val > med):
                    continue
                u = ix + velocity[iy, ix, 0] / spacing
                v = iy + velocity[iy, ix, 1] / spacing
                i0 = math.floor(u)
                j0 = math.floor(v)
                fu = u - i0
                fv = v - j0
                if p == 0:
                    w = (1 - fu) * (1 - fv)
                elif p == 1:
                    w = fu * (1 - fv)
                elif p == 2:
                    w = (1 - fu) * fv
                else:
                    w = fu * fv
                ii = i0 + di
                jj = j0 + dj
                if 0 <= ii < nx and 0 <= jj < ny:
                    f = jj * nx + ii
                    ta[f] += w * val
                    tw[f] += w
        for f in range(size):
            acc[f] += ta[f]
            wsum[f] += tw[f]
    for f in range(size):
        if wsum[f] > 0.25:
            r = acc[f] / wsum[f]
            out[f // nx, f % nx] = r if r > med else med


def splat(field: np.ndarray, velocity: np.ndarray, spacing: float, med: float, out: np.ndarray) -> None:
    """:func:`median_shift_splat`, compiled (on first use, or loaded from Numba's cache)."""
    with compiling():
        median_shift_splat(field, velocity, spacing, med, out)
