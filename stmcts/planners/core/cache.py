"""The compile on two cores, and what Numba's cache holds of the core.

A compile (nothing current in the cache) uses two cores: a second process compiles the heaviest
helpers (:func:`compile_ahead`) while this one types the driver, which then loads them from the
cache (9.25 s against 11.8 s, docs/speed.md). If that process is slow, fails or cannot start,
the driver compiles them itself. Either way the driver links the helpers compiled from the same
source (:func:`_clear_stale_cache`). :func:`stmcts.warmup.warm_up` runs the driver inside
:func:`helper_process`.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

from stmcts.jitcache import compiling
from stmcts.planners.core.arv import arv_of, extend_block, posterior_block, project
from stmcts.planners.core.jit import core_files
from stmcts.planners.core.tree import iterate


def _ahead_signatures() -> dict:
    """The argument types the search calls its four heaviest helpers with (2.4 s of its
    compile; the driver meets them last): what a second process compiles them for while this
    one types the driver. A mismatch would only cost the time (the driver compiles its own);
    tests/test_core.py checks that they match."""
    from numba import types as t

    f, i = t.float64, t.int64
    F2, F3, I1 = t.float64[:, ::1], t.float64[:, :, ::1], t.int64[::1]
    blocks = t.Array(f, 3, "C", readonly=True)  # the compressed data's, read-only
    return {
        project: (I1, i, I1, F3, F3, F2, F2, F2, F2, i, f, f, F2, F2, F2, F2),
        posterior_block: (blocks, i, i, F2, i, F2, i, F2),
        arv_of: (F2, i, f, f, F2, F2),
        extend_block: (F2, i, f, F2, i, F2, i, I1, i, I1, F3, i, F2, F2, F2),
    }


def compile_ahead() -> None:
    """Compile (into Numba's cache) the helpers of :func:`_ahead_signatures`: the job of the
    second process of :func:`helper_process`."""
    with compiling():
        for dispatcher, signature in _ahead_signatures().items():
            dispatcher.compile(signature)


def _cached() -> bool:
    """Whether Numba's cache holds a current compile of the search (False if it cannot tell):
    one made from the files of :func:`stmcts.planners.core.jit.core_files` as they are now."""
    try:
        return bool(iterate._cache._cache_file._load_index())  # {} when absent or stale
    except Exception:  # noqa: BLE001 - Numba's private cache API: without it, compile in one process
        return True


def _usable_cores() -> int:
    """The cores this process may use: its affinity, and a cgroup v2 CPU quota if one is set
    (a container with --cpus=1 still shows every core in its affinity)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        with open("/sys/fs/cgroup/cpu.max") as f:
            quota, period = f.read().split()[:2]
        if quota != "max":
            cores = min(cores, max(1, int(float(quota) / float(period))))
    except (OSError, ValueError):
        pass
    return cores


def _clear_stale_cache() -> None:
    """Remove the core's stale entries from Numba's cache before a second process writes new
    ones. Numba saves an entry as two files, the index first and then the data, and a new
    version's data reuse the old one's file names: between the two writes, a reader would find
    the new index pointing at the old version's code. Without the old files it finds nothing
    there and compiles the function itself. Called only when the cache holds no current search."""
    try:
        folder = iterate._cache._cache_path
        # <module>.<function>-<line>.py311[.k].nb[ic], for every module of the core (one folder)
        here = Path(__file__).resolve().parent
        prefixes = tuple(f.stem + "." for f in core_files() if f.parent == here)
        for name in os.listdir(folder):
            if name.startswith(prefixes) and name.endswith((".nbi", ".nbc")):
                try:
                    os.remove(os.path.join(folder, name))
                except OSError:
                    pass
    except Exception:  # noqa: BLE001 - Numba's private cache API: then no second process
        raise OSError("cannot clear Numba's stale cache entries") from None


def _start_compile_ahead():
    """The second process of :func:`helper_process`, or None if it cannot be started. It imports
    the same package as this process (the package's folder first on its path), whatever the
    current directory holds."""
    import subprocess
    import sys

    root = str(Path(__file__).resolve().parents[3])
    code = f"import sys; sys.path.insert(0, {root!r}); from stmcts.planners.core import compile_ahead; compile_ahead()"
    try:
        _clear_stale_cache()
        return subprocess.Popen([sys.executable, "-c", code],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:  # no process to spare (a process limit, no memory): compile in this one
        return None


@contextmanager
def helper_process(ahead: bool = True):
    """While the body compiles (or loads) the search: with `ahead`, on more than one core, and
    when the cache holds no current compile, a second process compiling the heaviest helpers
    (:func:`compile_ahead`), killed at the end if it has not finished (on one core it would
    only add its start-up)."""
    helper = None
    if ahead and _usable_cores() > 1 and not _cached():
        helper = _start_compile_ahead()
    try:
        yield
    finally:
        if helper is not None:  # done by now, unless it was too slow to help (or this is an interrupt)
            helper.kill()  # a killed second process may leave an index without its data: a load
            helper.wait()  # then finds no file and compiles (Numba's IndexDataCacheFile.load)
