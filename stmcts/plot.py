"""``stmcts plot PATH... [--out DIR]``: figures and tables from run folders.

Reads only ``manifest.json`` and the parquet tables (never imports the planners, never
unpickles): any mix of run folders and sweep folders, grouped by planner and by every swept key
other than the seed. Incomplete, failed or unreadable runs are skipped with a warning.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

PLANNER_ORDER = ("uct", "pareto", "mpts")
LABELS = {"uct": "UCT", "pareto": "Pareto MCTS", "mpts": "MPTS"}
COLORS = {"uct": "#7f7f7f", "pareto": "#1f77b4", "mpts": "#d62728"}
# experiment= selects a sweep (launcher, swept keys), not a setting to compare by
IGNORED_KEYS = {"seed", "planner", "experiment", "hydra.run.dir", "hydra.sweep.dir", "output.progress"}


class PlotError(Exception):
    """Nothing to plot; the message says why."""


@dataclass
class Run:
    folder: Path
    planner: str
    seed: int
    group: tuple[tuple[str, str], ...]  # swept settings other than planner and seed
    metrics: object  # DataFrame


def _overrides(manifest: dict) -> tuple[tuple[str, str], ...]:
    out = []
    for o in manifest.get("overrides", []):
        if "=" not in o:
            continue
        k, v = o.split("=", 1)
        k = k.lstrip("+~")
        if k not in IGNORED_KEYS and not k.startswith("hydra"):
            out.append((k, v))
    return tuple(sorted(out))


def find_runs(paths: list[Path]) -> list[Path]:
    """Run folders (those holding a manifest.json) under any of the paths."""
    found = []
    for p in paths:
        p = Path(p)
        if not p.exists():
            raise PlotError(f"{p}: no such file or folder")
        if (p / "manifest.json").is_file():
            found.append(p)
        else:
            found.extend(sorted(m.parent for m in p.rglob("manifest.json")))
    return sorted(set(found))


def load_runs(paths: list[Path]) -> tuple[list[Run], list[str]]:
    """Read every completed run; return them and a list of 'folder: reason' for the skipped."""
    import pandas as pd

    runs, skipped = [], []
    for folder in find_runs(paths):
        try:
            manifest = json.loads((folder / "manifest.json").read_text())
        except (OSError, ValueError) as e:
            skipped.append(f"{folder}: unreadable manifest.json ({e.__class__.__name__})")
            continue
        status = manifest.get("status")
        if status != "completed":
            skipped.append(f"{folder}: status {status!r}, not completed")
            continue
        try:
            metrics = pd.read_parquet(folder / "metrics.parquet")
        except Exception as e:  # noqa: BLE001 - pyarrow raises many types for a corrupt file
            skipped.append(f"{folder}/metrics.parquet: unreadable ({e.__class__.__name__})")
            continue
        if metrics.empty or not {"rmse", "distance", "step"} <= set(metrics.columns):
            skipped.append(f"{folder}/metrics.parquet: missing rows or columns")
            continue
        runs.append(Run(folder, str(manifest["planner"]), int(manifest["seed"]), _overrides(manifest), metrics))
    # Group only by settings that differ between runs; shared ones are not a comparison.
    values: dict[str, set[str]] = {}
    for r in runs:
        for k, v in r.group:
            values.setdefault(k, set()).add(v)
    varying = [k for k, v in values.items() if len(v) > 1 or any(k not in dict(o.group) for o in runs)]
    for r in runs:
        have = dict(r.group)
        r.group = tuple(sorted((k, have.get(k, "default")) for k in varying))
    return runs, skipped


# --------------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------------


def bootstrap_ci(x: np.ndarray, level: float = 0.95, n_boot: int = 4000, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap CI of the mean of x (n,) — or of each column of x (n, T)."""
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    if n < 2:
        nan = np.full(x.shape[1:], np.nan) if x.ndim > 1 else np.nan
        return nan, nan
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, (n_boot, n))
    means = x[idx].mean(axis=1)
    a = (1 - level) / 2
    return np.quantile(means, a, axis=0), np.quantile(means, 1 - a, axis=0)


def holm(pvalues: list[float]) -> list[float]:
    """Holm–Bonferroni adjusted p-values (same order as given)."""
    p = np.asarray(pvalues, dtype=float)
    m = p.size
    order = np.argsort(p)
    adj = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, (m - rank) * p[i])
        adj[i] = min(1.0, running)
    return adj.tolist()


