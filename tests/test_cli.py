"""`stmcts run` through the real command line: stmcts.cli.main in the test's process, and the
installed console script in a process of its own."""

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from helpers import TINY


@pytest.mark.slow  # the console script: a real process
def test_the_console_script_runs_a_mission_end_to_end(tmp_path):
    """The `stmcts` that pip installs, beside this Python: its help, then a tiny run, each a
    process of its own, as a user types them."""
    exe = Path(sys.executable).with_name("stmcts")
    assert exe.exists(), f"{exe}: the console script is not installed (pip install -e .)"
    r = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.startswith("usage: stmcts run"), r.stderr
    r = subprocess.run([str(exe), "run", "planner=uct", "seed=2", *TINY, "hydra.run.dir=out"], capture_output=True, text=True,
                       timeout=300, cwd=tmp_path)
    assert r.returncode == 0 and "uct seed=2: mean RMSE" in r.stdout + r.stderr, r.stderr
    man = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert man["status"] == "completed" and man["steps_completed"] == 2


def test_help_is_fast_and_lists_commands(cli):
    r = cli(["--help"])
    assert r.returncode == 0 and "stmcts run" in r.stdout and "stmcts plot" in r.stdout


def test_run_writes_the_run_folder(cli, tmp_path):
    r = cli(["run", "planner=pareto", "seed=3", *TINY, "hydra.run.dir=out"])
    assert r.returncode == 0, r.stderr
    out = tmp_path / "out"
    for f in ("metrics.parquet", "trajectory.parquet", "samples.parquet", "manifest.json", ".hydra/config.yaml", "stmcts.log"):
        assert (out / f).exists(), f
    m = pd.read_parquet(out / "metrics.parquet")
    assert list(m["step"]) == [0, 1] and set(m["planner"]) == {"pareto"} and set(m["seed"]) == {3}
    man = json.loads((out / "manifest.json").read_text())
    assert man["status"] == "completed" and man["seed"] == 3 and man["steps_completed"] == 2
    assert "numpy" in man["versions"] and man["wall_seconds"] > 0
    assert "pareto seed=3: mean RMSE" in r.stdout + r.stderr
    assert not list(out.glob(".*.tmp"))


@pytest.mark.parametrize(
    "override, needle",
    [
        ("planner=mptss", "planner=mptss is not an option; allowed: greedy, lawnmower, mpts, oracle, pareto, uct"),
        ("seed=abc", "seed=abc"),
        ("planner.iterations=0", "planner.iterations=0"),
        ("planner.iterations=100000000", "planner.iterations=100000000 is not allowed: an integer in [1, 1000000]"),
        ("planner.iterations=-5", "planner.iterations=-5"),
        ("mission.steps=0", "mission.steps=0"),
        ("forecast.noise_std=-1", "forecast.noise_std=-1"),
        ("primitives.count=0", "primitives.count=0"),
        ("primitives.turning_radius=0", "primitives.turning_radius=0"),
        ("robot.start=[100,0]", "robot.start"),
        ("forecast.noise_std=inf", "forecast.noise_std=inf"),
        ("planner.iterationz=3", "unknown key 'planner.iterationz'; allowed: planner.iterations, planner.rollout_depth"),
        ("+planner.bar=1", "unknown key 'planner.bar'; allowed: planner.iterations"),
        ("planner=uct planner.lookahead=2", "unknown key 'planner.lookahead'; allowed: planner.iterations"),
        ("+foo=1", "unknown key 'foo'; allowed: seed, env"),
        ("model.window=0", "model.window=0"),
        ("gp.window=null", "unknown key 'gp.window': it is now model.window"),
        ("planner.predictor=bad", "planner.predictor='bad' is not allowed: one of auto, median_shift, advect, model"),
        ("model=spacetime planner.predictor=model", "planner.predictor='model' is not allowed: only with a model that predicts ahead"),
        ("model=transport gp.optimize=true", "gp.optimize=True is not allowed: only with model=window"),
        ("model=transport model.memory=0", "model.memory=0 is not allowed"),
        ("model=spacetime model.min_correlation=1", "model.min_correlation=1.0 is not allowed"),
        ("model=nope", "model=nope is not an option; allowed: spacetime, transport, window"),
        ("planner._target_=nope.Planner", "planner._target_: cannot import module 'nope'"),
        ("env/current=nope", "env/current=nope is not an option; allowed: double_gyre, file, rotating, vortex"),
        ("scenario=nope", "scenario=nope is not an option; allowed: agulhas, diffusing, double_gyre, "
         "netcdf_example, paper, two_hotspots, vortex"),
        ("env.current.speed=-1", "env.current.speed=-1.0 is not allowed"),
        ("env.field.diffusion=-1", "env.field.diffusion=-1.0 is not allowed"),
        ("hydra/launcher=nope", "hydra/launcher=nope is not an option; allowed: basic, joblib"),
    ],
)
def test_bad_input_one_line_exit_2_nothing_written(cli, tmp_path, override, needle):
    r = cli(["run", *override.split()])
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("stmcts: error:") and needle in lines[0], r.stderr
    assert not (tmp_path / "outputs").exists()


