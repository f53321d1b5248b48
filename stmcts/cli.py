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
    """Split Hydra's command line into (overrides, will_run_a_job)."""
    overrides, runs = [], True
    skip = False
    for a in args:
        if skip:
            skip = False
            continue
        if a in ("-m", "--multirun"):
            continue
        elif a in ("-h", "--help", "--hydra-help", "--version", "--resolve"):
            runs = runs and a == "--resolve"
        elif a.split("=")[0] in _HYDRA_FLAGS_WITH_VALUE:
            runs = False if a.split("=")[0] not in ("--config-dir", "-cd") else runs
            skip = "=" not in a
        elif not a.startswith("-"):
            overrides.append(a)
    return overrides, runs


def _sweep_cases(overrides: list[str]) -> list[list[str]]:
    """Override lists that together try every value of every swept key at least once
    (one case per value, not the Cartesian product)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(overrides)
    base, sweeps = [], []
    for o in parsed:
        if o.is_sweep_override():
            values = list(o.sweep_string_iterator())
            sweeps.append((o.get_key_element(), values))
            base.append(f"{o.get_key_element()}={values[0]}")
        else:
            base.append(o.input_line)
    cases = [base]
    for key, values in sweeps:
        for v in values[1:]:
            cases.append([f"{key}={v}" if c.split("=")[0] == key else c for c in base])
    return cases


def validate_overrides(overrides: list[str]) -> None:
    """Compose and check the config (every swept value once) before Hydra creates any
    folder; raise SystemExit(2) with a one-line message on the first problem."""
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from stmcts.config import ConfigError, register_configs, to_config

    register_configs()
    try:
        # Sweep syntax may come without -m when a config sets hydra.mode=MULTIRUN
        # (+experiment=paper); Hydra itself rejects it otherwise.
        cases = _sweep_cases(overrides)
    except HydraException as e:
        _error(_first_line(e))
    GlobalHydra.instance().clear()
    try:
        with initialize_config_module("stmcts.conf", version_base="1.3"):
            for case in cases:
                job = [o for o in case if not o.lstrip("+~").startswith("hydra")]
                try:
                    to_config(compose("config", overrides=job))
                except (HydraException, OmegaConfBaseException, ConfigError) as e:
                    _error(_describe(e))
    finally:
        GlobalHydra.instance().clear()


def _first_line(e: BaseException) -> str:
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    return lines[0] if lines else type(e).__name__


def _describe(e: BaseException) -> str:
    """One line for a composition or validation error: the key, the value, what is allowed."""
    import re

    from hydra.errors import MissingConfigException

    text = str(e)
    if isinstance(e, MissingConfigException) and getattr(e, "options", None):
        m = re.search(r"Could not find '([^/']+)/([^']+)'", text)
        if m:
            return f"{m.group(1)}={m.group(2)} is not an option; allowed: {', '.join(e.options)}"
    m = re.search(r"Could not override '([^']+)'", text)
    if m:
        from stmcts.config import unknown_key_message

        return unknown_key_message(m.group(1))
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
        from stmcts.plot import main as plot_main

        plot_main(rest)
    else:
        _error(f"unknown command {cmd!r}; allowed: run, plot (see stmcts --help)")


if __name__ == "__main__":
    main()
