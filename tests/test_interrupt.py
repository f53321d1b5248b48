"""Ctrl-C and SIGTERM keep every completed step."""

import json
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

from conftest import STMCTS


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupted_run_keeps_completed_steps(tmp_path, sig, code):
    out = tmp_path / "run"
    args = [*STMCTS, "run", "planner=uct", "mission.steps=500", "mission.actions_per_step=1",
            "planner.iterations=3", f"hydra.run.dir={out}"]
    p = subprocess.Popen(args, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline:
        try:  # the file may be replaced while pyarrow reads it: a reader-side race only
            if len(pd.read_parquet(out / "metrics.parquet")) >= 3:
                break
        except OSError:
            pass
        time.sleep(0.05)
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == code, err
    assert "Traceback" not in err
    man = json.loads((out / "manifest.json").read_text())
    assert man["status"] == "interrupted"
    m = pd.read_parquet(out / "metrics.parquet")
    t = pd.read_parquet(out / "trajectory.parquet")
    assert len(m) == man["steps_completed"] >= 3
    assert list(m["step"]) == list(range(len(m)))
    assert set(t["step"]) == set(m["step"])
    assert not list(out.glob(".*.tmp"))
