"""Before any job runs: every value checked, every job's folder worked out, checked and claimed.

A single run is checked by :func:`check_run` before Hydra starts: its config composed as Hydra
will compose it, its folder pinned. A sweep is checked by Hydra's sweeper, stmcts's own
(``hydra/sweeper=stmcts``, the default; :func:`sweep`): it expands the sweep as Hydra's basic
sweeper does, composes the config once per combination of swept config groups, checks every
swept value once, and resolves each job's folder in its own config before launching any job,
each with its folder pinned, so the folder checked is the folder written. A refusal is a
:class:`PreflightError`: one line, exit 2, nothing written. What each job's folder holds is
decided by the run store (stmcts.folders).
"""

from __future__ import annotations

import itertools
import math
import re
import shutil
from pathlib import Path
from typing import Any

from hydra import compose as hydra_compose
from hydra import initialize_config_module
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import RangeSweep
from hydra.errors import HydraException, MissingConfigException
from omegaconf import OmegaConf, open_dict, read_write
from omegaconf.errors import OmegaConfBaseException

from stmcts.config import ConfigError, register_configs, to_config, unknown_key_message
from stmcts.folders import Job, PreflightError, check_folder, claim, failed_jobs

MAX_JOBS = 100_000


class SweepFailed(Exception):
    """Some of a sweep's jobs did not complete (each said why as it ended); exit code 1."""


# ------------------------------------------------------------------------------------------------
# A single run
# ------------------------------------------------------------------------------------------------


def check_run(overrides: list[str], config_name: str = "config", config_dirs: list[str] = (), prints: bool = False,
              multirun: bool = False) -> str | None:
    """A single run's checks, before Hydra makes its folder: the config composed as Hydra will
    compose it, every value checked, the folder checked and claimed. Returns the folder resolved
    (to pin, so that a ${now:...} in it names the folder checked), or None with `prints` (--cfg,
    --info: the values only) and for a sweep, whose composition without its swept values is
    checked here and every job by the sweeper (:func:`sweep`)."""
    register_configs()
    if dirs := [d for d in config_dirs if d]:
        overrides = [*overrides, "hydra.searchpath=[" + ",".join(f"file://{Path(d).resolve()}" for d in dirs) + "]"]
    try:  # a sweep composed as its first job
        parsed = OverridesParser.create().parse_overrides(overrides)
        _count_jobs({o.get_key_element(): o for o in parsed}.values())  # the last of a key counts
        first = {o.input_line: f"{o.get_key_element()}={next(iter(o.sweep_string_iterator()), '')}" for o in parsed
                 if o.is_sweep_override() and o.is_discrete_sweep()}
    except Exception as e:  # noqa: BLE001 - Hydra's lexer and parser errors
        raise PreflightError(_first_line(e)) from None
    sweeps = list(first)
    GlobalHydra.instance().clear()
    try:
        with initialize_config_module("stmcts.conf", version_base="1.3"):
            def composed(os_: list[str]):
                return hydra_compose(config_name, overrides=[first.get(o, o) for o in os_], return_hydra_config=True)

            config = _compose(composed, overrides)
            if multirun or str(config.hydra.mode).endswith("MULTIRUN"):  # -m, or a preset's sweep
                return None
            if sweeps:
                raise PreflightError(f"{sweeps[0]} is a sweep: add -m (--multirun) to run one job per value")
            _check_values(config)
            if prints:
                return None
            _check_hydra(config)
            HydraConfig.instance().set_config(config)  # for ${hydra:...}
            folder = Path(_resolved(config, "hydra.run.dir"))
            check_folder(folder, "hydra.run.dir")
            job = Job(0, [o for o in overrides if not o.lstrip("+~").startswith(("hydra.", "hydra/"))], folder)
            claim(folder, "hydra.run.dir", [job], bool(config.output.resume), bool(config.output.overwrite))
            return str(folder)
    finally:
        GlobalHydra.instance().clear()


def _check_values(cfg) -> None:
    try:
        to_config(cfg)
    except ConfigError as e:
        raise PreflightError(str(e)) from None
    except OmegaConfBaseException as e:
        raise PreflightError(_first_line(e)) from None


def _check_hydra(cfg) -> None:
    """The hydra.* values stmcts relies on."""
    if OmegaConf.select(cfg, "hydra.output_subdir") is not None:
        raise PreflightError("hydra.output_subdir cannot be changed: stmcts writes each run's .hydra/ itself, "
                             "once the run starts, and stmcts plot reads it there")


