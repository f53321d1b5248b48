"""``stmcts run ...`` (a Hydra app) and ``stmcts plot ...``; a thin shell around plain functions.

Heavy imports (numpy, scipy, pandas, matplotlib, Hydra) are deferred so ``stmcts --help`` is
instant.
"""

from __future__ import annotations

import sys

USAGE = """\
usage: stmcts run [HYDRA OVERRIDES...]     run one mission (or a sweep with -m)
       stmcts plot PATH... [--out DIR]     figures and tables from run or sweep folders

Spatiotemporal informative planning: UCT, Pareto MCTS and model-predictive tree search
(Chen & Liu) on a moving hotspot.

examples:
  stmcts run planner=mpts seed=3
  stmcts run -m planner=uct,pareto,mpts seed='range(0,20)'
  stmcts run --cfg job                     print the composed config
  stmcts run --help                        Hydra's help: config groups and overrides
"""


def _error(msg: str, code: int = 2) -> "NoReturn":  # noqa: F821
    print(f"stmcts: error: {msg}", file=sys.stderr)
    raise SystemExit(code)


# ----------------------------------------------------------------------------------------------
# run
# ----------------------------------------------------------------------------------------------

_HYDRA_FLAGS_WITH_VALUE = {"--cfg", "-c", "--package", "-p", "--config-name", "-cn", "--config-dir", "-cd",
                           "--info", "-i", "--experimental-rerun", "--config-path", "-cp", "-sc", "--shell-completion"}


def _overrides(args: list[str]) -> tuple[list[str], bool]:
    """Split Hydra's command line into (overrides, will_run_a_job). A --config-dir becomes a
    hydra.searchpath override, so that the pre-check composes with the user's configs too."""
    overrides, runs = [], True
    config_dirs = []
    skip = None
    for i, a in enumerate(args):
        if skip:
            if skip in ("--config-dir", "-cd"):
                config_dirs.append(a)
            skip = None
            continue
        if a in ("-m", "--multirun"):
            continue
        elif a in ("-h", "--help", "--hydra-help", "--version", "--resolve"):
            runs = runs and a == "--resolve"
        elif (flag := a.split("=")[0]) in _HYDRA_FLAGS_WITH_VALUE:
            if flag not in ("--config-dir", "-cd"):  # --cfg, --info, ...: print, don't run
                runs = False
            elif "=" in a:
                config_dirs.append(a.split("=", 1)[1])
            skip = flag if "=" not in a else None  # the value is the next argument
        elif not a.startswith("-"):
            overrides.append(a)
    if config_dirs:
        from pathlib import Path

        paths = ",".join(f"file://{Path(d).resolve()}" for d in config_dirs)
        overrides.append(f"hydra.searchpath=[{paths}]")
    return overrides, runs


def _config_groups() -> set[str]:
    """Names of the config groups shipped in conf/ (planner, experiment, ...)."""
    from importlib.resources import files

    return {p.name for p in files("stmcts.conf").iterdir() if p.is_dir() and not p.name.startswith("_")}


