"""Per-run scores, bootstrap confidence intervals, paired tests and the summary table."""

from __future__ import annotations

import numpy as np

from stmcts.report.load import Run, baselines, group_labels
from stmcts.report.style import label, planners

SCORES = ("mean_rmse", "final_rmse", "mean_distance", "auc_rmse")
REFERENCE = "mpts"  # the planner every other is tested against


def bootstrap_ci(x: np.ndarray, level: float = 0.95, n_boot: int = 4000, seed: int = 0):
    """Percentile bootstrap CI of the mean of x (n,), or of each column of x (n, T)."""
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    if n < 2:
        nan = np.full(x.shape[1:], np.nan) if x.ndim > 1 else np.nan
        return nan, nan
    x = x[np.lexsort(x.reshape(n, -1).T[::-1])]  # a set of samples: the CI must not depend on their order
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, (n_boot, n))
    chunk = max(1, 2**24 // x.size)  # resamples at a time: x[idx] of 1,000 seeds x 60 steps would be 2 GB at once
    means = np.concatenate([x[idx[i:i + chunk]].mean(axis=1) for i in range(0, n_boot, chunk)])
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
    r = m["rmse"].to_numpy(dtype=float)
    return dict(
        mean_rmse=float(r.mean()),
        final_rmse=float(r[-1]),
        mean_distance=float(m["distance"].to_numpy(dtype=float).mean()),
        auc_rmse=float(np.trapezoid(r, m["step"].to_numpy())) if r.size > 1 else float(r[0]),
    )


def _sort_key(group: tuple[tuple[str, str], ...]) -> tuple:
    """Groups in order of their values, numbers by size."""
    out = []
    for _, v in group:
        try:
            out.append((0, float(v), ""))
        except ValueError:
            out.append((1, 0.0, v))
    return tuple(out)


def score_frame(runs: list[Run]):
    """One row per run: group (tuple), label, planner, seed and the scores."""
    import pandas as pd

    labels = group_labels(runs)
    rows = [dict(group_key=r.group, group=labels[r.group], planner=r.planner, seed=r.seed, **per_run_scores(r)) for r in runs]
    return pd.DataFrame(rows)


def paired_p(a, b) -> float:
    """Two-sided Wilcoxon signed-rank p of the paired differences a − b (NaN if all are 0 or
    fewer than 2 pairs)."""
    from scipy.stats import wilcoxon

    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    if d.size < 2 or not np.any(d != 0):
        return float("nan")
    return float(wilcoxon(d).pvalue)


def summary_table(runs: list[Run]):
    """One row per (group, planner): n, and mean with 95% CI of each score; paired Wilcoxon
    signed-rank p-values against MPTS on the seeds both share, Holm-corrected within a group."""
    import pandas as pd

    df = score_frame(runs)
    marked = baselines(runs)
    out = []
    groups = sorted(df["group_key"].unique(), key=_sort_key)
    for key in groups:
        g = df[df["group_key"] == key]
        ref = g[g["planner"] == REFERENCE].set_index("seed")
        tests: dict[tuple[str, str], float] = {}
        for planner in planners(g["planner"]):
            if planner == REFERENCE or ref.empty:
                continue
            other = g[g["planner"] == planner].set_index("seed")
            common = ref.index.intersection(other.index)
            for s in SCORES:
                p = paired_p(other.loc[common, s], ref.loc[common, s])
                if np.isfinite(p):
                    tests[(planner, s)] = p
        adjusted = dict(zip(tests, holm(list(tests.values())))) if tests else {}
        for planner in planners(g["planner"]):
            p = g[g["planner"] == planner]
            row = dict(group=p["group"].iloc[0], planner=planner, baseline=planner in marked, n_seeds=int(p["seed"].nunique()))
            for s in SCORES:
                lo, hi = bootstrap_ci(p[s].to_numpy())
                row[s] = float(p[s].mean())
                row[f"{s}_ci_lo"], row[f"{s}_ci_hi"] = float(lo), float(hi)
                if planner != REFERENCE:
                    row[f"{s}_p_vs_mpts"] = adjusted.get((planner, s), np.nan)
            out.append(row)
    return pd.DataFrame(out)


def _fmt(x: float, ci: tuple[float, float]) -> str:
    if not np.isfinite(ci[0]):
        return f"{x:.3g}"
    half = (ci[1] - ci[0]) / 2
    return f"{x:.3g} ± {half:.2g}"


def markdown(table) -> str:
    heads = ["group", "planner", "seeds", "mean RMSE", "final RMSE", "mean distance [m]", "AUC RMSE",
             "p (mean RMSE vs MPTS)", "p (distance vs MPTS)"]
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for _, r in table.iterrows():
        cells = [r["group"], label(r["planner"], bool(r.get("baseline", False))), str(r["n_seeds"])]
        for s in SCORES:
            cells.append(_fmt(r[s], (r[f"{s}_ci_lo"], r[f"{s}_ci_hi"])))
        for s in ("mean_rmse", "mean_distance"):
            p = r.get(f"{s}_p_vs_mpts", np.nan)
            cells.append("—" if r["planner"] == REFERENCE or not np.isfinite(p) else f"{p:.2g}")
        lines.append("| " + " | ".join(cells) + " |")
    note = ("Values are mean ± half-width of the 95% bootstrap CI across seeds; p: paired Wilcoxon signed-rank "
            "test against MPTS on shared seeds, Holm-corrected over the tests of a group (every planner × every score).")
    return "\n".join(lines) + "\n\n" + note + "\n"
