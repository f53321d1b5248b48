"""One job inside Hydra: validate, run the mission, write the run folder, report.

Between time steps the tables are rewritten atomically, so a run killed at any moment leaves
valid parquet files of every completed step; Ctrl-C or SIGTERM also marks the manifest
``interrupted`` (exit 130 / 143), and an exception marks it ``failed``, as does a part's
``sys.exit()`` during the run (which would otherwise end the command with its code, 0 included).
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from stmcts import locks
from stmcts.config import Config, ConfigError, to_config

log = logging.getLogger("stmcts")


class _Interrupted(BaseException):
    """SIGINT or SIGTERM, raised between writes so the run folder is finalised consistently. A
    BaseException, as KeyboardInterrupt is, so that no ``except Exception`` on the way (a
    fallback around the compiled search, a user's planner) can swallow it."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _signal_of(e: BaseException) -> int | None:
    """The signal that `e` stands for: an interruption itself, or one that C code (a compiled
    function's dispatcher, between its return and the caller) re-raised as another exception,
    ``SystemError: ... returned a result with an exception set``, with the interruption as its
    cause. None: not an interruption."""
    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, _Interrupted):
            return e.signum
        if isinstance(e, KeyboardInterrupt):
            return signal.SIGINT
        e = e.__cause__
    return None


class _Signals:
    """SIGINT/SIGTERM handlers that hold a signal back while the tables are being written, so
    the files on disk and the manifest's steps_completed always describe the same steps; once
    the run is being finalised every later signal is ignored, and so is a burst (those within
    BURST seconds of the first). An interruption that a part's own code caught and dropped (a
    bare ``except:``) is raised again at the end of the step (:meth:`check`); a signal after the
    burst while it is still dropped calls `dropped` (which ends the run there and then)."""

    BURST = 1.0  # [s]

    def __init__(self, dropped: Callable[[int], None] | None = None) -> None:
        self.pending: int | None = None
        self.critical = False
        self.fired = False  # a signal has been raised
        self.signum: int | None = None
        self.at = 0.0
        self.handling = False  # the run is being finalised
        self.dropped = dropped

    def handler(self, signum, frame) -> None:
        if self.handling or (self.fired and time.monotonic() - self.at < self.BURST):
            return  # the first one decides
        if self.critical:
            self.pending = signum
            return
        if self.fired and self.dropped is not None:  # raised before, and something swallowed it
            self.dropped(signum)
        self._raise(signum)

    def _raise(self, signum: int) -> NoReturn:  # noqa: F821
        self.fired, self.signum, self.at = True, signum, time.monotonic()
        raise _Interrupted(signum)

    def check(self) -> None:
        """Raise again an interruption that was raised and then dropped."""
        if self.fired and not self.handling:
            raise _Interrupted(self.signum)

    def __enter__(self) -> _Signals:
        self.critical = True
        return self

    def __exit__(self, *exc) -> None:
        self.critical = False
        if self.pending is not None and exc[0] is None and not self.handling:
            signum, self.pending = self.pending, None
            self._raise(signum)


def _origin(e: BaseException) -> str:
    """Where `e` was raised: the file, line and function of its innermost Python frame."""
    tb = e.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    if tb is None:
        return "an unknown place"
    code = tb.tb_frame.f_code
    return f"{Path(code.co_filename).name}:{tb.tb_lineno} ({code.co_name})"


def summary(cfg: Config, name: str, metrics, wall: float, folder: Path) -> str:
    r = np.asarray([m["rmse"] for m in metrics])
    d = np.asarray([m["distance"] for m in metrics])
    return (
        f"{name} seed={cfg.seed}: mean RMSE {r.mean():.4g}, final RMSE {r[-1]:.4g}, "
        f"mean distance {d.mean():.1f} m, wall {wall:.1f} s -> {folder}"
    )