def per_run_scores(run: Run) -> dict[str, float]:
    m = run.metrics.sort_values("step")
    r = m["rmse"].to_numpy()
    return dict(
        mean_rmse=float(r.mean()),
        final_rmse=float(r[-1]),
        mean_distance=float(m["distance"].mean()),
        auc_rmse=float(np.trapezoid(r, m["step"].to_numpy())) if r.size > 1 else float(r[0]),
    )


SCORES = ("mean_rmse", "final_rmse", "mean_distance", "auc_rmse")


def summary_table(runs: list[Run]):
    """One row per (group, planner): n, and mean with 95% CI of each score; paired Wilcoxon
    signed-rank p-values against MPTS on the seeds both share, Holm-corrected within a group."""
    import pandas as pd
    from scipy.stats import wilcoxon

    rows = []
    for r in runs:
        rows.append(dict(group=_group_label(r.group), planner=r.planner, seed=r.seed, **per_run_scores(r)))
    df = pd.DataFrame(rows)
    out = []
    for group, g in df.groupby("group", sort=True):
        ref = g[g["planner"] == "mpts"].set_index("seed")
        tests: dict[tuple[str, str], float] = {}
        for planner in _planners(g["planner"]):
            if planner == "mpts" or ref.empty:
                continue
            other = g[g["planner"] == planner].set_index("seed")
            common = ref.index.intersection(other.index)
            for s in SCORES:
                d = other.loc[common, s].to_numpy() - ref.loc[common, s].to_numpy()
                if common.size >= 2 and np.any(d != 0):
                    tests[(planner, s)] = float(wilcoxon(d).pvalue)
        adjusted = dict(zip(tests, holm(list(tests.values())))) if tests else {}
        for planner in _planners(g["planner"]):
            p = g[g["planner"] == planner]
            row = dict(group=group, planner=planner, n_seeds=int(p["seed"].nunique()))
            for s in SCORES:
                lo, hi = bootstrap_ci(p[s].to_numpy())
                row[s] = float(p[s].mean())
                row[f"{s}_ci_lo"], row[f"{s}_ci_hi"] = float(lo), float(hi)
                if planner != "mpts":
                    row[f"{s}_p_vs_mpts"] = adjusted.get((planner, s), np.nan)
            out.append(row)
    return pd.DataFrame(out)


def _planners(values) -> list[str]:
    present = list(dict.fromkeys(values))
    return [p for p in PLANNER_ORDER if p in present] + sorted(p for p in present if p not in PLANNER_ORDER)


def _group_label(group: tuple[tuple[str, str], ...]) -> str:
    return ", ".join(f"{k}={v}" for k, v in group) if group else "default"


def _fmt(x: float, ci: tuple[float, float]) -> str:
    if not np.isfinite(ci[0]):
        return f"{x:.3g}"
    half = (ci[1] - ci[0]) / 2
    return f"{x:.3g} ± {half:.2g}"


def markdown(table) -> str:
    heads = ["group", "planner", "seeds", "mean RMSE", "final RMSE", "mean distance [m]", "AUC RMSE", "p (mean RMSE vs MPTS)", "p (distance vs MPTS)"]
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for _, r in table.iterrows():
        cells = [r["group"], LABELS.get(r["planner"], r["planner"]), str(r["n_seeds"])]
        for s in SCORES:
            cells.append(_fmt(r[s], (r[f"{s}_ci_lo"], r[f"{s}_ci_hi"])))
        for s in ("mean_rmse", "mean_distance"):
            p = r.get(f"{s}_p_vs_mpts", np.nan)
            cells.append("—" if r["planner"] == "mpts" or not np.isfinite(p) else f"{p:.2g}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n\nValues are mean ± half-width of the 95% bootstrap CI across seeds; p: paired Wilcoxon signed-rank test against MPTS on shared seeds, Holm-corrected.\n"


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------


def _style():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update(
        {
            "figure.dpi": 150, "savefig.dpi": 200, "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8,
            "legend.fontsize": 7, "xtick.labelsize": 7, "ytick.labelsize": 7, "axes.spines.top": False,
            "axes.spines.right": False, "lines.linewidth": 1.4,
        }
    )
    return plt


def series_figure(runs: list[Run], column: str, ylabel: str, path: Path, scale: float = 1.0) -> Path:
    """Mean over seeds per step, one line per planner, with a 95% bootstrap band."""
    plt = _style()
    groups = sorted({r.group for r in runs})
    counts = {(r.group, r.planner) for r in runs}
    n_of = {key: sum(1 for r in runs if (r.group, r.planner) == key) for key in counts}
    same_n = len(set(n_of.values())) == 1
    fig, axes = plt.subplots(1, len(groups), figsize=(3.4 * len(groups), 2.5), squeeze=False, sharey=True)
    for ax, group in zip(axes[0], groups):
        gruns = [r for r in runs if r.group == group]
        for planner in _planners(r.planner for r in gruns):
            series = [r.metrics.sort_values("step") for r in gruns if r.planner == planner]
            T = min(len(s) for s in series)
            Y = np.stack([s[column].to_numpy()[:T] for s in series]) * scale
            steps = series[0]["step"].to_numpy()[:T]
            lo, hi = bootstrap_ci(Y)
            color = COLORS.get(planner)
            name = LABELS.get(planner, planner)
            ax.plot(steps, Y.mean(axis=0), color=color, label=name if same_n else f"{name} (n={len(series)})")
            if len(series) > 1:
                ax.fill_between(steps, lo, hi, color=color, alpha=0.2, linewidth=0)
        ax.set_xlabel("time step")
        if len(groups) > 1:
            ax.set_title(_group_label(group), pad=14)
        ax.grid(alpha=0.3, linewidth=0.5)
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4))
    axes[0][0].set_ylabel(ylabel)
    # above the axes, so the legend never covers a line or a band
    handles, labels = axes[0][0].get_legend_handles_labels()
    title = f"mean of {next(iter(n_of.values()))} seeds each, 95% bootstrap band" if same_n else "mean, 95% bootstrap band"
    fig.legend(handles, labels, loc="upper center", ncol=len(labels), frameon=False, bbox_to_anchor=(0.5, 1.0),
               title=title, title_fontsize=6.5, handlelength=1.5, columnspacing=1.2)
    fig.tight_layout(rect=(0, 0, 1, 0.84))
    fig.savefig(path)
    plt.close(fig)
    return path


