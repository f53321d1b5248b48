"""Before Hydra runs anything: the command line checked, every job of a sweep planned, every
output folder checked.

:func:`plan` composes the config (once per combination of swept config groups), checks every
swept value once, expands the sweep into its jobs exactly as Hydra's basic sweeper does, works
out each job's folder, and refuses, with one line and exit code 2 and nothing written:

* bad keys and values (:mod:`stmcts.config`), sweeps without ``-m``, empty or oversized sweeps;
* output folders that cannot be (a file on the path, a name too long, no permission, empty);
* two jobs mapped to one folder;
* a folder that holds another run (another seed or settings), unless ``output.overwrite=true``.

A folder that holds this same job completed is skipped (``output.resume``); one that holds this
job unfinished, or another run with ``output.overwrite=true``, is cleared of the old run's files
before the job starts. The resolved run or sweep folder is pinned as an override, so that what
was checked is what Hydra uses.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stmcts import locks
from stmcts.identity import HOW_NOT_WHAT

MAX_JOBS = 100_000
#: The files a run writes into its folder (besides Hydra's .hydra/).
RUN_FILES = ("manifest.json", "metrics.parquet", "trajectory.parquet", "samples.parquet", "snapshots.parquet", "stmcts.log")


class PreflightError(Exception):
    """One line for the user; exit code 2."""


@dataclass
class Job:
    num: int
    overrides: list[str]  # the task overrides, as Hydra records them
    folder: Path
    action: str = "run"  # run | skip (completed already) | clear (remove the old run's files, then run)


@dataclass
class Plan:
    multirun: bool
    jobs: list[Job] = field(default_factory=list)
    pinned: list[str] = field(default_factory=list)  # overrides appended to the command line
    runs: bool = True  # False for --cfg / --info: checked, printed, not run
    sweep_dir: Path | None = None
    resume: bool = True
    overwrite: bool = False


# ------------------------------------------------------------------------------------------------
# The command line
# ------------------------------------------------------------------------------------------------

_FLAGS_WITH_VALUE = {"--cfg", "-c", "--package", "-p", "--config-name", "-cn", "--config-dir", "-cd",
                     "--info", "-i", "--experimental-rerun", "--config-path", "-cp", "-sc", "--shell-completion"}


@dataclass
class CommandLine:
    overrides: list[str]
    flags: list[str] = field(default_factory=list)  # the options, with their values, as given
    given: list[str] = field(default_factory=list)  # the overrides as given (no search path added)
    multirun: bool = False
    config_name: str = "config"
    config_dirs: list[str] = field(default_factory=list)
    prints: bool = False  # --cfg, --info: compose, check, print; no job
    passthrough: bool = False  # --help, --hydra-help, --version, -sc: Hydra answers alone
    rerun: bool = False


def parse_command_line(args: list[str]) -> CommandLine:
    cl = CommandLine(overrides=[])
    it = iter(enumerate(args))
    for _, a in it:
        flag, eq, inline = a.partition("=")
        if a.startswith("-"):
            cl.flags.append(a)
        if a in ("-m", "--multirun"):
            cl.multirun = True
        elif a in ("-h", "--help", "--hydra-help", "--version"):
            cl.passthrough = True
        elif a == "--resolve":
            continue
        elif flag in _FLAGS_WITH_VALUE:
            value = inline if eq else next(it, (None, None))[1]
            if not eq and value is not None:
                cl.flags.append(value)
            if flag in ("--config-dir", "-cd"):
                cl.config_dirs.append(value or "")
            elif flag in ("--config-name", "-cn"):
                cl.config_name = value or ""
            elif flag in ("--config-path", "-cp"):
                raise PreflightError(f"{flag} is not supported: use --config-dir DIR to add your own configs")
            elif flag == "--experimental-rerun":
                cl.rerun = True
            elif flag in ("-sc", "--shell-completion"):
                cl.passthrough = True
            else:  # --cfg, --info, --package
                cl.prints = True
        elif a.startswith("-"):
            raise PreflightError(f"unknown option {a!r}; see stmcts run --help")
        else:
            cl.overrides.append(a)
            cl.given.append(a)
    if cl.config_dirs:
        paths = ",".join(f"file://{Path(d).resolve()}" for d in cl.config_dirs)
        cl.overrides.append(f"hydra.searchpath=[{paths}]")
    return cl


# ------------------------------------------------------------------------------------------------
# Sweeps
# ------------------------------------------------------------------------------------------------


def _groups() -> set[str]:
    from importlib.resources import files

    out = set()
    root = files("stmcts.conf")

    def walk(node, prefix):
        for p in node.iterdir():
            if p.is_dir() and not p.name.startswith("_"):
                out.add(prefix + p.name)
                walk(p, prefix + p.name + "/")

    walk(root, "")
    return out


def _sweep_length(o) -> int:
    """The number of values of a sweep override, without listing a long range."""
    from hydra.core.override_parser.types import RangeSweep

    v = o.value()
    if isinstance(v, RangeSweep):
        start, stop, step = v.start, v.stop, v.step
        if step == 0:
            raise PreflightError(f"{o.input_line}: a range with step 0")
        return max(0, math.ceil((stop - start) / step))
    return len(list(o.sweep_string_iterator()))


def _ascii(overrides: list[str]) -> None:
    for o in overrides:
        bad = [c for c in o if ord(c) > 127 or (ord(c) < 32)]
        if bad:
            raise PreflightError(f"{o!r}: keys and values must be plain ASCII (found {bad[0]!r}); quote file paths "
                                 "with other characters in a config file instead")


def _first_line(e: BaseException) -> str:
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    return lines[0] if lines else type(e).__name__


def parse_overrides(overrides: list[str]):
    from hydra.core.override_parser.overrides_parser import OverridesParser

    _ascii(overrides)
    parser = OverridesParser.create()
    out = []
    for o in overrides:
        try:
            out.extend(parser.parse_overrides([o]))
        except Exception as e:  # noqa: BLE001 - Hydra's lexer and parser errors
            raise PreflightError(f"{o!r} is not an override key=value: {_first_line(e)}") from None
    for o in out:
        key = o.get_key_element().lstrip("+~")
        if not o.is_sweep_override() and isinstance(o.value(), list) and key in _groups() | {"planner", "model"}:
            raise PreflightError(f"{o.input_line}: a list is not one {key}; to run one job each, use -m {key}=a,b")
    return out


# ------------------------------------------------------------------------------------------------
# Folders
# ------------------------------------------------------------------------------------------------


def check_folder(path: Path, key: str) -> None:
    """A folder a run can be written to: no file on the way, short enough names, writable."""
    text = str(path)
    if not text or text.strip() == "":
        raise PreflightError(f"{key}='' is not allowed: name a folder for the run")
    for part in path.parts:
        if len(part.encode()) > 255:
            raise PreflightError(f"{key}: the name {part[:40]}... is {len(part.encode())} bytes, more than the 255 a folder name may have")
    if len(text.encode()) > 4000:
        raise PreflightError(f"{key}: the path is {len(text.encode())} bytes long; at most 4000")
    p = path if path.is_absolute() else Path.cwd() / path
    probe = p
    while True:
        if probe.exists():
            if not probe.is_dir():
                raise PreflightError(f"{key}={text}: {probe} is a file, not a folder")
            if not os.access(probe, os.W_OK | os.X_OK):
                raise PreflightError(f"{key}={text}: cannot write in {probe} (permission denied)")
            break
        if probe.parent == probe:
            break
        probe = probe.parent


def read_manifest(folder: Path) -> dict | None | str:
    """The folder's manifest: a dict, None if there is none, or 'unreadable'."""
    f = folder / "manifest.json"
    if not f.exists():
        return None
    try:
        m = json.loads(f.read_text())
    except (OSError, ValueError):
        return "unreadable"
    return m if isinstance(m, dict) else "unreadable"