@pytest.mark.parametrize(
    "sweep, needle",
    [
        (["planner=uct,mpts", "planner.iterations=5,0"], "planner.iterations=0 is not allowed"),
        (["seed=range(0,50)", "forecast.noise_std=0.1,-1"], "forecast.noise_std=-1.0 is not allowed"),
        (["seed=0,1,abc"], "seed=abc is not allowed: an integer in [0, 2^63)"),
        (["planner=uct,mptss"], "planner=mptss is not an option"),
    ],
)
def test_bad_value_in_a_sweep_is_caught_before_any_job(cli, tmp_path, sweep, needle):
    r = cli(["run", "-m", *sweep])
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "outputs").exists() and not (tmp_path / "multirun").exists()


def test_multirun_gives_each_job_its_own_folder(cli, tmp_path):
    r = cli(["run", "-m", "planner=uct,mpts", "seed=0,1", *TINY, "hydra.sweep.dir=sweep"])
    assert r.returncode == 0, r.stderr
    jobs = sorted(p.name for p in (tmp_path / "sweep").iterdir() if p.is_dir())
    assert jobs == ["0_uct_seed0", "1_uct_seed1", "2_mpts_seed0", "3_mpts_seed1"]
    for j in jobs:
        man = json.loads((tmp_path / "sweep" / j / "manifest.json").read_text())
        assert man["status"] == "completed"


def _complete(tmp_path, line):
    """What bash completes for `line` (the cursor at its end), with stmcts's completion script."""
    import shlex

    from helpers import ROOT

    shim = tmp_path / "bin"
    shim.mkdir(exist_ok=True)
    exe = shim / "stmcts"
    exe.write_text(f"#!/bin/sh\nexec {shlex.quote(sys.executable)} -m stmcts.cli \"$@\"\n")
    exe.chmod(0o755)
    script = subprocess.run([sys.executable, "-m", "stmcts.cli", "completion", "bash"], capture_output=True, text=True,
                            check=True, cwd=ROOT).stdout
    words = line.split(" ")
    prog = "\n".join([
        script,
        f"COMP_LINE={shlex.quote(line)}; COMP_POINT={len(line)}",
        "COMP_WORDS=(" + " ".join(shlex.quote(w) for w in words) + f"); COMP_CWORD={len(words) - 1}",
        "_stmcts; printf '%s\\n' \"${COMPREPLY[@]}\"",
    ])
    env = dict(__import__("os").environ, PATH=f"{shim}:{__import__('os').environ['PATH']}")
    r = subprocess.run(["bash", "-c", prog], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.split()


@pytest.mark.slow  # bash and a process per completion
def test_tab_completion_in_a_real_bash(tmp_path):
    assert _complete(tmp_path, "stmcts pl") == ["plot"]
    assert {"planner=mpts", "planner=uct", "planner=lawnmower"} <= set(_complete(tmp_path, "stmcts run planner="))
    assert "planner.iterations=" in _complete(tmp_path, "stmcts run planner.ite")
    assert "scenario=double_gyre" in _complete(tmp_path, "stmcts run scenario=d")
    (tmp_path / "sweeps").mkdir()
    assert _complete(tmp_path, "stmcts plot sw") == ["sweeps"]
    assert "--format" in _complete(tmp_path, "stmcts plot --f")


def test_hydra_completion_query_without_the_script_is_one_line(cli):
    r = cli(["run", "-sc", "query=bash"])
    assert r.returncode == 2 and "COMP_LINE is not set" in r.stderr and "Traceback" not in r.stderr


def test_snapshot_steps_follow_the_missions_length(cli, tmp_path):
    r = cli(["run", "planner=uct", "mission.steps=6", "mission.actions_per_step=1", "planner.iterations=3", "hydra.run.dir=r"])
    assert r.returncode == 0, r.stderr
    assert sorted(pd.read_parquet(tmp_path / "r" / "snapshots.parquet")["step"].unique()) == [1, 3, 4, 5]


def test_the_shipped_sensitivity_preset_runs_resumes_and_exits_0(cli, tmp_path):
    """Its folder names hold typed values (a float key given 0 is 'std0.0'): the preflight must
    name the folders as Hydra does, or it reports completed jobs as failed and resumes nothing."""
    args = ["run", "+experiment=forecast_sensitivity", "planner=mpts", "forecast.error=bias", "forecast.noise_std=0,1",
            "seed=0", *TINY, "hydra.launcher.n_jobs=1", "hydra.sweep.dir=sw"]
    r = cli(args)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "sw").glob("[0-9]*")) == ["0_mpts_bias_std0.0_seed0", "1_mpts_bias_std1.0_seed0"]
    r = cli(args)
    assert r.returncode == 0 and (r.stdout + r.stderr).count("already holds this completed run; skipped") == 2, r.stderr
