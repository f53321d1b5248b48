#!/usr/bin/env python
"""The error of scenario=agulhas's real forecast, set beside the synthetic error models.

    .venv/bin/python scripts/real_forecast_error.py [--every 2] [--out outputs/real_forecast_error]

For missions starting at 00:00 every `--every` days from the first date the persistence
forecast allows to the last whose 60 steps the files hold, the error e_t(x) = v̂(t, x) − v(t, x)
[field m per step] of the scenario's forecast, on a 5 m lattice of the field's water cells and at
the spill's centre (carried by the truth from its disc's centre, stopping at the coast). Printed
and written as Markdown:

* RMS about zero (what ``forecast.noise_std`` means), std and mean per component, over the
  lattice and at the spill;
* spatial: C(r) = E[e(x)·e(x')] / E[|e|²] for distinct points r apart (not centred: the
  synthetic models are zero-mean, and a shared bias is part of the error; and centred, each
  step's box mean removed), and the SE length L that fits it best, C(r) = exp(−r² / 2L²)
  (``bias`` is L → ∞, ``cell`` is C = 0 beyond a cell);
* temporal: the same correlation between steps t and t + k at a point, and the AR(1) ρ that fits
  it best over 0..24 steps (ρ^k).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from stmcts.config import build_current, build_forecast_base, compose
from stmcts.world.grid import Grid
from stmcts.world.land import held_ashore, land_of


def mission_errors(start: str, steps: int, spacing: float):
    """(errors (steps, M, 2) on the water lattice, lattice points (M, 2), errors (steps, 2) at the
    spill) for the mission starting at `start`."""
    cfg = compose(["scenario=agulhas", f"env.current.start={start}"])
    truth = build_current(cfg)
    forecast = build_forecast_base(cfg, truth)
    lo, hi = cfg.env.bounds
    grid = Grid(lo, hi, cfg.env.grid_spacing)
    land = land_of(truth, grid)
    lattice = Grid(lo, hi, spacing).points()
    if land is not None:
        lattice = lattice[~land.hits(lattice)]
    spill = np.array([cfg.env.field["hotspots"][0]["mean"]], dtype=float)
    on_lattice, at_spill = [], []
    for t in range(steps):
        on_lattice.append(forecast(t, lattice) - truth(t, lattice))
        at_spill.append((forecast(t, spill) - truth(t, spill))[0])
        moved = spill + truth(t, spill)
        spill = moved if land is None else held_ashore(spill, moved, land)
    return np.array(on_lattice), lattice, np.array(at_spill)


def spatial(errors: list[np.ndarray], points: list[np.ndarray], edges: np.ndarray, centred: bool = False) -> np.ndarray:
    """C(r) = Σ e(x)·e(x') / Σ (|e(x)|² + |e(x')|²)/2 over the pairs of distinct points whose
    distance falls in each bin of `edges`, pooled over missions and steps; `centred`: with each
    step's mean over the box taken out first (the part a uniform bias does not explain)."""
    num, den = np.zeros(edges.size - 1), np.zeros(edges.size - 1)
    for E, P in zip(errors, points):
        d = np.hypot(P[:, None, 0] - P[None, :, 0], P[:, None, 1] - P[None, :, 1])
        b = np.digitize(d, edges) - 1
        ok = (b >= 0) & (b < edges.size - 1) & ~np.eye(P.shape[0], dtype=bool)
        for e in E:  # each step: e (M, 2)
            if centred:
                e = e - e.mean(axis=0)
            sq = np.sum(e * e, axis=1)
            num += np.bincount(b[ok], weights=(e @ e.T)[ok], minlength=edges.size - 1)
            den += np.bincount(b[ok], weights=(0.5 * (sq[:, None] + sq[None, :]))[ok], minlength=edges.size - 1)
    return num / np.maximum(den, 1e-300)


def temporal(errors: list[np.ndarray], lags: int) -> np.ndarray:
    """The correlation E[e_t · e_{t+k}] / E[|e|²] at a point, k = 0..lags, pooled."""
    out = np.zeros(lags + 1)
    for E in errors:  # (steps, M, 2)
        power = np.mean(np.sum(E * E, axis=-1))
        for k in range(lags + 1):
            out[k] += np.mean(np.sum(E[: E.shape[0] - k] * E[k:], axis=-1)) / power
    return out / len(errors)