def identity(overrides: list) -> list[str]:
    """A job's overrides as a comparable identity: sorted, without HOW_NOT_WHAT."""
    return sorted(str(o) for o in overrides if str(o).split("=", 1)[0].lstrip("+~") not in HOW_NOT_WHAT)


def same_job(manifest: dict, overrides: list[str]) -> bool:
    """Whether a manifest records this job: the same task overrides, in any order."""
    theirs = manifest.get("overrides")
    return isinstance(theirs, list) and identity(theirs) == identity(overrides)


def decide(job: Job, resume: bool, overwrite: bool, key: str) -> None:
    """Set job.action from what its folder holds; PreflightError for another run's folder, or for
    one that another process is writing. A completed run of the same overrides is skipped only if
    the job finds its identity unchanged too (stmcts.runner): here, it is left alone."""
    try:
        locks.busy(job.folder, key, above=False)
    except locks.Busy as e:
        raise PreflightError(str(e)) from None
    m = read_manifest(job.folder)
    if m is None:
        leftovers = [f for f in RUN_FILES if (job.folder / f).exists()]
        job.action = "clear" if leftovers else "run"
        return
    if m != "unreadable" and same_job(m, job.overrides):
        job.action = "skip" if (resume and m.get("status") == "completed") else "clear"
        return
    if overwrite:
        job.action = "clear"
        return
    what = "an unreadable manifest.json" if m == "unreadable" else (
        f"another run (planner {m.get('planner')!r}, seed {m.get('seed')!r}, overrides {m.get('overrides')!r})")
    raise PreflightError(f"{key}={job.folder} holds {what}; choose another folder, or output.overwrite=true replaces it")


