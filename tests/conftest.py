import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STMCTS = [sys.executable, "-m", "stmcts.cli"]
TINY = ["mission.steps=2", "mission.actions_per_step=2", "planner.iterations=5"]


def run_cli(args, cwd, timeout=300, env=None):
    """Run `stmcts ARGS` in a subprocess; returns the CompletedProcess."""
    e = dict(os.environ)
    e.pop("HYDRA_FULL_ERROR", None)
    e.update(env or {})
    return subprocess.run([*STMCTS, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=e)


@pytest.fixture
def cli(tmp_path):
    return lambda args, **kw: run_cli(args, tmp_path, **kw)
