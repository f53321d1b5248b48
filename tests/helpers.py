"""What several test files share: running the command (in this process, or in a real one), the
one-line error contract, the config composer, and a mid-mission decision to search from.

The stmcts imports are inside the functions that need them, so that importing this module (as
conftest.py does) costs nothing and a moved module fails only the tests that use it.
"""

from __future__ import annotations

import importlib
import logging
import os
import signal
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STMCTS = [sys.executable, "-m", "stmcts.cli"]
TINY = ["mission.steps=2", "mission.actions_per_step=2", "planner.iterations=5"]


# ---------------------------------------------------------------------------------------------
# The command
# ---------------------------------------------------------------------------------------------


@dataclass
class Result:
    """What a finished command left: as subprocess.CompletedProcess has it."""

    args: list[str]
    returncode: int
    stdout: str
    stderr: str


def run_cli_subprocess(args, cwd, timeout=300, env=None):
    """`stmcts ARGS` in a process of its own (`python -m stmcts.cli`), as a user runs it."""
    e = dict(os.environ)
    e.pop("HYDRA_FULL_ERROR", None)
    e.update(env or {})
    return subprocess.run([*STMCTS, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=e)


def start_cli(args, cwd, env=None):
    """`stmcts ARGS` started in a process of its own, its output piped; the caller waits for it."""
    e = dict(os.environ)
    e.pop("HYDRA_FULL_ERROR", None)
    e.update(env or {})
    return subprocess.Popen([*STMCTS, *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=e)


# Read once, when the interpreter starts: a variable of these that a test sets would change
# nothing in this process, so such a test needs run_cli_subprocess.
_READ_AT_START = ("PYTHON", "NUMBA_", "OMP_", "OPENBLAS_", "MKL_")


def run_cli(args, cwd, timeout=None, env=None):
    """`stmcts ARGS` run in this process by ``stmcts.cli.main(args)``, as run_cli_subprocess runs
    it in another: in `cwd`, with `env` added to the environment (PYTHONPATH added to sys.path),
    and the exit code, standard output and standard error captured at the file descriptors.
    Whatever the command leaves in the process is undone afterwards (:class:`_ProcessState`).
    `timeout` is accepted for the same signature and ignored: a command here cannot be killed.
    """
    env = dict(env or {})
    late = sorted(k for k in env if k != "PYTHONPATH" and k.startswith(_READ_AT_START))
    if late:
        raise ValueError(f"{', '.join(late)} take effect only in a new process: use run_cli_subprocess")
    from stmcts.cli import main

    paths = [str(cwd), *(p for p in env.pop("PYTHONPATH", "").split(os.pathsep) if p)]
    with _Captured() as out, _ProcessState(cwd, paths, env):
        sys.argv = ["stmcts", *args]
        code = _exit_code(main, list(args))
    return Result(list(args), code, out.stdout, out.stderr)


def _exit_code(main, args) -> int:
    """What a process running ``main(args)`` would exit with; an uncaught exception's traceback
    goes to standard error, as Python prints it."""
    try:
        main(args)
    except SystemExit as e:
        if e.code is None:
            return 0
        if isinstance(e.code, int):
            return e.code & 0xFF
        print(e.code, file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        traceback.print_exc()
        return -signal.SIGINT
    except Exception:
        traceback.print_exc()
        return 1
    return 0


class _Captured:
    """Standard output and error sent to files at descriptors 1 and 2 (so that what a child
    process or C code writes is caught too), and sys.stdout and sys.stderr opened on those
    descriptors, as in a process whose output is piped."""

    def __enter__(self) -> _Captured:
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
        self._streams = sys.stdout, sys.stderr
        self._files = [tempfile.TemporaryFile() for _ in range(2)]
        self._saved = [os.dup(1), os.dup(2)]
        for fd, f in zip((1, 2), self._files, strict=True):
            os.dup2(f.fileno(), fd)
        self._mine = (open(1, "w", encoding="utf-8", closefd=False),
                      open(2, "w", encoding="utf-8", errors="backslashreplace", closefd=False, buffering=1))
        sys.stdout, sys.stderr = self._mine
        return self

    def __exit__(self, *exc) -> None:
        sys.stdout, sys.stderr = self._streams  # the command may have wrapped its own
        for stream in self._mine:
            try:
                stream.close()  # flushes; closefd=False: descriptors 1 and 2 stay open
            except (OSError, ValueError):
                pass
        for fd, saved in zip((1, 2), self._saved, strict=True):
            os.dup2(saved, fd)
            os.close(saved)
        self.stdout, self.stderr = (_read(f) for f in self._files)


def _read(f) -> str:
    with f:
        f.seek(0)
        return f.read().decode("utf-8", errors="replace")


class _ProcessState:
    """The state of the process that a command run in it changes and a new process would not
    have: saved on entry, put back (and what the command opened, closed) on exit.

    Generic: the working directory, sys.argv, sys.path (the cwd and PYTHONPATH entries of a
    new process) and the modules imported from those entries, os.environ, the SIGINT and
    SIGTERM handlers (SIGINT at Python's default, as in a new process), every logger's
    handlers, level and flags, the warnings filters, Matplotlib's settings and figures.
    Of Hydra and joblib: GlobalHydra, HydraConfig, BasicSweeper's batch check, loky's
    reusable workers (they keep the descriptors and environment they started with).
    Of stmcts, each looked up with a default since the command layer is being rewritten:
    the folder locks this process took (stmcts.locks._held) and stmcts.cli._SIGINTS.
    """

    def __init__(self, cwd, paths, env):
        self.cwd, self.paths, self.env = Path(cwd), paths, env

    def __enter__(self) -> _ProcessState:
        self._cwd = os.getcwd()
        self._argv = sys.argv
        self._path = sys.path[:]
        self._modules = set(sys.modules)
        self._environ = dict(os.environ)
        self._signals = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        self._logging = _logging_state()
        self._warnings = warnings.filters[:]
        # the folders a new process would import from that this one does not already
        known = {os.path.realpath(p) for p in sys.path}
        self._added = [os.path.realpath(p) for p in self.paths if os.path.realpath(p) not in known]
        self._locks = set(_held_locks())
        _forget_hydra()
        _clear_sigints()

        os.chdir(self.cwd)
        sys.path[:0] = self.paths
        importlib.invalidate_caches()  # a plug-in written since the last look at its folder
        os.environ.pop("HYDRA_FULL_ERROR", None)
        os.environ.update(self.env)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        return self

    def __exit__(self, *exc) -> None:
        _release_locks(set(_held_locks()) - self._locks)
        _clear_sigints()
        _forget_hydra()
        _stop_loky()
        _restore_logging(self._logging)
        warnings.filters[:] = self._warnings
        _reset_matplotlib()
        for s, handler in self._signals.items():
            signal.signal(s, handler)
        os.environ.clear()
        os.environ.update(self._environ)
        for name in set(sys.modules) - self._modules:  # a plug-in: the next command may bring another of that name
            if not name.startswith("stmcts") and _under(sys.modules[name], self._added):
                del sys.modules[name]
        sys.path[:] = self._path
        sys.argv = self._argv  # the command binds a list of its own
        os.chdir(self._cwd)


def _under(module, folders) -> bool:
    places = [getattr(module, "__file__", None), *(getattr(module, "__path__", None) or [])]
    return any(p and os.path.realpath(p).startswith(tuple(f + os.sep for f in folders)) for p in places)


def _logging_state():
    loggers = [logging.getLogger(), *(lg for lg in logging.Logger.manager.loggerDict.values() if isinstance(lg, logging.Logger))]
    return logging.root.manager.disable, {lg: (lg.handlers[:], lg.level, lg.disabled, lg.propagate) for lg in loggers}


def _restore_logging(state) -> None:
    disable, saved = state
    kept = {h for handlers, *_ in saved.values() for h in handlers}
    loggers = [logging.getLogger(), *(lg for lg in logging.Logger.manager.loggerDict.values() if isinstance(lg, logging.Logger))]
    for lg in loggers:
        for h in lg.handlers:
            if h not in kept:
                h.close()  # Hydra's file handler holds the run's stmcts.log open
        handlers, level, disabled, propagate = saved.get(lg, ([], logging.NOTSET, False, True))
        lg.handlers[:] = handlers
        lg.setLevel(level)
        lg.disabled, lg.propagate = disabled, propagate
    logging.disable(disable)


def _forget_hydra() -> None:
    """Hydra's singletons as a new process has them: no initialised Hydra, no job's config
    (stmcts reads HydraConfig to find the folder a command was run in)."""
    if "hydra" not in sys.modules:
        return
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig

    GlobalHydra.instance().clear()
    HydraConfig.instance().cfg = None


def _stop_loky() -> None:
    """joblib keeps its worker processes for the next sweep; they would write to this command's
    captured output and keep its environment. A new process starts its own."""
    mod = sys.modules.get("joblib.externals.loky.reusable_executor")
    executor = getattr(mod, "_executor", None)
    if executor is not None:
        executor.shutdown(wait=True, kill_workers=True)


def _reset_matplotlib() -> None:
    if "matplotlib" not in sys.modules:
        return
    import matplotlib

    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close("all")
    matplotlib.rc_file_defaults()


def _held_locks():
    held = getattr(sys.modules.get("stmcts.locks"), "_held", None)
    return list(held) if isinstance(held, dict) else []


def _release_locks(folders) -> None:
    locks = sys.modules.get("stmcts.locks")
    release = getattr(locks, "release", None)
    held = getattr(locks, "_held", {})
    for folder in folders:
        if release is not None:
            release(folder)
        else:
            os.close(held.pop(folder))


def _clear_sigints() -> None:
    seen = getattr(sys.modules.get("stmcts.cli"), "_SIGINTS", None)
    if isinstance(seen, list):
        seen.clear()


# ---------------------------------------------------------------------------------------------
# What the tests check
# ---------------------------------------------------------------------------------------------


def one_line(r, code=2, prefix="stmcts: error:"):
    """The error contract: exit `code`, no traceback, one line '`prefix` ...'; returns it."""
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == code and "Traceback" not in r.stderr, r.stderr
    assert len(lines) == 1 and lines[0].startswith(prefix), r.stderr
    return lines[0]


def wait_for(path, timeout=120):
    """Until `path` exists (a run in another process has got that far)."""
    deadline = time.time() + timeout
    while not path.exists():
        assert time.time() < deadline, f"{path} never appeared"
        time.sleep(0.05)


def preflight(overrides, multirun=False):
    """What `stmcts run [-m] OVERRIDES` checks before any job runs, without running one: None,
    or PreflightError with its one line (Hydra's composition errors described as the CLI does)."""
    from hydra import initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from hydra.types import RunMode
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    from stmcts.config import register_configs
    from stmcts.preflight import PreflightError, check_run, describe, plan

    check_run(list(overrides), prints=True, multirun=multirun)
    if not multirun:
        return None
    register_configs()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_module("stmcts.conf", version_base="1.3"):
            loader = GlobalHydra.instance().config_loader()
            try:  # as the command: Hydra's and OmegaConf's errors, in composing or planning, are one line
                master = loader.load_configuration("config", overrides=list(overrides), run_mode=RunMode.MULTIRUN)
                plan(master, loader, OmegaConf.to_container(master.hydra.overrides.task, resolve=False))
            except (HydraException, OmegaConfBaseException) as e:
                raise PreflightError(describe(e, overrides=list(overrides))) from None
    finally:
        GlobalHydra.instance().clear()


def compose(overrides):
    """The Config that `stmcts run OVERRIDES` would run, by Hydra's compose API."""
    from stmcts.config import compose as compose_config

    return compose_config(overrides)


# ---------------------------------------------------------------------------------------------
# A decision to search from
# ---------------------------------------------------------------------------------------------


def decision_state(kind, seed, noise_only=False, amplitude=1.0, empty=False):
    """A mid-mission decision: a GP fitted to one step of samples (near the hotspot, or of
    noise alone scaled by `amplitude`; none with `empty`, as at a mission's first decision) and
    the planner of `kind` at the default settings."""
    import numpy as np

    from stmcts.config import Config
    from stmcts.mission import make_gp, make_library
    from stmcts.planners.mpts import MPTS
    from stmcts.planners.pareto import ParetoMCTS
    from stmcts.planners.uct import UCT
    from stmcts.world.currents import RotatingUniformCurrent
    from stmcts.world.fields import hotspot_density
    from stmcts.world.forecast import ForecastCurrent
    from stmcts.world.grid import Grid
    from stmcts.world.streams import spawn_streams

    cfg = Config(planner={"uct": UCT, "pareto": ParetoMCTS, "mpts": MPTS}[kind]())
    lib = make_library(cfg)
    rng = np.random.default_rng(seed)
    pose = np.array([-12.0, -46.0, -0.3]) if not noise_only else np.array([50.0, 50.0, 1.0])
    X = []
    for _ in range(5):
        k = int(rng.choice(np.flatnonzero(lib.valid(pose, -75, 75))))
        X.append(lib.place_points(pose, k))
        pose = lib.end_pose(pose, k)
    X = np.vstack(X)
    y = rng.standard_normal(X.shape[0]) * 1e-5
    if noise_only:
        y *= amplitude
    else:
        y += hotspot_density(X, np.array([0.0, -50.0]))
    gp = make_gp(cfg.gp) if empty else make_gp(cfg.gp).fit(X, y)
    fc = ForecastCurrent(RotatingUniformCurrent(), Grid(), spawn_streams(seed)[0], cfg.forecast.noise_std)
    return cfg, lib, gp, pose, fc


def make_planner(cfg, lib, fc, **changes):
    """cfg's planner with `changes`, reset for the decision of :func:`decision_state`."""
    import dataclasses

    from stmcts.planners import PlannerContext
    from stmcts.world.grid import Grid

    planner = dataclasses.replace(cfg.planner, **changes)
    planner.reset(PlannerContext(lib, Grid(), (-75.0, 75.0), fc, fc.truth, cfg.sensor.noise_std, 60, 5))
    return planner