def snapshot_figure(runs: list[Run], path: Path, seed: int | None = None) -> Path | None:
    """Like the paper's Fig. 3: per planner a row of (truth, estimate) pairs at the snapshot steps,
    with the robot's pose and trajectory so far and the hotspot's true path."""
    import pandas as pd

    default = [r for r in runs if not r.group] or runs
    seeds = sorted({r.seed for r in default})
    if seed is None:
        common = [s for s in seeds if {r.planner for r in default if r.seed == s} >= {r.planner for r in default}]
        seed = (common or seeds)[0]
    chosen = {r.planner: r for r in default if r.seed == seed}
    rows = []
    for planner in _planners(chosen):
        run = chosen[planner]
        try:
            snaps = pd.read_parquet(run.folder / "snapshots.parquet")
            traj = pd.read_parquet(run.folder / "trajectory.parquet")
        except Exception as e:  # noqa: BLE001
            warnings.warn(f"{run.folder}: no snapshot figure ({e.__class__.__name__})", stacklevel=2)
            continue
        if not snaps.empty:
            rows.append((planner, run, snaps, traj))
    if not rows:
        return None
    plt = _style()
    steps = sorted(rows[0][2]["step"].unique())
    fig, axes = plt.subplots(len(rows), 2 * len(steps), figsize=(1.15 * 2 * len(steps), 1.25 * len(rows) + 0.4), squeeze=False)
    vmax = max(float(s[["truth", "estimate"]].to_numpy().max()) for _, _, s, _ in rows)
    for i, (planner, run, snaps, traj) in enumerate(rows):
        m = run.metrics.sort_values("step")
        for j, step in enumerate(steps):
            s = snaps[snaps["step"] == step]
            n = int(round(np.sqrt(len(s))))
            ext = (s["x"].min(), s["x"].max(), s["y"].min(), s["y"].max())
            past = traj[traj["step"] <= step]
            hs = m[m["step"] <= step]
            row = m[m["step"] == step]
            for c, col in enumerate(("truth", "estimate")):
                ax = axes[i][2 * j + c]
                ax.imshow(s[col].to_numpy().reshape(n, n), origin="lower", extent=ext, cmap="viridis", vmin=0, vmax=vmax)
                ax.plot(hs["hotspot_x"], hs["hotspot_y"], color="white", lw=0.6, ls=":")
                ax.plot(past["x"], past["y"], color="#4fc3f7", lw=0.7)
                if not row.empty:
                    x, y, h = row[["robot_x", "robot_y", "robot_heading"]].to_numpy()[0]
                    ax.annotate("", xy=(x + 9 * np.cos(h), y + 9 * np.sin(h)), xytext=(x, y),
                                arrowprops=dict(arrowstyle="-|>", color="#ff5252", lw=0.9, mutation_scale=6))
                ax.set_xticks([])
                ax.set_yticks([])
                if i == 0:
                    ax.set_title(f"t={step} {'truth' if c == 0 else 'estimate'}", fontsize=6)
            if j == 0:
                axes[i][0].set_ylabel(LABELS.get(planner, planner), fontsize=7)
    fig.suptitle(f"seed {seed}: truth and estimate; robot (arrow), its path (blue), hotspot path (dotted)", fontsize=7)
    fig.tight_layout(pad=0.3)
    fig.savefig(path)
    plt.close(fig)
    return path


