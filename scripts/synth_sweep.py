#!/usr/bin/env python
"""Make a big sweep folder out of a small real one, for timing `stmcts plot` (issue: 3,000 runs).

    .venv/bin/python scripts/synth_sweep.py SWEEP OUT --runs 3000

Each new run folder is a copy of one of SWEEP's completed runs (the real files, so the real
schema), with its manifest given a new seed, pid and start time (so that it is a distinct run)
and its metrics' rmse and distance scaled by a random factor near 1 (so that seeds differ).
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--runs", type=int, default=3000)
    args = ap.parse_args()
    sources = [m.parent for m in sorted(args.sweep.rglob("manifest.json"))
               if json.loads(m.read_text()).get("status") == "completed"]
    if not sources:
        raise SystemExit(f"no completed runs under {args.sweep}")
    rng = np.random.default_rng(0)
    seeds_in = 1 + max(json.loads((s / "manifest.json").read_text())["seed"] for s in sources)
    args.out.mkdir(parents=True, exist_ok=True)
    for i in range(args.runs):
        src = sources[i % len(sources)]
        dst = args.out / f"{i}_{src.name}"
        shutil.copytree(src, dst)
        man = json.loads((dst / "manifest.json").read_text())
        # the copy's seed: distinct for each planner, shared across planners (so tests pair them)
        man.update(seed=(i // len(sources)) * seeds_in + man["seed"], pid=100000 + i, started=f"synthetic-{i}")
        (dst / "manifest.json").write_text(json.dumps(man))
        m = pd.read_parquet(dst / "metrics.parquet")
        f = rng.lognormal(0, 0.1)
        m["rmse"] *= f
        m["distance"] *= f
        m.to_parquet(dst / "metrics.parquet", index=False)
    print(f"wrote {args.runs} runs to {args.out}")


if __name__ == "__main__":
    main()
