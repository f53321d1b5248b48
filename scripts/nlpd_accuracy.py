#!/usr/bin/env python
"""How far the coarse NLPD (``output.nlpd_variance=coarse``, the default) is from the exact one.

    stmcts run -m planner=mpts model=transport output.nlpd_variance=coarse,exact seed='range(0,20)' \\
        hydra.sweep.dir=outputs/nlpd
    .venv/bin/python scripts/nlpd_accuracy.py outputs/nlpd [MORE_FOLDERS...]

Runs are paired by their overrides other than ``output.nlpd_variance``. For each pair it checks
that nothing but the nlpd column (and the timing) differs, and it prints, over the pairs: the
largest and the mean per-step error [nats], the largest relative to the step's NLPD (to the
larger of |NLPD| and 1 nat), and the largest error of a mission's mean NLPD (docs/models.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

KEY = "output.nlpd_variance="


def _runs(folders: list[Path]) -> dict[tuple[str, ...], dict[str, pd.DataFrame]]:
    pairs: dict[tuple[str, ...], dict[str, pd.DataFrame]] = {}
    for folder in folders:
        for manifest in sorted(folder.rglob("manifest.json")):
            m = json.loads(manifest.read_text())
            if m.get("status") != "completed":
                continue
            overrides = [o for o in m.get("overrides", []) if not o.startswith("output.progress")]
            mode = next((o[len(KEY):] for o in overrides if o.startswith(KEY)), "coarse")
            rest = tuple(sorted(o for o in overrides if not o.startswith(KEY)))
            pairs.setdefault(rest, {})[mode] = pd.read_parquet(manifest.parent / "metrics.parquet")
    return {k: v for k, v in pairs.items() if {"coarse", "exact"} <= v.keys()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path)
    args = ap.parse_args(argv)
    pairs = _runs(args.folders)
    if not pairs:
        print("no pair of completed runs that differ only in output.nlpd_variance", file=sys.stderr)
        return 1
    worst, mean, relative, mission, other = [], [], [], [], 0
    for runs in pairs.values():
        a, b = runs["coarse"], runs["exact"]
        other += not a.drop(columns=["nlpd", "plan_seconds"]).equals(b.drop(columns=["nlpd", "plan_seconds"]))
        d = np.abs(a["nlpd"].to_numpy() - b["nlpd"].to_numpy())
        worst.append(d.max())
        mean.append(d.mean())
        relative.append(np.max(d / np.maximum(np.abs(b["nlpd"].to_numpy()), 1.0)))
        mission.append(abs(a["nlpd"].mean() - b["nlpd"].mean()))
    print(f"{len(pairs)} pairs; other columns differ in {other}")
    print(f"per-step error: largest {max(worst):.3g} nats, mean {np.mean(mean):.3g} nats; "
          f"largest relative to the step's NLPD {max(relative):.2%}")
    print(f"largest error of a mission's mean NLPD: {max(mission):.3g} nats")
    return 0 if other == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
