"""The compiled core's arrays, and the rng's draws as NumPy's Generator makes them.

Every array comes from one of these (one call site of np.empty per kind): Numba compiles an
overload such as np.zeros, np.full or Generator.integers again at each call site, ~0.1 s each.
"""

from __future__ import annotations

import numpy as np
from numba.np.random.random_methods import buffered_bounded_lemire_uint32, random_interval  # what Generator.integers, shuffle draw with

from stmcts.planners.core.jit import jit

ZERO = np.int64(0)


@jit
def ints(n, value):
    out = np.empty(n, np.int64)
    for i in range(n):
        out[i] = value
    return out


@jit
def int_table(a, b):
    out = np.empty((a, b), np.int64)
    for i in range(a):
        for j in range(b):
            out[i, j] = 0
    return out


@jit
def flags(n):
    out = np.empty(n, np.bool_)
    for i in range(n):
        out[i] = False
    return out


@jit
def floats(n):
    return np.empty(n)


@jit
def filled(a, b, value):
    out = np.empty((a, b))
    for i in range(a):
        for j in range(b):
            out[i, j] = value
    return out


@jit
def scratch(a, b):
    """Uninitialised (a, b): for an array written in full before it is read."""
    return np.empty((a, b))


@jit
def cube(a, b, c):
    return np.empty((a, b, c))


@jit
def widen(Hbuf, width):
    """Hbuf (n, m, w) with room for `width` columns per row, the rows kept."""
    n, m, w = Hbuf.shape
    out = cube(n, m, width)
    for i in range(n):
        for j in range(m):
            for c in range(w):
                out[i, j, c] = Hbuf[i, j, c]
    return out


@jit
def shuffle(rng, a, n):
    """In place, as ``rng.shuffle(a[:n])`` does for a 1-D array (NumPy's and Numba's Fisher–Yates
    with the same draws), without compiling Numba's n-dimensional shuffle (13 s)."""
    for i in range(n - 1, 0, -1):
        j = np.int64(random_interval(rng.bit_generator, i))
        if i != j:
            t = a[i]
            a[i] = a[j]
            a[j] = t


@jit
def draw(rng, n):
    """rng.integers(0, n) for 1 <= n < 2**32, as NumPy draws it (no draw for n = 1; else Lemire's
    bounded 32-bit method), without compiling Numba's Generator.integers (0.6 s)."""
    if n <= 1:
        return np.int64(0)
    return np.int64(buffered_bounded_lemire_uint32(rng.bit_generator, np.int64(n - 1)))
