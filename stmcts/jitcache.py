"""Numba's on-disk cache keyed on a group of source files, and the optimisation level of a compile.

Numba keys a cached function on its own file only. A jitted function links in the code of the
jitted functions it calls, so after a change in the module of one of those the cache would serve
the old code. :func:`cached_jit` gives every function of a group one freshness stamp instead, the
hash of all the group's files (:func:`source_key`): a change in any of them recompiles the group.
"""

from __future__ import annotations

import hashlib
import os
from contextlib import contextmanager
from pathlib import Path

#: LLVM's optimisation level while the compiled code compiles, unless NUMBA_OPT is set: at -O2 the
#: compile is about 1.5 s shorter than at Numba's default -O3, a decision 1-3% slower
#: (docs/speed.md). Without fast-math LLVM keeps IEEE arithmetic at every level: the same bits,
#: checked on whole missions.
COMPILE_OPT = 2


@contextmanager
def compiling():
    """numba.config.OPT = COMPILE_OPT inside (Numba reads it for each pass manager it builds, so
    a compile inside uses it; a load from the cache is unaffected), restored after."""
    from numba.core import config

    if "NUMBA_OPT" in os.environ:
        yield
        return
    previous = config.OPT
    config.OPT = type(previous)(COMPILE_OPT)
    try:
        yield
    finally:
        config.OPT = previous


def source_key(files: list[Path]) -> str:
    """The stamp of a group of source files: sha256 over each one's folder and name, and its bytes,
    in the order given."""
    h = hashlib.sha256()
    for f in files:
        f = Path(f)
        h.update(f"{f.parent.name}/{f.name}\0".encode())
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def cached_jit(files: list[Path], **options):
    """A decorator: ``numba.njit(cache=True, **options)`` whose cache entries are current only
    while :func:`source_key` of `files` is what it was when they were written (the stamp is
    computed once, here). Where Numba's private cache API is not as expected the functions are
    compiled without a cache: slower, never stale."""
    from numba import njit

    key = source_key(files)

    def decorate(f):
        dispatcher = njit(cache=True, **options)(f)
        try:
            index = dispatcher._cache._cache_file
            index._source_stamp  # noqa: B018 - the attribute Numba checks an index against
        except AttributeError:
            return njit(**options)(f)
        index._source_stamp = key
        return dispatcher

    return decorate