def run_to_folder(
    cfg: Config, folder: Path, progress: bool = False, overrides: list[str] | None = None, name: str | None = None,
    identity: dict | None = None, defaults: dict | None = None,
) -> dict:
    """Run one mission writing its tables and manifest into `folder`; return the manifest.
    `name` labels the planner (default: its class's ``name``); `identity` (stmcts.identity.of) is
    recorded in the manifest, the resolved config beside it, and `defaults` (:func:`package_defaults`).

    After every step the tables, then the manifest (with steps_completed), are rewritten
    atomically inside a section that holds SIGINT/SIGTERM back, so they always agree. A signal
    ends the run as ``interrupted`` (exit 128 + signal), or as ``completed`` if every step was
    already written."""
    from stmcts import io
    from stmcts.components import failure
    from stmcts.config import build_planner
    from stmcts.mission import MissionError, planner_name, run_mission

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    planner = build_planner(cfg)
    name = name or planner_name(planner)
    manifest = io.new_manifest(cfg.seed, name, overrides or [], baseline=bool(getattr(planner, "baseline", False)))
    if identity is not None:
        manifest["identity"] = {k: identity[k] for k in ("digest", "stmcts", "inputs", "parts")}
        manifest["config"] = identity["config"]
    if defaults is not None:
        manifest["defaults"] = defaults
    io.write_json(manifest, folder / io.MANIFEST)
    start = time.perf_counter()
    state: dict = {"steps": 0, "log": None}

    def finish(status: str, steps: int) -> None:
        manifest.update(
            status=status, steps_completed=steps, wall_seconds=round(time.perf_counter() - start, 3),
            finished=datetime.now(UTC).isoformat(timespec="seconds"),
        )
        io.write_json(manifest, folder / io.MANIFEST)

    def complete(mlog) -> None:
        if not (folder / "snapshots.parquet").exists():  # no snapshot step was reached
            io.write_tables(mlog, folder, names=("snapshots",))
        if mlog.time_budget is not None:
            manifest["time_budget"] = mlog.time_budget.report()
        manifest["summary"] = summary(cfg, name, mlog.metrics, time.perf_counter() - start, folder)
        finish(io.Status.completed, state["steps"])

    def dropped(signum: int) -> None:
        """A second signal while a part's code keeps swallowing the first: end the run here."""
        signals.handling = True
        try:
            if state["steps"] == cfg.mission.steps and state["log"] is not None:
                complete(state["log"])
            else:
                finish(io.Status.interrupted, state["steps"])
        except OSError:
            pass
        log.warning("%s again: a part's code caught the interruption and went on; %s keeps %d completed steps",
                    signal.Signals(signum).name, folder, state["steps"])
        logging.shutdown()
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(128 + signum)

    signals = _Signals(dropped)

    def on_step(mlog) -> None:
        with signals:
            io.write_tables(mlog, folder, names=("metrics", "trajectory", "samples"))
            if mlog.metrics[-1]["step"] in mlog.snapshots:
                io.write_tables(mlog, folder, names=("snapshots",))
            state["steps"] = len(mlog.metrics)
            state["log"] = mlog
            manifest["steps_completed"] = state["steps"]
            if mlog.time_budget is not None:
                manifest["time_budget"] = mlog.time_budget.report()
            io.write_json(manifest, folder / io.MANIFEST)
        signals.check()

    previous = {}
    if _main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, signals.handler)
    try:
        mlog = run_mission(cfg, on_step=on_step, progress=progress, name=name)
        with signals:
            complete(mlog)
    except BaseException as e:
        signum = _signal_of(e)
        signals.handling = True
        error = e
        if signum is None and not isinstance(e, Exception):
            if type(e).__module__.startswith("stmcts"):  # the command's own (stdout gone): not the run's
                raise
            # SystemExit from inside the mission: a part's code tried to end the process, which
            # would end the command with that code (0 for sys.exit()) and leave the run unfinished
            error = MissionError(f"{failure(e)} raised at {_origin(e)}: a part's code may not end the process "
                                 "during a run")
        if signum is None:  # a failure
            manifest["error"] = f"{type(error).__name__}: {error}"
            try:
                finish(io.Status.failed, state["steps"])
            except OSError:  # a full disk: the manifest keeps its last good state
                pass
            if error is e:
                raise
            raise error from e
        if state["steps"] == cfg.mission.steps and state["log"] is not None:  # every step written: it is complete
            complete(state["log"])
            log.warning("%s after the last step; %s holds the completed run", signal.Signals(signum).name, folder)
            return manifest
        finish(io.Status.interrupted, state["steps"])
        log.warning("%s after %d completed steps; %s keeps them", signal.Signals(signum).name, state["steps"], folder)
        raise SystemExit(128 + signum) from None
    finally:
        for sig, handler in previous.items():
            # after a signal, the rest of a burst must not interrupt the way out
            signal.signal(sig, signal.SIG_IGN if signals.handling else handler)
    return manifest


