"""``stmcts run ...`` (a Hydra app) and ``stmcts plot ...``; a thin shell around plain functions.

Heavy imports (numpy, scipy, pandas, matplotlib, Hydra) are deferred so ``stmcts --help`` is
instant.
"""

from __future__ import annotations

import sys

USAGE = """\
usage: stmcts run [HYDRA OVERRIDES...]     run one mission (or a sweep with -m)
       stmcts plot PATH... [--out DIR]     figures and tables from run or sweep folders
       stmcts completion bash              tab completion: eval "$(stmcts completion bash)"

Spatiotemporal informative planning: UCT, Pareto MCTS and model-predictive tree search
(Chen & Liu) on a moving hotspot.

examples:
  stmcts run planner=mpts seed=3
  stmcts run -m planner=uct,pareto,mpts seed='range(0,20)'
  stmcts run --cfg job                     print the composed config
  stmcts run --help                        Hydra's help: config groups and overrides
"""


_SIGINTS: list[int] = []  # SIGINTs seen outside a mission (a mission has its own handlers)


def _on_sigint(signum, frame) -> None:
    _SIGINTS.append(signum)
    raise KeyboardInterrupt


def _error(msg: str, code: int = 2) -> "NoReturn":  # noqa: F821
    if _SIGINTS:  # Ctrl-C landed inside a library, which then failed for it: say what happened
        _quiet_exit("interrupted", 130)
    print(f"stmcts: error: {msg}", file=sys.stderr)
    raise SystemExit(code)


# ----------------------------------------------------------------------------------------------
# run
# ----------------------------------------------------------------------------------------------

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
    """Check the command line and plan every job (stmcts.preflight), then let Hydra run them; after
    a sweep, exit 1 with one line if a job did not complete."""
    from stmcts.preflight import PreflightError, claim, clear, failed_jobs, parse_command_line, plan

    try:
        cl = parse_command_line(argv)
        if cl.passthrough:
            if any(a in ("-sc", "--shell-completion") or a.startswith(("-sc=", "--shell-completion=")) for a in argv):
                _completion_query(argv)
            _hydra_main(argv)
            return
        p = plan(cl)
        if p.runs:
            claim(p)  # held until this process ends
            for job in p.jobs:
                if job.action == "clear":
                    clear(job.folder)
    except PreflightError as e:
        _error(str(e))
    if p.multirun and p.runs and any(job.action != "skip" for job in p.jobs):
        _compile_once()
    if p.multirun:
        _no_second_validation()
    pinned = {o.split("=", 1)[0] for o in p.pinned}  # the folders, resolved once: given twice, the manifest shows both
    _launch([*cl.flags, *(o for o in cl.given if o.split("=", 1)[0] not in pinned), *p.pinned], p)
    if p.multirun and p.runs:
        bad = failed_jobs(p)
        if bad:
            names = ", ".join(j.folder.name for j in bad[:5]) + (f" and {len(bad) - 5} more" if len(bad) > 5 else "")
            _error(f"{len(bad)} of {len(p.jobs)} jobs did not complete ({names}); each one's line above says why", code=1)


def _launch(argv: list[str], p) -> None:
    """Hydra's app on the planned jobs. What fails in Hydra itself rather than in a job (a job's
    folder that cannot be made mid-sweep, say) is one line and exit 1, as a job's failure is;
    HYDRA_FULL_ERROR=1, set by the user, shows Hydra's traceback instead."""
    import os

    from stmcts.preflight import failed_jobs

    if "HYDRA_FULL_ERROR" in os.environ:
        _hydra_main(argv)
        return
    os.environ["HYDRA_FULL_ERROR"] = "1"  # Hydra then lets its errors through, to be said here in one line
    try:
        _hydra_main(argv)
    except Exception as e:  # noqa: BLE001 - one line for the user
        if _SIGINTS:
            raise
        if isinstance(e, OSError):
            cause = f"cannot write {getattr(e, 'filename', None) or 'a run folder'}: {e.strerror or e}"
        else:
            cause = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
        if p.multirun and p.runs:
            bad = failed_jobs(p)
            cause += f"; the sweep stopped with {len(bad)} of {len(p.jobs)} jobs not completed (the same command resumes it)"
        _error(cause, code=1)
    finally:
        os.environ.pop("HYDRA_FULL_ERROR", None)