def sensitivity_figure(table, path: Path) -> Path | None:
    """Mean RMSE vs a swept numeric key, per planner, when exactly one such key varies."""
    keys = {}
    for g in table["group"].unique():
        for part in g.split(", "):
            if "=" in part:
                k, v = part.split("=", 1)
                try:
                    keys.setdefault(k, set()).add(float(v))
                except ValueError:
                    pass
    keys = {k: v for k, v in keys.items() if len(v) > 1}
    if len(keys) != 1:
        return None
    (key, _), = keys.items()
    plt = _style()
    t = table.copy()
    t["x"] = [float(dict(p.split("=", 1) for p in g.split(", ") if "=" in p).get(key, "nan")) for g in t["group"]]
    fig, axes = plt.subplots(1, 2, figsize=(6.8, 2.4))
    for ax, s, label in ((axes[0], "mean_rmse", "mean RMSE"), (axes[1], "mean_distance", "mean distance [m]")):
        for planner in _planners(t["planner"]):
            p = t[t["planner"] == planner].sort_values("x")
            ax.errorbar(p["x"], p[s], yerr=[p[s] - p[f"{s}_ci_lo"], p[f"{s}_ci_hi"] - p[s]], color=COLORS.get(planner),
                        label=LABELS.get(planner, planner), marker="o", ms=3, capsize=2)
        ax.set_xlabel(key)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, linewidth=0.5)
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4))
    axes[1].legend(frameon=False)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _run_config(folder: Path) -> dict:
    import yaml

    return yaml.safe_load((folder / ".hydra" / "config.yaml").read_text())


def estimate_at_steps(folder: Path, cfg: dict, points: np.ndarray):
    """The GP estimate at the end of every step, rebuilt from samples.parquet and the logged
    hyperparameters (the model is a deterministic function of its window of samples)."""
    import pandas as pd

    from stmcts.gp import GaussianProcess

    metrics = pd.read_parquet(folder / "metrics.parquet").sort_values("step")
    samples = pd.read_parquet(folder / "samples.parquet")
    traj = pd.read_parquet(folder / "trajectory.parquet")
    window = cfg["gp"]["window"]
    actions = list(traj[["step", "action"]].itertuples(index=False, name=None))
    for _, row in metrics.iterrows():
        t = int(row["step"])
        done = [a for a in actions if a[0] <= t]
        keep = set(done[-window:] if window else done)
        sel = samples[[(a, b) in keep for a, b in zip(samples["step"], samples["action"])]]
        gp = GaussianProcess(row["lengthscale"], row["signal_var"], row["noise_var"], cfg["gp"]["normalize_y"],
                             center_y=cfg["gp"]["center_y"])
        gp.fit(sel[["x", "y"]].to_numpy(), sel["value"].to_numpy())
        yield t, gp.predict_mean(points)