def _sweep_plan(overrides: list[str]) -> tuple[list[list[str]], list[tuple[str, list]]]:
    """How to check every swept value once, not the Cartesian product.

    Returns the override lists to compose (one per value of a swept config *group*, which can
    change the config's shape) and, for swept plain keys, (key, values) pairs that are checked by
    setting each value on the composed config, which is a hundred times cheaper than composing.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    groups = _config_groups()
    parsed = OverridesParser.create().parse_overrides(overrides)
    base, group_sweeps, value_sweeps = [], [], []
    for o in parsed:
        key = o.get_key_element()
        if not o.is_sweep_override():
            base.append(o.input_line)
            continue
        values = list(o.sweep_iterator())
        base.append(f"{key}={list(o.sweep_string_iterator())[0]}")
        name = key.lstrip("+~")
        if name in groups or "/" in name:
            group_sweeps.append((key, list(o.sweep_string_iterator())))
        else:
            value_sweeps.append((name, values[1:]))
    cases = [base]
    for key, values in group_sweeps:
        for v in values[1:]:
            cases.append([f"{key}={v}" if c.split("=")[0] == key else c for c in base])
    return cases, value_sweeps


def validate_overrides(overrides: list[str]) -> None:
    """Compose and check the config (every swept value once) before Hydra creates any
    folder; raise SystemExit(2) with a one-line message on the first problem."""
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    from stmcts.config import ConfigError, register_configs, to_config

    register_configs()
    try:
        # Sweep syntax may come without -m when a config sets hydra.mode=MULTIRUN
        # (+experiment=paper); Hydra itself rejects it otherwise.
        cases, value_sweeps = _sweep_plan(overrides)
    except HydraException as e:
        _error(_first_line(e))
    GlobalHydra.instance().clear()
    try:
        with initialize_config_module("stmcts.conf", version_base="1.3"):
            composed = []
            for case in cases:
                try:  # hydra/... overrides too: an unknown launcher is caught here
                    composed.append(compose("config", overrides=case))
                    to_config(composed[-1])
                except (HydraException, OmegaConfBaseException, ConfigError) as e:
                    _error(_describe(e, lambda key, case=case: _compose_without(compose, case, key)))
            # each value of a swept plain key, set on the first composed case
            cfg = composed[0]
            for key, values in value_sweeps:
                if key.startswith("hydra"):
                    continue
                old = OmegaConf.select(cfg, key)
                for v in values:
                    try:
                        OmegaConf.update(cfg, key, v, merge=True)
                        to_config(cfg)
                    except ConfigError as e:
                        _error(str(e))
                    except OmegaConfBaseException as e:
                        _error(f"{key}={v}: {_first_line(e)}")
                OmegaConf.update(cfg, key, old, merge=False)
    finally:
        GlobalHydra.instance().clear()


def _first_line(e: BaseException) -> str:
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    return lines[0] if lines else type(e).__name__


def _compose_without(compose, case: list[str], key: str):
    """The config composed without the override of `key` (to look up what `key` sits in)."""
    rest = [o for o in case if o.split("=", 1)[0].lstrip("+~") != key]
    try:
        return compose("config", overrides=rest)
    except Exception:  # noqa: BLE001 - only for a better message
        return None


def _describe(e: BaseException, base_config=None) -> str:
    """One line for a composition or validation error: the key, the value, what is allowed.
    `base_config(key)` gives the config without the offending override, if known."""
    import re

    from hydra.errors import MissingConfigException

    text = str(e)
    if isinstance(e, MissingConfigException) and getattr(e, "options", None):
        m = re.search(r"Could not find '(.+)/([^/']+)'", text)
        if m:
            return f"{m.group(1)}={m.group(2)} is not an option; allowed: {', '.join(e.options)}"
    m = re.search(r"Could not override '([^']+)'", text)
    if m:
        from stmcts.config import unknown_key_message

        return unknown_key_message(m.group(1), base_config(m.group(1)) if base_config else None)
    m = re.search(r"Error merging override (\S+)", text)
    if m and e.__cause__ is not None:
        return f"{m.group(1)}: {_first_line(e.__cause__)}"
    return _first_line(e)


def _hydra_main(argv: list[str]) -> None:
    import hydra

    from stmcts.config import register_configs

    register_configs()

    @hydra.main(version_base="1.3", config_path="pkg://stmcts.conf", config_name="config")
    def app(cfg) -> float:
        from stmcts.runner import run_job

        return run_job(cfg)

    sys.argv = ["stmcts run", *argv]
    app()


def run(argv: list[str]) -> None:
    overrides, runs = _overrides(argv)
    if runs:
        validate_overrides(overrides)
    _hydra_main(argv)


# ----------------------------------------------------------------------------------------------


def _one_blas_thread() -> None:
    """The search works on matrices of a few dozen rows, where BLAS threads only add overhead
    and, with parallel jobs, oversubscribe the cores. Honour a value the user has set."""
    import os

    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def main(argv: list[str] | None = None) -> None:
    try:
        _main(argv)
    except BrokenPipeError:  # `stmcts run --help | head`: stop quietly, as other tools do
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise SystemExit(141)


def _main(argv: list[str] | None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(USAGE, end="")
        return
    cmd, rest = argv[0], argv[1:]
    if cmd == "run":
        _one_blas_thread()
        run(rest)
    elif cmd == "plot":
        from stmcts.report.plot import main as plot_main

        plot_main(rest)
    else:
        _error(f"unknown command {cmd!r}; allowed: run, plot (see stmcts --help)")


if __name__ == "__main__":
    main()
