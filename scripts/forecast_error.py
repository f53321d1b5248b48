#!/usr/bin/env python
"""How far off is the predicted hotspot centre, per forecast error model?

    .venv/bin/python scripts/forecast_error.py [--seeds 20] [--out outputs/forecast_error]

For each error model and noise level: start from a perfect estimate (the true hotspot at m_t on
the grid), predict it τ = 1..4 steps ahead with the paper's median-shift predictor and the
*forecast* current, and compare the centroid of the predicted hotspot (the mass above the
field's median) with the true centre m_{t+τ}. Prints the RMS error [m] over seeds and start
times t = 0, 5, ..., 55, and writes it as CSV and Markdown. The row "none" (noise_std = 0) is
the predictor's own error.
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--out", type=Path, default=Path("outputs/forecast_error"))
    args = ap.parse_args()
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