def animate(folder: Path, path: Path, spacing: float = 2.0, fps: int = 6) -> Path:
    """A GIF of one mission: truth and estimate, the robot's path, the hotspot's true path and
    the peak of the field the planner's hotspot reward used (its forecast, for MPTS)."""
    import pandas as pd
    from matplotlib.animation import FuncAnimation, PillowWriter

    from stmcts.world.fields import Hotspot
    from stmcts.world.grid import Grid

    cfg = _run_config(folder)
    lo, hi = cfg["env"]["bounds"]
    grid = Grid(lo, hi, spacing)
    pts = grid.points()
    hotspot = Hotspot(cfg["env"]["hotspot"]["variance"])
    metrics = pd.read_parquet(folder / "metrics.parquet").sort_values("step").reset_index(drop=True)
    traj = pd.read_parquet(folder / "trajectory.parquet")
    estimates = dict(estimate_at_steps(folder, cfg, pts))
    plt = _style()
    fig, axes = plt.subplots(1, 2, figsize=(5.6, 3.0))
    truth0 = hotspot(pts, metrics.loc[0, ["hotspot_x", "hotspot_y"]].to_numpy(float)).reshape(grid.shape)
    vmax = float(truth0.max())
    ims, paths, robots, hs, peaks = [], [], [], [], []
    for ax, title in zip(axes, ("truth", "estimate")):
        ims.append(ax.imshow(truth0, origin="lower", extent=(lo, hi, lo, hi), cmap="viridis", vmin=0, vmax=vmax))
        hs.append(ax.plot([], [], color="white", lw=0.7, ls=":")[0])
        paths.append(ax.plot([], [], color="#4fc3f7", lw=0.8)[0])
        robots.append(ax.plot([], [], marker="o", color="#ff5252", ms=4)[0])
        peaks.append(ax.plot([], [], marker="x", color="#ffd54f", ms=6, mew=1.5, ls="")[0])
        ax.set_title(title)
        ax.set_xlabel("x [m]")
    axes[0].set_ylabel("y [m]")
    label = fig.suptitle("")
    planner = metrics.loc[0, "planner"]

    def frame(i):
        row = metrics.loc[i]
        t = int(row["step"])
        truth = hotspot(pts, row[["hotspot_x", "hotspot_y"]].to_numpy(float)).reshape(grid.shape)
        ims[0].set_data(truth)
        ims[1].set_data(estimates[t].reshape(grid.shape))
        past = traj[traj["step"] <= t]
        last = past.iloc[-1] if len(past) else None
        for k in range(2):
            hs[k].set_data(metrics.loc[:i, "hotspot_x"], metrics.loc[:i, "hotspot_y"])
            paths[k].set_data(past["x"], past["y"])
            robots[k].set_data([row["robot_x"]], [row["robot_y"]])
            if last is not None and np.isfinite(last.get("field_peak_x", np.nan)):
                peaks[k].set_data([last["field_peak_x"]], [last["field_peak_y"]])
        label.set_text(f"{LABELS.get(planner, planner)}, t={t}: RMSE {row['rmse']:.2e}, distance {row['distance']:.1f} m"
                       + ("  (x: reward field peak)" if planner != "uct" else ""))
        return [*ims, *hs, *paths, *robots, *peaks, label]

    fig.tight_layout()
    anim = FuncAnimation(fig, frame, frames=len(metrics), blit=False)
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path


# --------------------------------------------------------------------------------------------


def make_all(paths: list[Path], out: Path, fmt: str = "png") -> dict[str, Path]:
    runs, skipped = load_runs(paths)
    for s in skipped:
        print(f"stmcts plot: warning: skipped {s}", file=sys.stderr)
    if not runs:
        raise PlotError("no readable completed runs under " + ", ".join(str(p) for p in paths))
    out.mkdir(parents=True, exist_ok=True)
    from stmcts.io import _atomic

    table = summary_table(runs)
    files = {}
    files["summary_csv"] = out / "summary.csv"
    _atomic(files["summary_csv"], lambda tmp: table.to_csv(tmp, index=False))
    files["summary_md"] = out / "summary.md"
    md = markdown(table)
    _atomic(files["summary_md"], lambda tmp: Path(tmp).write_text(md))
    files["rmse"] = series_figure(runs, "rmse", "RMSE of the estimate", out / f"rmse.{fmt}")
    files["distance"] = series_figure(runs, "distance", "robot–hotspot distance [m]", out / f"distance.{fmt}")
    snap = snapshot_figure(runs, out / f"snapshots.{fmt}")
    if snap:
        files["snapshots"] = snap
    sens = sensitivity_figure(table, out / f"sensitivity.{fmt}")
    if sens:
        files["sensitivity"] = sens
    return files


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="stmcts plot", description="Figures and tables from run or sweep folders.")
    ap.add_argument("paths", nargs="+", type=Path, help="run folders and/or sweep folders")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default: <first path>/plots)")
    ap.add_argument("--format", choices=("png", "pdf"), default="png", help="figure format (default png)")
    ap.add_argument("--animate", type=Path, metavar="RUN", default=None, help="also write a GIF of this run folder")
    args = ap.parse_args(argv)
    out = args.out or (args.paths[0] / "plots")
    try:
        if args.animate is not None:
            run = args.animate
            if not (run / "manifest.json").is_file() or not (run / "samples.parquet").is_file():
                raise PlotError(f"{run}: not a run folder (no manifest.json or samples.parquet)")
            out.mkdir(parents=True, exist_ok=True)
            try:
                gif = animate(run, out / f"{run.name}.gif")
            except Exception as e:  # noqa: BLE001 - unreadable YAML/parquet of one run: say which
                raise PlotError(f"{run}: cannot animate ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})")
            print(f"wrote {gif}")
        files = make_all(args.paths, out, args.format)
    except PlotError as e:
        print(f"stmcts plot: error: {e}", file=sys.stderr)
        raise SystemExit(2)
    print(Path(files["summary_md"]).read_text(), end="")
    print(f"wrote {', '.join(str(Path(f).name) for f in files.values())} to {out}")