def _previous(folder: Path, overrides: list[str], ident: dict) -> tuple[float | None, str | None]:
    """(mean RMSE, None) of a completed run of this very job in `folder`: the same overrides and
    the same identity (stmcts.identity); else (None, why a completed run with these overrides
    does not count), or (None, None) when there is none."""
    import json

    from stmcts import identity
    from stmcts.folders import same_job

    try:
        manifest = json.loads((folder / "manifest.json").read_text())
    except (OSError, ValueError):
        return None, None
    if not isinstance(manifest, dict) or manifest.get("status") != "completed" or not same_job(manifest, overrides):
        return None, None
    why = identity.difference(manifest, ident)
    if why is not None:
        return None, why
    try:
        import pandas as pd

        return float(pd.read_parquet(folder / "metrics.parquet")["rmse"].mean()), None
    except Exception:  # noqa: BLE001 - an unreadable table: run it again
        return None, "its metrics.parquet cannot be read"


def _built_parts(cfg: Config) -> dict:
    """The pluggable parts as built, field by field (for the run's identity)."""
    from stmcts.components import to_node
    from stmcts.config import build_current, build_field, build_model, build_planner

    return {"planner": to_node(build_planner(cfg)), "model": to_node(build_model(cfg)),
            "env.current": to_node(build_current(cfg)), "env.field": to_node(build_field(cfg))}


def package_defaults(choices: dict) -> dict:
    """The value each key takes when `stmcts run` is given nothing but this choice of parts
    (planner=, model=, env/current=, env/field=), flattened as `stmcts plot` flattens a run's
    config, with the package's default choice of each group as 'choice:GROUP': the fixed
    sections' dataclass defaults, and each shipped option's node. A part of the user's own (a
    --config-dir option) has no defaults here."""
    from importlib.resources import files

    import yaml
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    from stmcts.config import OPTIONS, Config
    from stmcts.io import flatten

    cfg = OmegaConf.to_container(OmegaConf.structured(Config), enum_to_str=True)
    for group in OPTIONS:
        *path, leaf = group.split("/")
        parent = cfg
        for p in path:
            parent = parent[p]
        try:
            parent[leaf] = ConfigStore.instance().load(f"{group}/{choices.get(group)}.yaml").node
        except Exception:  # noqa: BLE001 - not a shipped option: no defaults for its keys
            del parent[leaf]
    out = flatten(OmegaConf.to_container(OmegaConf.create(cfg), resolve=True, enum_to_str=True))
    shipped = yaml.safe_load(files("stmcts.conf").joinpath("config.yaml").read_text())["defaults"]
    for entry in shipped:
        if isinstance(entry, dict):
            out.update({f"choice:{g}": v for g, v in entry.items() if " " not in g and g != "planner"})
    return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}


