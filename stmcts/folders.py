"""The run store: what a run or sweep folder holds, who may write it, and clearing an old run.

What a folder holds is decided in one place, :func:`decide`: by the pre-run checks
(stmcts.preflight) for every job before any starts, and again by each job under its lock
(stmcts.runner). Nothing there, run; this same job completed, skip (``output.resume``); this job
unfinished, or another run with ``output.overwrite=true``, clear the old run's files first;
another run, refuse.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from stmcts import locks
from stmcts.identity import HOW_NOT_WHAT

#: The files a run writes into its folder (besides .hydra/).
RUN_FILES = ("manifest.json", "metrics.parquet", "trajectory.parquet", "samples.parquet", "snapshots.parquet", "stmcts.log")


class PreflightError(Exception):
    """A refusal before anything is written (a value, a folder): one line for the user; exit code 2."""


@dataclass
class Job:
    num: int
    overrides: list[str]  # the task overrides, as Hydra records them
    folder: Path
    action: str = "run"  # run | skip (completed already) | clear (remove the old run's files, then run)


def check_folder(path: Path, key: str) -> None:
    """A folder a run can be written to: no file on the way, short enough names, writable."""
    text = str(path)
    if not text.strip():
        raise PreflightError(f"{key}='' is not allowed: name a folder for the run")
    for part in path.parts:
        if len(part.encode()) > 255:
            raise PreflightError(f"{key}: the name {part[:40]}... is {len(part.encode())} bytes, more than the 255 a folder name may have")
    if len(text.encode()) > 4000:
        raise PreflightError(f"{key}: the path is {len(text.encode())} bytes long; at most 4000")
    probe = path.absolute()
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    if not probe.is_dir():
        raise PreflightError(f"{key}={text}: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise PreflightError(f"{key}={text}: cannot write in {probe} (permission denied)")


def read_manifest(folder: Path) -> dict | None | str:
    """The folder's manifest: a dict, None if there is none, or 'unreadable'."""
    try:
        m = json.loads((folder / "manifest.json").read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return "unreadable"
    return m if isinstance(m, dict) else "unreadable"


def same_job(manifest: dict, overrides: list) -> bool:
    """Whether a manifest records this job: the same task overrides, in any order, HOW_NOT_WHAT aside."""
    def what(os_: list) -> list[str]:
        return sorted(str(o) for o in os_ if str(o).split("=", 1)[0].lstrip("+~") not in HOW_NOT_WHAT)

    theirs = manifest.get("overrides")
    return isinstance(theirs, list) and what(theirs) == what(overrides)


def decide(job: Job, resume: bool, overwrite: bool, key: str) -> None:
    """Set job.action from what its folder holds; PreflightError for another run's folder, or for
    one that another process is writing. A completed run of the same overrides is skipped only if
    the job finds its identity unchanged too (stmcts.runner)."""
    try:
        locks.busy(job.folder, key, above=False)
    except locks.Busy as e:
        raise PreflightError(str(e)) from None
    m = read_manifest(job.folder)
    if m is None:
        job.action = "clear" if any((job.folder / f).exists() for f in RUN_FILES) else "run"
    elif m != "unreadable" and same_job(m, job.overrides):
        job.action = "skip" if (resume and m.get("status") == "completed") else "clear"
    elif overwrite:
        job.action = "clear"
    else:
        what = "an unreadable manifest.json" if m == "unreadable" else (
            f"another run (planner {m.get('planner')!r}, seed {m.get('seed')!r}, overrides {m.get('overrides')!r})")
        raise PreflightError(f"{key}={job.folder} holds {what}; choose another folder, or output.overwrite=true replaces it")


def claim(folder: Path, key: str, jobs: list[Job], resume: bool, overwrite: bool) -> None:
    """Hold `folder` (a run's, or a sweep's) for the rest of this process's life (stmcts.locks),
    then decide every job that may hold something under the lock. On a refusal the lock is let
    go, and the folders made for it are removed again."""
    made = [q for q in [folder, *folder.parents] if not q.exists()]
    try:
        locks.busy(folder, key)  # the folders above, as well
        locks.hold(folder, key)
        top = len(folder.parts) + 1
        existing = {q.name for q in folder.iterdir()}
        for job in jobs:
            if job.folder == folder or job.folder.name in existing or len(job.folder.parts) > top:
                decide(job, resume, overwrite, key if job.folder == folder else "hydra.sweep.subdir")
    except (locks.Busy, PreflightError, OSError) as e:
        locks.release(folder)
        for q in made:  # the lock file stays in a folder that is kept: another may have it open
            try:
                (q / locks.LOCK).unlink(missing_ok=True)
                q.rmdir()
            except OSError:
                break
        if isinstance(e, OSError):
            raise PreflightError(f"{key}={folder}: cannot write there ({e.strerror or e})") from None
        raise PreflightError(str(e)) from None


def clear(folder: Path, log_open: bool = False) -> None:
    """Remove an old run's files from its folder. With `log_open` (a job clearing its own folder,
    its log already open for appending), the log is emptied rather than removed."""
    for f in RUN_FILES:
        try:
            if log_open and f == "stmcts.log" and (folder / f).is_file():
                os.truncate(folder / f, 0)
            else:
                (folder / f).unlink(missing_ok=True)
        except IsADirectoryError:
            raise PreflightError(f"{folder / f} is a folder where a run's file belongs") from None
    for tmp in folder.glob(".*.tmp"):
        tmp.unlink(missing_ok=True)


def failed_jobs(jobs: list[Job]) -> list[Job]:
    """After a sweep: the jobs whose folders do not hold a completed run of that job."""
    def done(job: Job) -> bool:
        m = read_manifest(job.folder)
        return isinstance(m, dict) and m.get("status") == "completed" and same_job(m, job.overrides)

    return [job for job in jobs if not done(job)]
