"""What a run folder holds, and how it is written: parquet tables and a JSON manifest, each
written to a temporary file in the same folder and renamed into place, so a reader never sees
a half-written file, whenever the process dies.

Files: ``metrics.parquet`` (one row per time step), ``trajectory.parquet`` (one row per
action), ``samples.parquet`` (one row per sample), ``snapshots.parquet`` (truth and estimate on
the grid at the snapshot steps, long format) and ``manifest.json``.
"""

from __future__ import annotations

import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # the report reads files through this module and never imports the mission
    from stmcts.mission import MissionLog

TABLES = ("metrics", "trajectory", "samples", "snapshots")
MANIFEST = "manifest.json"


class Status:
    running = "running"
    completed = "completed"
    interrupted = "interrupted"
    failed = "failed"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()


def atomic_write(path: Path, write) -> None:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, _FILE_MODE)  # mkstemp makes 0600; give the file the usual permissions
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_parquet(df, path: Path) -> None:
    atomic_write(path, lambda tmp: df.to_parquet(tmp, index=False))


def write_json(obj: Any, path: Path) -> None:
    def write(tmp: str) -> None:
        with open(tmp, "w") as f:
            json.dump(obj, f, indent=2, sort_keys=True, default=str)
            f.write("\n")

    atomic_write(path, write)


def tables(log: MissionLog, names: tuple[str, ...] = TABLES) -> dict[str, Any]:
    """The log as DataFrames, one per table in `names`."""
    import pandas as pd

    out: dict[str, Any] = {}
    if "metrics" in names:
        out["metrics"] = pd.DataFrame(log.metrics)
    if "trajectory" in names:
        out["trajectory"] = pd.DataFrame(log.trajectory)
    if "samples" in names:
        out["samples"] = pd.DataFrame(log.samples, columns=["step", "action", "x", "y", "value"])
    if "snapshots" in names:
        out["snapshots"] = _snapshots(log)
    return out


def _snapshots(log: MissionLog):
    """Truth and estimate on the grid at the snapshot steps, long format."""
    import pandas as pd

    if not log.snapshots:
        return pd.DataFrame(columns=["step", "x", "y", "truth", "estimate"])
    pts = log.grid.points()
    frames = [
        pd.DataFrame(
            dict(
                step=np.full(pts.shape[0], step, dtype=np.int32),
                x=pts[:, 0].astype(np.float32),
                y=pts[:, 1].astype(np.float32),
                truth=fields["truth"].ravel(),
                estimate=fields["estimate"].ravel(),
            )
        )
        for step, fields in sorted(log.snapshots.items())
    ]
    return pd.concat(frames, ignore_index=True)


def write_tables(log: MissionLog, folder: Path, names: tuple[str, ...] = TABLES) -> None:
    for name, df in tables(log, names).items():
        write_parquet(df, Path(folder) / f"{name}.parquet")


def git_commit() -> str | None:
    """The commit of the source tree this package runs from, if it is a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=True
        )
        dirty = subprocess.run(
            ["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=5,
        ).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for pkg in ("stmcts", "numpy", "scipy", "numba", "pandas", "pyarrow", "hydra-core", "omegaconf", "matplotlib"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def new_manifest(seed: int, planner: str, overrides: list[str], baseline: bool = False) -> dict[str, Any]:
    return dict(
        status=Status.running,
        planner=planner,
        baseline=baseline,
        seed=seed,
        overrides=overrides,
        command=sys.argv,
        host=socket.gethostname(),
        pid=os.getpid(),
        started=datetime.now(timezone.utc).isoformat(timespec="seconds"),
        finished=None,
        wall_seconds=None,
        steps_completed=0,
        git_commit=git_commit(),
        versions=versions(),
    )
