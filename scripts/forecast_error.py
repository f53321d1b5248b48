#!/usr/bin/env python
"""How far off is the predicted hotspot centre, per forecast error model? And how fast does a
corrected forecast learn its error, in runs?

    .venv/bin/python scripts/forecast_error.py [--seeds 20] [--out outputs/forecast_error]
    .venv/bin/python scripts/forecast_error.py --runs BASE OTHER [OTHER ...]

For each error model and noise level: start from a perfect estimate (the true hotspot at m_t on
the grid), predict it τ = 1..4 steps ahead with the paper's median-shift predictor and the
*forecast* current, and compare the centroid of the predicted hotspot (the mass above the
field's median) with the true centre m_{t+τ}. Prints the RMS error [m] over seeds and start
times t = 0, 5, ..., 55, and writes it as CSV and Markdown. The row "none" (noise_std = 0) is
the predictor's own error.

``--runs`` reads run or sweep folders (anything ``stmcts plot`` takes) instead: for each, the
mean ``forecast_error`` [m/step] of metrics.parquet over seeds in windows of ten steps (how fast
a correction learns), and its mean after step 10, RMSE, distance and NLPD, each OTHER against
BASE with a paired Wilcoxon signed-rank test over the seeds both hold.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from stmcts.predictor import predict
from stmcts.world.currents import RotatingUniformCurrent
from stmcts.world.fields import hotspot_density
from stmcts.world.forecast import ForecastCurrent
from stmcts.world.grid import Grid
from stmcts.world.streams import STREAM_FORECAST, spawn_streams

MODELS = [
    ("none", dict(error="cell"), [0.0]),
    ("cell", dict(error="cell"), None),
    ("field, L = 10 m", dict(error="field", lengthscale=10.0), None),
    ("field, L = 30 m", dict(error="field", lengthscale=30.0), None),
    ("field, L = 100 m", dict(error="field", lengthscale=100.0), None),
    ("bias", dict(error="bias"), None),
    ("field, L = 30 m, ρ = 0.9", dict(error="field", lengthscale=30.0, persistence=0.9), None),
    ("bias, ρ = 0.9", dict(error="bias", persistence=0.9), None),
]
STDS = (0.4472135954999579, 1.0)
TAUS = (1, 2, 3, 4)


def centroid(field: np.ndarray, grid: Grid) -> np.ndarray:
    """Centre of the mass above the field's median [m]."""
    w = np.maximum(field - np.median(field), 0.0).ravel()
    return w @ grid.points() / w.sum()


def centre_errors(kw: dict, std: float, seeds: range, grid: Grid) -> dict[int, float]:
    current = RotatingUniformCurrent()
    sq = {tau: [] for tau in TAUS}
    for seed in seeds:
        fc = ForecastCurrent(current, grid, spawn_streams(seed)[STREAM_FORECAST], std, **kw)
        mean = np.array([0.0, -50.0])
        centres = [mean]
        for t in range(60 + max(TAUS)):
            centres.append(centres[-1] + current(t, centres[-1][None, :])[0])
        for t0 in range(0, 60, 5):
            est = hotspot_density(grid.points(), centres[t0]).reshape(grid.shape)
            field = est
            for tau in TAUS:  # one predictor step at a time: f̂^{t0+τ} from f̂^{t0+τ-1}
                field = predict(field, fc.on_grid, t0 + tau - 1, 1, grid)
                sq[tau].append(float(np.sum((centroid(field, grid) - centres[t0 + tau]) ** 2)))
    return {tau: float(np.sqrt(np.mean(v))) for tau, v in sq.items()}


def per_seed(folder: Path) -> pd.DataFrame:
    """One row per seed of a folder's runs: the means the table reports, and forecast_error by
    window of ten steps."""
    from stmcts.report.load import load_runs

    runs, _ = load_runs([folder])
    rows = {}
    for r in runs:
        m = r.metrics.sort_values("step")
        late = m["step"] >= 10
        row = dict(rmse=m["rmse"].mean(), distance=m["distance"].mean(), nlpd=m["nlpd"].mean(),
                   forecast_error=m.loc[late, "forecast_error"].mean())
        for w in range(0, int(m["step"].max()) + 1, 10):
            row[f"fe{w}"] = m.loc[(m["step"] >= w) & (m["step"] < w + 10), "forecast_error"].mean()
        rows[int(m["seed"].iloc[0])] = row
    return pd.DataFrame(rows).T.sort_index()


def runs_table(folders: list[Path]) -> None:
    from scipy.stats import wilcoxon

    tables = [per_seed(f) for f in folders]
    windows = [c for c in tables[0].columns if c.startswith("fe")]
    print("forecast_error [m/step], mean over seeds, by steps: " + " ".join(f"{w[2:]:>6s}+" for w in windows))
    for f, t in zip(folders, tables):
        print(f"  {f.name:40s} " + " ".join(f"{t[w].mean():7.3f}" for w in windows))
    print("\n| runs | seeds | RMSE | distance [m] | forecast_error after step 10 [m/step] | NLPD mean | NLPD median |")
    print("|---|---|---|---|---|---|---|")
    base = tables[0]
    for f, t in zip(folders, tables):
        seeds = base.index.intersection(t.index)
        cells = []
        for k, fmt in (("rmse", "{:.3g}"), ("distance", "{:.1f}"), ("forecast_error", "{:.2f}"), ("nlpd", "{:.2f}")):
            a, b = base.loc[seeds, k], t.loc[seeds, k]
            cell = fmt.format(b.mean())
            if t is not base and np.any(a != b):
                cell += f" (p = {wilcoxon(b, a).pvalue:.2g})"
            cells.append(cell)
        print(f"| {f.name} | {len(seeds)} | " + " | ".join(cells) + f" | {t.loc[seeds, 'nlpd'].median():.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--out", type=Path, default=Path("outputs/forecast_error"))
    ap.add_argument("--runs", type=Path, nargs="+", metavar="FOLDER", help="BASE OTHER...: the runs' forecast_error instead")
    args = ap.parse_args()
    if args.runs:
        runs_table(args.runs)
        return
    grid = Grid()
    rows = []
    for name, kw, stds in MODELS:
        for std in stds or STDS:
            err = centre_errors(kw, std, range(args.seeds), grid)
            rows.append(dict(model=name, noise_std=std, **{f"tau{t}": err[t] for t in TAUS}))
            print(f"{name:28s} std {std:.3f}: " + "  ".join(f"τ={t} {err[t]:6.3f} m" for t in TAUS), flush=True)
    df = pd.DataFrame(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    df.to_csv(args.out / "centre_error.csv", index=False)
    lines = ["| error model | noise_std [m/step] | " + " | ".join(f"τ = {t}" for t in TAUS) + " |",
             "|---|---|" + "---|" * len(TAUS)]
    for r in rows:
        lines.append(f"| {r['model']} | {r['noise_std']:.3g} | " + " | ".join(f"{r[f'tau{t}']:.2f} m" for t in TAUS) + " |")
    (args.out / "centre_error.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