def _not_busy(folder: Path, key: str) -> None:
    try:
        locks.busy(folder, key)
    except locks.Busy as e:
        raise PreflightError(str(e)) from None


def claim(p: Plan) -> None:
    """Hold the run's folder, or the sweep's, for the rest of this process's life (stmcts.locks),
    then decide every job again under the lock: the folders may have changed since they were
    planned. PreflightError if another process writes there; a folder made for the lock and not
    kept is removed again."""
    folder, key = (p.sweep_dir, "hydra.sweep.dir") if p.multirun else (p.jobs[0].folder, "hydra.run.dir")
    made = [q for q in [folder, *folder.parents] if not q.exists()]
    try:
        locks.busy(folder, key)  # the folders above, as well
        locks.hold(folder, key)
    except locks.Busy as e:
        raise PreflightError(str(e)) from None
    except OSError as e:
        raise PreflightError(f"{key}={folder}: cannot write there ({e.strerror or e})") from None
    try:
        if not p.multirun:
            decide(p.jobs[0], p.resume, p.overwrite, key)
            return
        existing = {q.name for q in folder.iterdir()}
        top = len(folder.parts) + 1
        for job in p.jobs:
            if job.folder.name in existing or len(job.folder.parts) > top:
                decide(job, p.resume, p.overwrite, "hydra.sweep.subdir")
    except PreflightError:
        locks.release(folder)
        for q in made:  # the folders made for the lock (the lock file stays: another may have it open)
            try:
                q.rmdir()
            except OSError:
                break
        raise


def clear(folder: Path, log_open: bool = False) -> None:
    """Remove an old run's files from its folder (stmcts.runner rewrites .hydra/ once the job
    runs). With `log_open` (a job clearing its own folder, its log already open for appending),
    the log is emptied rather than removed, so that what the job logs next still lands in it."""
    for f in RUN_FILES:
        try:
            if log_open and f == "stmcts.log" and (folder / f).is_file():
                os.truncate(folder / f, 0)
                continue
            (folder / f).unlink(missing_ok=True)
        except IsADirectoryError:
            raise PreflightError(f"{folder / f} is a folder where a run's file belongs") from None
    for tmp in folder.glob(".*.tmp"):
        tmp.unlink(missing_ok=True)


# ------------------------------------------------------------------------------------------------
# The plan
# ------------------------------------------------------------------------------------------------

_INTERP = re.compile(r"\$\{([^${}]+)\}")


def _template_value(expr: str, cfg, job_num: int, values: dict[str, str], choices: dict[str, str]):
    """The value of one ${...} of a folder template for one job, without composing the job."""
    from omegaconf import OmegaConf

    if expr == "hydra.job.num":
        return job_num
    if expr.startswith("hydra:"):
        path = expr[len("hydra:"):]
        if path.startswith("runtime.choices."):
            return choices.get(path[len("runtime.choices."):])
        if path == "job.num":
            return job_num
        return OmegaConf.select(cfg.hydra, path)
    if expr in values:
        return _typed(cfg, expr, values[expr])
    v = OmegaConf.select(cfg, expr, throw_on_missing=False)
    return v