def _write_hydra_files(folder: Path, dcfg, hc) -> None:
    """Hydra's record of the job (.hydra/config.yaml, hydra.yaml, overrides.yaml), written once the
    job is known to run, so that a skipped run's files stay those of the run they describe (the
    pre-run check sets hydra.output_subdir to null for this)."""
    from omegaconf import OmegaConf

    from stmcts import io

    out = folder / ".hydra"
    out.mkdir(parents=True, exist_ok=True)
    for name, node in (("config.yaml", dcfg), ("hydra.yaml", OmegaConf.create({"hydra": hc})),
                       ("overrides.yaml", hc.overrides.task)):
        text = OmegaConf.to_yaml(node)
        io.atomic_write(out / name, lambda tmp, text=text: Path(tmp).write_text(text))


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def run_job(dcfg) -> float:
    """The body of the Hydra app; returns the mission's mean RMSE (for sweepers)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    hc = HydraConfig.get()
    multirun = hc.mode == RunMode.MULTIRUN
    try:
        cfg = to_config(dcfg)
    except ConfigError as e:  # what changed since the pre-run check (a file removed, say)
        if multirun:  # a failed job: the sweep goes on and counts it at the end
            print(f"stmcts: error: job {hc.job.num} ({' '.join(hc.overrides.task)}): {e}", file=sys.stderr)
            return float("nan")
        print(f"stmcts: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    progress = cfg.output.progress
    if progress is None:
        progress = (not multirun) and sys.stderr.isatty()
    folder = Path(hc.runtime.output_dir)
    overrides = list(hc.overrides.task)
    name = str(hc.runtime.choices.get("planner") or "") or None
    job = f"job {hc.job.num} ({' '.join(overrides)}): " if multirun else ""
    try:
        locks.hold(folder, "hydra.sweep.subdir" if multirun else "hydra.run.dir")
    except locks.Busy as e:
        print(f"stmcts: error: {job}{e}", file=sys.stderr)
        if multirun:
            return float("nan")
        raise SystemExit(2) from None
    except OSError as e:
        print(f"stmcts: error: {job}cannot write {folder}: {e.strerror or e}", file=sys.stderr)
        if multirun:
            return float("nan")
        raise SystemExit(1) from None
    try:
        return _run_held(cfg, dcfg, hc, folder, overrides, name, job, multirun, progress)
    finally:
        if multirun:  # a worker may run the next job; a single run keeps its folder to the end
            locks.release(folder)


def _run_held(cfg, dcfg, hc, folder: Path, overrides: list[str], name, job: str, multirun: bool, progress: bool) -> float:
    from omegaconf import OmegaConf

    from stmcts import identity
    from stmcts.folders import Job, PreflightError, clear, decide

    ident = identity.of(OmegaConf.to_container(dcfg, resolve=True), Path(hc.runtime.cwd), _built_parts(cfg))
    # what the folder holds, decided again under its lock: it may have changed since the pre-run
    # check, or lie where that check could not look
    held = Job(hc.job.num if multirun else 0, overrides, folder)
    try:
        decide(held, cfg.output.resume, cfg.output.overwrite, "hydra.sweep.subdir" if multirun else "hydra.run.dir")
    except PreflightError as e:
        print(f"stmcts: error: {job}{e}", file=sys.stderr)
        if multirun:
            return float("nan")
        raise SystemExit(2) from None
    if held.action == "clear":
        clear(folder, log_open=True)
    if cfg.output.resume:
        done, why = _previous(folder, overrides, ident)
        if done is not None:
            # not the run's log: a skipped run's files stay as they are
            print(f"stmcts: {folder} already holds this completed run; skipped (output.resume=false reruns it)")
            return done
        if why is not None:
            clear(folder, log_open=True)
            log.warning("%s held a completed run of these overrides, but %s: running it again", folder, why)
    defaults = package_defaults(dict(hc.runtime.choices))
    try:
        _write_hydra_files(folder, dcfg, hc)
        if progress:
            from tqdm.contrib.logging import logging_redirect_tqdm

            with logging_redirect_tqdm():
                manifest = run_to_folder(cfg, folder, progress=True, overrides=overrides, name=name, identity=ident,
                                         defaults=defaults)
        else:
            manifest = run_to_folder(cfg, folder, overrides=overrides, name=name, identity=ident, defaults=defaults)
    except Exception as e:  # noqa: BLE001 - one line for the user; the traceback goes to the log
        from stmcts.mission import MissionError

        _log_traceback(folder)
        from stmcts.components import failure

        if isinstance(e, OSError):
            cause = f"cannot write {getattr(e, 'filename', None) or folder}: {e.strerror or e}"
        else:  # one line, whatever a part's message holds
            cause = (str(e).splitlines() or [""])[0] if isinstance(e, MissionError) else failure(e)
        print(f"stmcts: error: {job}{cause} ({_what_the_manifest_says(folder)})", file=sys.stderr)
        if multirun:  # the sweep goes on; the command exits 1 at the end (stmcts.cli.run)
            return float("nan")
        raise SystemExit(1) from None
    log.info(manifest["summary"])
    import pandas as pd

    return float(pd.read_parquet(folder / "metrics.parquet")["rmse"].mean())


def _what_the_manifest_says(folder: Path) -> str:
    """After a failure: whether the manifest on disk says so (it cannot when the disk is full)."""
    import json

    try:
        status = json.loads((folder / "manifest.json").read_text()).get("status")
    except (OSError, ValueError, AttributeError):
        status = None
    if status == "failed":
        return f"run folder {folder} marked failed"
    return f"the manifest in {folder} could not be updated and says {status!r}" if status else f"no manifest in {folder}"


def _log_traceback(folder: Path) -> None:
    """The current exception's traceback, appended to the run's log only."""
    import traceback

    try:
        with open(folder / "stmcts.log", "a") as f:
            f.write(traceback.format_exc())
    except OSError:
        pass