def _resolved(cfg, key: str) -> str:
    try:
        v = OmegaConf.select(cfg, key, throw_on_resolution_failure=True)
    except OmegaConfBaseException as e:
        raise PreflightError(f"{key}: {_first_line(e)}") from None
    if v is None or str(v).strip() == "":
        raise PreflightError(f"{key}='' is not allowed: name a folder for the run (not the current folder)")
    return str(v)


# ------------------------------------------------------------------------------------------------
# A sweep
# ------------------------------------------------------------------------------------------------


def sweep(config, loader, launcher, lines: list[str], max_batch_size: int | None = None) -> list:
    """Plan every job (:func:`plan`), claim the sweep's folder, then launch the jobs in batches;
    SweepFailed if some did not complete (hydra_plugins.stmcts.StmctsSweeper)."""
    sweep_dir, jobs, pinned = plan(config, loader, lines)
    claim(sweep_dir, "hydra.sweep.dir", jobs, bool(config.output.resume), bool(config.output.overwrite))
    OmegaConf.save(config, sweep_dir / "multirun.yaml")
    if any(job.action != "skip" for job in jobs):
        _compile_once()
    size = max_batch_size or len(jobs)
    returns = []
    try:
        for start in range(0, len(jobs), size):
            returns.append(launcher.launch(pinned[start:start + size], initial_job_idx=start))
    except Exception as e:  # noqa: BLE001 - Hydra's own failure mid-sweep, in one line
        cause = (f"cannot write {getattr(e, 'filename', None) or 'a run folder'}: {e.strerror or e}"
                 if isinstance(e, OSError) else f"{type(e).__name__}: {_first_line(e)}")
        raise SweepFailed(f"{cause}; the sweep stopped with {len(failed_jobs(jobs))} of {len(jobs)} jobs not "
                          "completed (the same command resumes it)") from e
    if bad := failed_jobs(jobs):
        names = ", ".join(j.folder.name for j in bad[:5]) + (f" and {len(bad) - 5} more" if len(bad) > 5 else "")
        raise SweepFailed(f"{len(bad)} of {len(jobs)} jobs did not complete ({names}); each one's line above says why")
    return returns


def plan(config, loader, lines: list[str]) -> tuple[Path, list[Job], list[list[str]]]:
    """The sweep folder, the jobs, and each job's overrides with its folder pinned; PreflightError
    for anything that would fail."""
    _check_hydra(config)
    _check_launcher(config)
    parser = OverridesParser.create(config_loader=loader)
    try:
        parsed = parser.parse_overrides(lines)
    except Exception as e:  # noqa: BLE001 - Hydra's lexer and parser errors
        raise PreflightError(_first_line(e)) from None
    by_key: dict[str, Any] = {o.get_key_element(): o for o in parsed}  # the last one wins, in the first one's place
    _count_jobs(by_key.values())
    values = {k: list(o.sweep_string_iterator()) if o.is_sweep_override() else [o.get_value_element_as_str()]
              for k, o in by_key.items()}
    groups = [k for k, vs in values.items() if len(vs) > 1 and loader.get_group_options(k.lstrip("+~"))]
    swept = [k for k, vs in values.items() if len(vs) > 1 and k not in groups]
    typed = {}  # (key, value) -> the value as Hydra sets it

    def value(k: str, v: str) -> Any:
        if (k, v) not in typed:  # a plain integer (a seed) as Hydra's grammar reads it, without its parser
            typed[(k, v)] = int(v) if re.fullmatch(r"-?[1-9][0-9]*|0", v) else parser.parse_override(f"{k}={v}").value()
        return typed[(k, v)]

    composed = {}
    for combo in itertools.product(*(values[k] for k in groups)):
        case = {k: vs[0] for k, vs in values.items()} | dict(zip(groups, combo))
        composed[combo] = cfg = _compose(lambda os_: loader.load_sweep_config(config, os_), [f"{k}={v}" for k, v in case.items()])
        _check_values(cfg)
        for k in swept:
            name = k.lstrip("+~")
            if name == "seed":  # the one swept value that changes no check but its own
                if bad := [v for v in values[k] if not re.fullmatch(r"\d+", v) or int(v) >= 2**63]:
                    raise PreflightError(f"seed={bad[0]} is not allowed: an integer in [0, 2^63)")
            elif not name.startswith("hydra."):
                for v in values[k][1:]:
                    case_cfg = cfg.copy()
                    OmegaConf.update(case_cfg, name, value(k, v), merge=True, force_add=k.startswith("+"))
                    _check_values(case_cfg)
    sweep_dir = Path(_resolved(config, "hydra.sweep.dir"))
    check_folder(sweep_dir, "hydra.sweep.dir")
    jobs, pinned, seen, hydra_cfgs = [], [], {}, {}
    task_keys = [k for k in values if not k.lstrip("+~").startswith(("hydra.", "hydra/"))]
    for num, combo in enumerate(itertools.product(*values.values())):
        case = dict(zip(values, combo))
        sub = _subdir(composed[tuple(case[k] for k in groups)], num, {k: value(k, case[k]) for k in swept},
                      [f"{k}={case[k]}" for k in task_keys], hydra_cfgs)
        folder = sweep_dir / sub
        if Path(sub).is_absolute() or ".." in Path(sub).parts or not sub.strip():
            raise PreflightError(f"hydra.sweep.subdir={sub!r} puts job {num} outside hydra.sweep.dir={sweep_dir}: "
                                 "a job's folder lies inside its sweep's")
        job = Job(num, [f"{k}={case[k]}" for k in task_keys], folder)
        if (other := seen.setdefault(folder, job)) is not job:
            def show(j: Job) -> str:
                return " ".join(o for o in j.overrides if o.split("=", 1)[0] in swept + groups) or "the same values"

            raise PreflightError(f"jobs {other.num} ({show(other)}) and {num} ({show(job)}) would share the folder "
                                 f"{folder}; put ${{hydra.job.num}} in hydra.sweep.subdir")
        if any(len(p.encode()) > 255 for p in Path(sub).parts):
            raise PreflightError(f"hydra.sweep.subdir: {sub[:40]}... is longer than the 255 bytes a folder name may have")
        jobs.append(job)
        pinned.append([*(f"{k}={case[k]}" for k in values), f"hydra.sweep.dir={quote(str(sweep_dir))}",
                       f"hydra.sweep.subdir={quote(sub)}"])
    return sweep_dir, jobs, pinned