def _typed(cfg, key: str, raw: str):
    """An override's value as the job's config will hold it, and so as Hydra prints it into a
    folder name: a float key given '0' holds 0.0 ('std0.0'), a bool key given 'true' holds True,
    an untyped key given '1e-3' holds 0.001."""
    from omegaconf import DictConfig
    from omegaconf.nodes import FloatNode

    parent_key, _, leaf = key.rpartition(".")
    parent = cfg if not parent_key else _select_node(cfg, parent_key)
    node = parent._get_node(leaf) if isinstance(parent, DictConfig) else None
    if _PLAIN_INT.fullmatch(raw) and not isinstance(node, FloatNode):
        return raw  # the common case (seeds), without the parser
    try:
        from hydra.core.override_parser.overrides_parser import OverridesParser

        value = OverridesParser.create().parse_override(f"{key}={raw}").value()
        return float(value) if isinstance(node, FloatNode) and isinstance(value, (int, float)) else value
    except Exception:  # noqa: BLE001 - the check phase has already reported a bad value
        return raw


_PLAIN_INT = re.compile(r"-?[0-9]+")


def _select_node(cfg, key: str):
    from omegaconf import OmegaConf

    try:
        return OmegaConf.select(cfg, key, throw_on_missing=False)
    except Exception:  # noqa: BLE001 - an interpolation the check phase has already reported
        return None


def _resolve_template(template: str, cfg, job_num: int, values: dict[str, str], choices: dict[str, str], key: str) -> str:
    def repl(m):
        v = _template_value(m.group(1).strip(), cfg, job_num, values, choices)
        if v is None:
            raise PreflightError(f"{key}: ${{{m.group(1)}}} has no value for job {job_num}")
        return str(v)

    out = _INTERP.sub(repl, template)
    if "${" in out:
        raise PreflightError(f"{key}={template!r}: only plain ${{key}} interpolations are supported in folder names")
    return out