def _no_second_validation() -> None:
    """Hydra's basic sweeper composes every job's config once more before it launches any, to
    catch composition errors early: about 65 ms a job, over 3 minutes for 3,000. The preflight
    has already composed every combination of the sweep's config-group choices and checked every
    value, so that pass finds nothing new; skip it (a job that still fails is reported by name)."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper

    BasicSweeper.validate_batch_is_legal = lambda self, batch: None


def _compile_once() -> None:
    """Before a sweep's jobs start: load the compiled search from Numba's cache, or, after an
    install or an update of its source, compile it here once, so that the jobs (in parallel, or
    on a cluster sharing this file system) load it instead of each compiling it."""
    import logging

    logging.basicConfig(level=logging.INFO, format="[%(asctime)s][%(name)s][%(levelname)s] - %(message)s")
    from stmcts.planners.tree import compiled_search

    compiled_search()  # None, after one warning, if it cannot be had: the jobs then use the Python search


def _completion_query(argv: list[str]) -> None:
    """Hydra's completion reads the line in COMP_LINE with the program's name first: drop the
    'run' after it, which Hydra would take for an override."""
    import os
    import re

    if any("query" in a for a in argv):
        line = os.environ.get("COMP_LINE")
        if line is None:
            _error("shell completion: COMP_LINE is not set (the completion script sets it; see stmcts completion --help)")
        os.environ["COMP_LINE"] = re.sub(r"^(\s*\S+)\s+run(\s|$)", r"\1\2", line)


BASH_COMPLETION = r"""# stmcts completion for bash: eval "$(stmcts completion bash)" (e.g. in ~/.bashrc)
_stmcts() {
    local cur=${COMP_WORDS[COMP_CWORD]}
    if [ "$COMP_CWORD" -eq 1 ]; then
        COMPREPLY=($(compgen -W "run plot completion --help" -- "$cur"))
        return
    fi
    case "${COMP_WORDS[1]}" in
        run)
            local choices
            choices=$(COMP_POINT=$COMP_POINT COMP_LINE=$COMP_LINE "${COMP_WORDS[0]}" run -sc query=bash 2>/dev/null)
            COMPREPLY=($(compgen -o nospace -W "$choices" -- "$cur"))
            ;;
        plot)
            if [[ "$cur" == -* ]]; then
                COMPREPLY=($(compgen -W "--out --format --animate --help" -- "$cur"))
            elif [ "${COMP_WORDS[COMP_CWORD-1]}" == "--format" ]; then
                COMPREPLY=($(compgen -W "png pdf" -- "$cur"))
            else
                COMPREPLY=($(compgen -d -- "$cur"))
            fi
            ;;
        completion)
            COMPREPLY=($(compgen -W "bash" -- "$cur"))
            ;;
    esac
}
COMP_WORDBREAKS=${COMP_WORDBREAKS//=}
complete -o nospace -o default -F _stmcts stmcts
"""


def completion(argv: list[str]) -> None:
    if argv in (["bash"], []):
        print(BASH_COMPLETION, end="")
        return
    if argv and argv[0] in ("-h", "--help"):
        print('usage: stmcts completion bash    print the bash completion script; install it with\n'
              '       eval "$(stmcts completion bash)"   (add that line to ~/.bashrc)')
        return
    _error(f"completion: {' '.join(argv)!r}: only bash is supported (stmcts completion bash)")


# ----------------------------------------------------------------------------------------------


def _one_blas_thread() -> None:
    """The search works on matrices of a few dozen rows, where BLAS threads only add overhead
    and, with parallel jobs, oversubscribe the cores. Honour a value the user has set."""
    import os

    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


class _StdoutGone(BaseException):
    """Standard output cannot be written (a full disk, a closed pipe): not an Exception, so
    that Hydra's own handler lets it through to main()."""


class _GuardedStdout:
    """sys.stdout whose write errors end the command with one line instead of a traceback."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            raise
        except OSError as e:
            raise _StdoutGone(e) from None

    def flush(self):
        try:
            return self._stream.flush()
        except BrokenPipeError:
            raise
        except OSError as e:
            raise _StdoutGone(e) from None

    def __getattr__(self, name):
        return getattr(self._stream, name)


def main(argv: list[str] | None = None) -> None:
    import os

    import signal

    if not isinstance(sys.stdout, _GuardedStdout) and sys.stdout is not None:
        sys.stdout = _GuardedStdout(sys.stdout)
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not when the shell ignores it
        signal.signal(signal.SIGINT, _on_sigint)
    try:
        _main(argv)
        sys.stdout.flush()
    except _StdoutGone as e:
        _quiet_exit(f"cannot write to standard output: {e.args[0].strerror or e.args[0]}", 1)
    except BrokenPipeError:  # `stmcts run --help | head`: stop quietly, as other tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise SystemExit(141)
    except KeyboardInterrupt:  # Ctrl-C outside a mission (a mission handles its own): no traceback
        _quiet_exit("interrupted", 130)
    except OSError as e:  # e.g. stdout is a full disk: `stmcts --help > /dev/full`
        if _SIGINTS:
            _quiet_exit("interrupted", 130)
        _quiet_exit(f"{e.strerror or e} ({getattr(e, 'filename', None) or 'standard output'})", 1)
    except Exception:
        if _SIGINTS:  # a library turned the interrupt into an error of its own
            _quiet_exit("interrupted", 130)
        raise


def _quiet_exit(msg: str, code: int) -> "NoReturn":  # noqa: F821
    import os

    try:
        sys.stdout.flush()
    except OSError:
        pass
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # nothing more to flush at exit
    except OSError:
        pass
    try:
        print(f"stmcts: error: {msg}", file=sys.stderr)
    except OSError:
        pass
    raise SystemExit(code)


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
    elif cmd == "completion":
        completion(rest)
    else:
        _error(f"unknown command {cmd!r}; allowed: run, plot, completion (see stmcts --help)")


if __name__ == "__main__":
    main()