_INTERPOLATION = re.compile(r"\$\{([A-Za-z0-9_.:/-]+)\}")


def _subdir(cfg, num: int, values: dict[str, Any], task: list[str], cache: dict) -> str:
    """Job `num`'s subfolder, resolved as Hydra's launcher resolves it: in the composition of its
    config groups, with its swept values set as Hydra sets them (OmegaConf.update), and its
    number, override_dirname and choices. `cache` keeps what each composition shares."""
    if id(cfg) not in cache:
        HydraConfig.instance().set_config(cfg)  # for ${hydra:...}
        od = cfg.hydra.job.config.override_dirname
        cache[id(cfg)] = (_INTERPOLATION.split(OmegaConf.to_container(cfg.hydra.sweep, resolve=False)["subdir"]),
                          HydraConfig.instance().cfg, dict(cfg.hydra.runtime.choices), od.item_sep, od.kv_sep,
                          set(od.exclude_keys))
    parts, hc, choices, item_sep, kv_sep, excluded = cache[id(cfg)]
    HydraConfig.instance().cfg = hc
    kept = sorted(o for o in task if o.split("=", 1)[0].lstrip("+~") not in excluded)
    known = {"job.num": num, "job.override_dirname": item_sep.join(o.replace("=", kv_sep) for o in kept)}
    with read_write(cfg), open_dict(cfg):
        for k, v in values.items():
            OmegaConf.update(cfg, k.lstrip("+~"), v, merge=True, force_add=k.startswith("+"))
    if any("${" in literal for literal in parts[::2]):  # more than plain ${key}s: OmegaConf parses it
        with read_write(cfg.hydra):
            cfg.hydra.job.num, cfg.hydra.job.override_dirname = num, known["job.override_dirname"]
        return _resolved(cfg, "hydra.sweep.subdir")
    out = list(parts)
    for i in range(1, len(parts), 2):  # a plain ${key} is the value at key
        key = parts[i].removeprefix("hydra:").removeprefix("hydra.") if parts[i].startswith("hydra") else None
        if key in known:
            out[i] = known[key]
        elif key is not None and key.startswith("runtime.choices."):
            out[i] = choices.get(key[len("runtime.choices."):])
        elif parts[i].startswith("hydra:"):
            out[i] = OmegaConf.select(hc.hydra, key)
        else:
            out[i] = OmegaConf.select(cfg, parts[i])
        if out[i] is None:
            raise PreflightError(f"hydra.sweep.subdir: ${{{parts[i]}}} has no value for job {num}")
    return "".join(map(str, out))