def plan(cl: CommandLine) -> Plan:
    """Check everything and plan the jobs (module docstring). Raises PreflightError."""
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from hydra.errors import HydraException
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    from stmcts.config import ConfigError, register_configs, to_config

    if cl.rerun:
        raise PreflightError("--experimental-rerun unpickles a file, which runs whatever code it holds; it is refused "
                             "(rerun a job with its overrides from .hydra/overrides.yaml instead)")
    if not cl.config_name:
        raise PreflightError("--config-name needs a name")
    register_configs()
    parsed = parse_overrides(cl.overrides)
    groups = _groups()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_module("stmcts.conf", version_base="1.3"):
            # 1. the sweep: the config's own sweeper params (a preset), then the command line
            _count_jobs(parsed)  # before composing anything: a huge command-line sweep fails at once
            first = [o.input_line if not o.is_sweep_override() else f"{o.get_key_element()}={_first(o)}" for o in parsed]
            base = _compose(compose, cl.config_name, first, parsed)
            multirun = cl.multirun or str(OmegaConf.select(base, "hydra.mode")).endswith("MULTIRUN")
            preset = OmegaConf.select(base, "hydra.sweeper.params") or {}
            sweep = parse_overrides([f"{k}={v}" for k, v in preset.items()]) if multirun else []
            by_key: dict[str, Any] = {o.get_key_element(): o for o in sweep}
            for o in parsed:
                by_key[o.get_key_element()] = o
            if not multirun:
                for o in parsed:
                    if o.is_sweep_override():
                        raise PreflightError(f"{o.input_line} is a sweep: add -m (--multirun) to run one job per value")
            _count_jobs(by_key.values())  # the preset's sweep with the command line's
            lists: list[tuple[str, list[str] | None, int]] = []
            for key, o in by_key.items():
                if o.is_sweep_override():
                    lists.append((key, [str(v) for v in o.sweep_string_iterator()], _sweep_length(o)))
                else:
                    lists.append((key, [o.get_value_element_as_str()], 1))
            # 2. check: one composition per combination of swept groups, every other value once
            group_keys = [k for k, vals, n in lists if n > 1 and (k.lstrip("+~") in groups or "/" in k)]
            value_keys = [k for k, vals, n in lists if n > 1 and k not in group_keys]
            fixed = {k: vals[0] for k, vals, n in lists if n == 1}
            composed: dict[tuple, Any] = {}
            group_values = [lists_by(lists)[k] for k in group_keys]
            for combo in itertools.product(*group_values):
                if not sweep and not group_keys:  # the base composition is this very case
                    composed[combo] = base
                    continue
                case = {**fixed, **dict(zip(group_keys, combo))}
                for k in value_keys:
                    case[k] = lists_by(lists)[k][0]
                cfg = _compose(compose, cl.config_name, [f"{k}={v}" for k, v in case.items()], parsed)
                composed[combo] = cfg
            cfg0 = next(iter(composed.values()))
            for k in value_keys:
                name = k.lstrip("+~")
                if name.startswith("hydra."):
                    continue
                vals = lists_by(lists)[k]
                if name == "seed":
                    for v in vals:
                        if not re.fullmatch(r"\d+", v) or int(v) >= 2**63:
                            raise PreflightError(f"seed={v} is not allowed: an integer in [0, 2^63)")
                    continue
                for cfg in composed.values():
                    old = OmegaConf.select(cfg, name)
                    for v in vals[1:]:
                        try:
                            OmegaConf.update(cfg, name, _parse_value(name, v), merge=True)
                            to_config(job_config(cfg))
                        except ConfigError as e:
                            raise PreflightError(str(e)) from None
                        except OmegaConfBaseException as e:
                            raise PreflightError(f"{name}={v}: {_first_line(e)}") from None
                    OmegaConf.update(cfg, name, old, merge=False)
            _check_hydra(cfg0)
            resume = bool(OmegaConf.select(cfg0, "output.resume"))
            overwrite = bool(OmegaConf.select(cfg0, "output.overwrite"))
            out = Plan(multirun=multirun, runs=not cl.prints, resume=resume, overwrite=overwrite,
                       pinned=["hydra.output_subdir=null"])  # stmcts.runner writes .hydra/ once a job runs
            if multirun and out.runs:
                _check_cluster(cfg0)
            # 3. the jobs and their folders
            HydraConfig.instance().set_config(cfg0)
            if not multirun:
                run_dir = _resolved(cfg0, "hydra.run.dir")
                check_folder(Path(run_dir), "hydra.run.dir")
                task = [o.input_line for o in parsed if not o.get_key_element().startswith(("hydra.", "hydra/"))
                        and not o.get_key_element().startswith("+hydra")]
                job = Job(0, task, Path(run_dir))
                if out.runs:
                    _not_busy(job.folder, "hydra.run.dir")
                    decide(job, resume, overwrite, "hydra.run.dir")
                out.jobs.append(job)
                out.pinned.append(f"hydra.run.dir={_quote(run_dir)}")
                return out
            sweep_dir = _resolved(cfg0, "hydra.sweep.dir")
            check_folder(Path(sweep_dir), "hydra.sweep.dir")
            out.sweep_dir = Path(sweep_dir)
            if out.runs:
                _not_busy(out.sweep_dir, "hydra.sweep.dir")
            out.pinned.append(f"hydra.sweep.dir={_quote(sweep_dir)}")
            template = OmegaConf.to_container(cfg0.hydra.sweep, resolve=False)["subdir"]
            task_keys = [k for k, _, _ in lists if not k.lstrip("+~").startswith(("hydra.", "hydra/"))]
            seen: dict[Path, Job] = {}
            keys = [k for k, _, _ in lists]
            # only folders that exist can hold a run: list the sweep folder once
            sd = Path(sweep_dir)
            existing = {p.name for p in sd.iterdir()} if sd.is_dir() else set()
            base_choices = {g: (dict(OmegaConf.to_container(c.hydra.runtime.choices)) if "runtime" in c.hydra else {})
                            for g, c in composed.items()}
            parts = _INTERP.split(str(template))  # literal, expr, literal, expr, ...
            cache: dict[tuple, Any] = {}  # (group combination, expr) -> value that does not vary by job
            for num, combo in enumerate(itertools.product(*[vals for _, vals, _ in lists])):
                values = dict(zip(keys, combo))
                gcombo = tuple(values[k] for k in group_keys)
                cfg = composed[gcombo]
                choices = dict(base_choices[gcombo])
                for k, v in values.items():
                    name = k.lstrip("+~")
                    if name in groups or "/" in name:
                        choices[name] = v
                plain = {k.lstrip("+~"): v for k, v in values.items()}
                out_parts = []
                for i, part in enumerate(parts):
                    if i % 2 == 0:
                        out_parts.append(part)
                        continue
                    expr = part.strip()
                    varies = expr in ("hydra.job.num", "hydra:job.num") or expr in plain or expr.startswith("hydra:runtime.choices.")
                    if varies:
                        v = _template_value(expr, cfg, num, plain, choices)
                    else:
                        if (gcombo, expr) not in cache:
                            cache[(gcombo, expr)] = _template_value(expr, cfg, num, plain, choices)
                        v = cache[(gcombo, expr)]
                    if v is None:
                        raise PreflightError(f"hydra.sweep.subdir: ${{{expr}}} has no value for job {num}")
                    out_parts.append(str(v))
                sub = "".join(out_parts)
                if any("${" in lit for lit in parts[::2]):
                    raise PreflightError(f"hydra.sweep.subdir={template!r}: only plain ${{key}} interpolations are supported")
                folder = Path(sweep_dir) / sub
                if Path(sub).is_absolute() or ".." in Path(sub).parts:
                    raise PreflightError(f"hydra.sweep.subdir={template!r} puts job {num} in {folder}, outside "
                                         f"hydra.sweep.dir={sweep_dir}: a job's folder lies inside its sweep's")
                job = Job(num, [f"{k}={values[k]}" for k in task_keys], folder)
                if folder in seen:
                    other = seen[folder]
                    swept = {f"{k}=" for k, _, n in lists if n > 1}

                    def show(j: Job) -> str:
                        return " ".join(o for o in j.overrides if o.split("=", 1)[0] + "=" in swept) or "the same values"

                    raise PreflightError(
                        f"jobs {other.num} ({show(other)}) and {num} ({show(job)}) would share "
                        f"the folder {folder}; put ${{hydra.job.num}} in hydra.sweep.subdir")
                seen[folder] = job
                for part in Path(sub).parts:
                    if len(part.encode()) > 255:
                        raise PreflightError(f"hydra.sweep.subdir: {part[:40]}... is longer than the 255 bytes a folder name may have")
                if out.runs and (existing is None or folder.name in existing or len(folder.parts) > len(Path(sweep_dir).parts) + 1):
                    decide(job, resume, overwrite, "hydra.sweep.subdir")
                out.jobs.append(job)
            return out
    except PreflightError:
        raise
    except ConfigError as e:
        raise PreflightError(str(e)) from None
    except (HydraException, OmegaConfBaseException) as e:
        raise PreflightError(_first_line(e)) from None
    finally:
        GlobalHydra.instance().clear()