def rms(e: np.ndarray) -> str:
    """The root mean square about zero of each component of e (n, 2), and of both."""
    r = np.sqrt(np.mean(e * e, axis=0))
    return f"{r[0]:.3f}, {r[1]:.3f} (both {np.sqrt(np.mean(e * e)):.3f})"


def fit_length(r: np.ndarray, c: np.ndarray) -> float:
    """The SE length L [m] minimising Σ (C(r) − exp(−r²/2L²))² over a log-spaced search."""
    ls = np.geomspace(1.0, 1e5, 2001)
    loss = [np.sum((c - np.exp(-0.5 * (r / L) ** 2)) ** 2) for L in ls]
    return float(ls[int(np.argmin(loss))])


def fit_rho(c: np.ndarray) -> float:
    k = np.arange(c.size)
    rhos = np.linspace(0.0, 0.9999, 10000)
    loss = [np.sum((c - rho**k) ** 2) for rho in rhos]
    return float(rhos[int(np.argmin(loss))])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--every", type=int, default=2, help="days between mission starts")
    p.add_argument("--first", default="2002-01-02", help="the first start date")
    p.add_argument("--last", default="2002-03-30", help="no start on or after this date")
    p.add_argument("--spacing", type=float, default=5.0, help="[m] the lattice")
    p.add_argument("--out", type=Path, default=Path("outputs/real_forecast_error"))
    a = p.parse_args()
    days = np.arange(np.datetime64(a.first), np.datetime64(a.last), np.timedelta64(a.every, "D"))
    E, P, S = [], [], []
    for day in days:
        e, pts, s = mission_errors(f"{day}T00:00", 60, a.spacing)
        E.append(e), P.append(pts), S.append(s)
    every = np.concatenate([e.reshape(-1, 2) for e in E])
    spill = np.concatenate(S)
    edges = np.arange(0.0, 160.0, 10.0)
    mid = 0.5 * (edges[1:] + edges[:-1])
    c_r = spatial(E, P, edges)
    c_centred = spatial(E, P, edges, centred=True)
    L = fit_length(mid, c_r)
    c_t = temporal(E, 48)
    c_spill = temporal([s[:, None, :] for s in S], 48)
    rho = fit_rho(c_t[:25])
    rho_spill = fit_rho(c_spill[:25])
    lines = [
        f"{len(days)} missions of 60 steps, starts {days[0]} to {days[-1]} every {a.every} days; error [field m/step]",
        "",
        "| where | RMS u, v about 0 (noise_std's meaning) | std u, v | mean u, v | ρ(1 step) | ρ(24 steps) "
        "| AR(1) ρ fit, 0–24 steps |",
        "|---|---|---|---|---|---|---|",
        f"| water lattice ({a.spacing:g} m) | {rms(every)} | {every[:, 0].std():.3f}, {every[:, 1].std():.3f} | "
        f"{every[:, 0].mean():.3f}, {every[:, 1].mean():.3f} | {c_t[1]:.3f} | {c_t[24]:.3f} | {rho:.3f} |",
        f"| the spill's centre | {rms(spill)} | {spill[:, 0].std():.3f}, {spill[:, 1].std():.3f} | "
        f"{spill[:, 0].mean():.3f}, {spill[:, 1].mean():.3f} | {c_spill[1]:.3f} | {c_spill[24]:.3f} | {rho_spill:.3f} |",
        "",
        f"Spatial correlation C(r) between distinct points r apart (`bias`: 1 at every r; SE fit over the box: L = {L:.0f} m,"
        " an extrapolation past the largest lag)",
        "",
        "| r [m] | " + " | ".join(f"{m:.0f}" for m in mid) + " |",
        "|---|" + "---|" * mid.size,
        "| C(r) | " + " | ".join(f"{c:.2f}" for c in c_r) + " |",
        "| C(r), each step's box mean removed | " + " | ".join(f"{c:.2f}" for c in c_centred) + " |",
        "",
        "Correlation in time at a point, lag k steps: " + ", ".join(f"{k}: {c_t[k]:.2f}" for k in (1, 6, 12, 23, 24, 25, 36, 48)),
    ]
    text = "\n".join(lines)
    print(text)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "real_forecast_error.md").write_text(text + "\n")


if __name__ == "__main__":
    main()
