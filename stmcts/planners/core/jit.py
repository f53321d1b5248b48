"""How every function of the compiled core is compiled, and what its cache is keyed on.

Every function is cached on disk, with divisions without Python's zero-division checks (no
denominator here can be zero) and, but for the entry, without the wrappers that would make it
callable from Python. The cache is current while no file of :func:`core_files` has changed
(:func:`stmcts.jitcache.cached_jit`): the compiled search links in code from every module of the
core, so Numba's own check, of the function's module alone, would miss a change in another.

For the compile's sake (19 -> 11 s, docs/speed.md) the core also copies with loops rather than
slice assignments (each kind of which compiles Numba's broadcasting, ~2 s), passes np.int64(0),
not 0, for a counter (a literal argument compiles the callee a second time), allocates through
one helper per kind of array (:mod:`.arrays`) and calls no NumPy function or builtin that Numba
implements as an overload (each compiled again at every call site) but the data product's BLAS,
and inlines each phase of an iteration into its one call site (``inline``).
"""

from __future__ import annotations

from pathlib import Path

from stmcts.jitcache import cached_jit


def core_files() -> list[Path]:
    """The files the compiled core is built from: every module of this package, the cache's own
    (:mod:`stmcts.jitcache`) and the reference search's, whose tables number the rules the
    compiled code dispatches on (:data:`stmcts.planners.search.SELECTION_CODE`)."""
    here = Path(__file__).resolve().parent
    stmcts = here.parents[1]
    return [*sorted(here.glob("*.py")), stmcts / "jitcache.py", stmcts / "planners" / "search.py"]


_FILES = core_files()
_OPTIONS = dict(error_model="numpy", no_cfunc_wrapper=True)
jit = cached_jit(_FILES, no_cpython_wrapper=True, **_OPTIONS)
inline = cached_jit(_FILES, inline="always", no_cpython_wrapper=True, **_OPTIONS)  # a phase, at its one call site
entry = cached_jit(_FILES, **_OPTIONS)  # what Python calls