def lists_by(lists) -> dict[str, list[str]]:
    return {k: vals for k, vals, _ in lists}


def _first(o) -> str:
    return next(iter(o.sweep_string_iterator()))


def _parse_value(name: str, v: str):
    """A swept value as Hydra would set it (its own grammar: numbers, lists, null, strings)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    o = OverridesParser.create().parse_overrides([f"{name}={v}"])[0]
    return o.value()


def _quote(path: str) -> str:
    """A path as one Hydra override value."""
    if re.fullmatch(r"[A-Za-z0-9_./:+@%-]+", path):
        return path
    return "'" + path.replace("\\", "\\\\").replace("'", "\\'") + "'"


def _resolved(cfg, key: str) -> str:
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:
        v = OmegaConf.select(cfg, key, throw_on_resolution_failure=True)
    except OmegaConfBaseException as e:
        raise PreflightError(f"{key}: {_first_line(e)}") from None
    if v is None or str(v).strip() == "":
        raise PreflightError(f"{key}='' is not allowed: name a folder for the run (not the current folder)")
    return str(v)


def _check_hydra(cfg) -> None:
    """The hydra.* values stmcts relies on."""
    from omegaconf import OmegaConf

    if OmegaConf.select(cfg, "hydra.output_subdir") != ".hydra":
        raise PreflightError("hydra.output_subdir cannot be changed: stmcts writes each run's .hydra/ itself, "
                             "once the run starts, and stmcts plot reads it there")
    target = str(OmegaConf.select(cfg, "hydra.launcher._target_") or "")
    if "joblib" in target.lower():
        n = OmegaConf.select(cfg, "hydra.launcher.n_jobs")
        if not isinstance(n, int) or isinstance(n, bool) or n == 0:
            raise PreflightError(f"hydra.launcher.n_jobs={n!r} is not allowed: an integer >= 1, or -1 for every core")


def _count_jobs(overrides) -> int:
    """The number of jobs the sweep overrides make; PreflightError for an empty sweep or more
    than MAX_JOBS (counted without expanding the values)."""
    n_jobs = 1
    for o in overrides:
        if o.is_sweep_override():
            n = _sweep_length(o)
            if n == 0:
                raise PreflightError(f"{o.input_line} sweeps no values")
            n_jobs *= n
            if n_jobs > MAX_JOBS:
                raise PreflightError(f"the sweep has {n_jobs:,} jobs or more; at most {MAX_JOBS:,} at once (split it)")
    return n_jobs


def _check_cluster(cfg) -> None:
    """A Slurm launcher needs Slurm's commands here: say so now, not after Hydra has prepared
    every job (minutes for thousands) and Submitit has failed with a traceback."""
    import shutil

    from omegaconf import OmegaConf

    if OmegaConf.select(cfg, "hydra.output_subdir") != ".hydra":
        raise PreflightError("hydra.output_subdir cannot be changed: stmcts writes each run's .hydra/ itself, "
                             "once the run starts, and stmcts plot reads it there")
    target = str(OmegaConf.select(cfg, "hydra.launcher._target_") or "")
    if target.endswith(".SlurmLauncher") and shutil.which("srun") is None:
        raise PreflightError("hydra/launcher=slurm needs a Slurm cluster, and this machine has no srun on PATH; "
                             "hydra/launcher=local runs the same jobs here")


def _compose(compose, name: str, overrides: list[str], parsed) -> Any:
    """Compose with Hydra's config, turning its errors into one line; the config is checked."""
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from stmcts.config import ConfigError, to_config

    try:
        cfg = compose(name, overrides=overrides, return_hydra_config=True)
    except (HydraException, OmegaConfBaseException) as e:
        raise PreflightError(describe(e, lambda key: _without(compose, name, overrides, key))) from None
    except Exception as e:  # noqa: BLE001 - Hydra raises plain ValueErrors for some overrides
        raise PreflightError(f"{' '.join(overrides)}: {_first_line(e)}") from None
    try:
        to_config(job_config(cfg))
    except ConfigError as e:
        raise PreflightError(str(e)) from None
    except OmegaConfBaseException as e:
        raise PreflightError(_first_line(e)) from None
    return cfg