def _count_jobs(overrides) -> None:
    """PreflightError for a sweep of no values, of more than MAX_JOBS jobs (counted without listing
    a range), or of an interval."""
    n_jobs = 1
    for o in overrides:
        if o.is_sweep_override() and not o.is_discrete_sweep():
            raise PreflightError(f"{o.input_line}: an interval is not a sweep (list the values, or use range())")
        n = _sweep_length(o) if o.is_sweep_override() else 1
        if n == 0:
            raise PreflightError(f"{o.input_line} sweeps no values")
        if (n_jobs := n_jobs * n) > MAX_JOBS:
            raise PreflightError(f"the sweep has {n_jobs:,} jobs or more; at most {MAX_JOBS:,} at once (split it)")


def _sweep_length(o) -> int:
    """The number of values of a sweep override, without listing a long range."""
    v = o.value()
    if isinstance(v, RangeSweep):
        if v.step == 0:
            raise PreflightError(f"{o.input_line}: a range with step 0")
        return max(0, math.ceil((v.stop - v.start) / v.step))
    return len(list(o.sweep_string_iterator()))


def _check_launcher(cfg) -> None:
    target = str(OmegaConf.select(cfg, "hydra.launcher._target_") or "")
    n = OmegaConf.select(cfg, "hydra.launcher.n_jobs")
    if "joblib" in target.lower() and (not isinstance(n, int) or isinstance(n, bool) or n == 0):
        raise PreflightError(f"hydra.launcher.n_jobs={n!r} is not allowed: an integer >= 1, or -1 for every core")
    if target.endswith(".SlurmLauncher") and shutil.which("srun") is None:
        raise PreflightError("hydra/launcher=slurm needs a Slurm cluster, and this machine has no srun on PATH; "
                             "hydra/launcher=local runs the same jobs here")


def _compose(compose, overrides: list[str]):
    """`compose(overrides)`, Hydra's composition, with its errors in one line."""
    try:
        return compose(overrides)
    except (HydraException, OmegaConfBaseException) as e:
        def without(key: str):
            try:
                return compose([o for o in overrides if o.split("=", 1)[0].lstrip("+~") != key])
            except Exception:  # noqa: BLE001 - only for a better message
                return None

        raise PreflightError(describe(e, without, overrides)) from None
    except Exception as e:  # noqa: BLE001 - Hydra raises plain ValueErrors for some overrides
        raise PreflightError(f"{' '.join(overrides)}: {_first_line(e)}") from None


def _compile_once() -> None:
    """Before a sweep's jobs start: load the compiled search from Numba's cache, or compile it
    here once, so that the jobs (in parallel, or on a cluster sharing this file system) load it."""
    from stmcts.planners.tree import compiled_search

    compiled_search()  # None, after one warning, if it cannot be had: the jobs then use the Python search


def quote(text: str) -> str:
    """A value as one Hydra override value."""
    if re.fullmatch(r"[A-Za-z0-9_./:+@%-]+", text):
        return text
    return "'" + text.replace("\\", "\\\\").replace("'", "\\'") + "'"


def _first_line(e: BaseException) -> str:
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    return lines[0] if lines else type(e).__name__


def describe(e: BaseException, base_config=None, overrides: list[str] = ()) -> str:
    """One line for a composition error: the key, the value, what is allowed. `base_config(key)`
    gives the config without the offending override, if known."""
    text = str(e)
    if isinstance(e, MissingConfigException) and getattr(e, "options", None):
        if m := re.search(r"Could not find '(.+)/([^/']+)'", text):
            return f"{m.group(1)}={m.group(2)} is not an option; allowed: {', '.join(e.options)}"
        if m := re.search(r"Cannot find primary config '([^']+)'", text):
            return f"--config-name={m.group(1)} is not a config; allowed: {', '.join(e.options)}"
    if m := re.search(r"Cannot find primary config '([^']+)'", text):
        return f"--config-name={m.group(1)}: no such config (the shipped one is 'config'; --config-dir adds yours)"
    if m := re.search(r"Ambiguous value for argument '([^']+)'", text):
        return f"{m.group(1)} is a sweep: add -m (--multirun) to run one job per value"
    if m := re.search(r"Could not override '([^']+)'", text):
        key = m.group(1)
        base = base_config(key) if base_config else None
        target = OmegaConf.select(base, f"{key.rpartition('.')[0]}._target_", default=None) if base is not None else None
        given = next((o.split("=", 1)[1] for o in overrides if o.split("=", 1)[0].lstrip("+~") == key), "...")
        return unknown_key_message(key, target, given)
    if (m := re.search(r"Error merging override (\S+)", text)) and e.__cause__ is not None:
        return f"{m.group(1)}: {_first_line(e.__cause__)}"
    return _first_line(e)