def job_config(cfg):
    """The composed config without its hydra node (what a job's task function receives)."""
    from omegaconf import open_dict

    job = cfg.copy()
    with open_dict(job):
        del job["hydra"]
    return job


def describe(e: BaseException, base_config=None) -> str:
    """One line for a composition error: the key, the value, what is allowed. `base_config(key)`
    gives the config without the offending override, if known."""
    from hydra.errors import MissingConfigException

    text = str(e)
    if isinstance(e, MissingConfigException) and getattr(e, "options", None):
        m = re.search(r"Could not find '(.+)/([^/']+)'", text)
        if m:
            return f"{m.group(1)}={m.group(2)} is not an option; allowed: {', '.join(e.options)}"
        m = re.search(r"Cannot find primary config '([^']+)'", text)
        if m:
            return f"--config-name={m.group(1)} is not a config; allowed: {', '.join(e.options)}"
    m = re.search(r"Cannot find primary config '([^']+)'", text)
    if m:
        return f"--config-name={m.group(1)}: no such config (the shipped one is 'config'; --config-dir adds yours)"
    m = re.search(r"Could not override '([^']+)'", text)
    if m:
        from stmcts.config import unknown_key_message

        return unknown_key_message(m.group(1), base_config(m.group(1)) if base_config else None)
    m = re.search(r"Error merging override (\S+)", text)
    if m and e.__cause__ is not None:
        return f"{m.group(1)}: {_first_line(e.__cause__)}"
    return _first_line(e)


def _without(compose, name: str, overrides: list[str], key: str):
    rest = [o for o in overrides if o.split("=", 1)[0].lstrip("+~") != key]
    try:
        return compose(name, overrides=rest)
    except Exception:  # noqa: BLE001 - only for a better message
        return None


def failed_jobs(p: Plan) -> list[Job]:
    """After a sweep: the jobs whose folders do not hold a completed run of that job."""
    out = []
    for job in p.jobs:
        m = read_manifest(job.folder)
        if not (isinstance(m, dict) and m.get("status") == "completed" and same_job(m, job.overrides)):
            out.append(job)
    return out


def print_error(msg: str) -> None:
    try:
        print(f"stmcts: error: {msg}", file=sys.stderr)
    except OSError:
        pass
