"""Per-run scores, bootstrap confidence intervals, paired tests and the summary table."""

from __future__ import annotations

import numpy as np

from stmcts.report.load import Run, baselines, group_labels
from stmcts.report.style import label, planners

SCORES = ("mean_rmse", "final_rmse", "mean_distance", "auc_rmse")
#: Described (mean and CI across seeds), not tested: from the metrics' ``lost`` column, for runs
#: that have it (stmcts.world.fields.in_range). lost_fraction: the share of steps lost from the
#: first contact on; lost_for_good: contact made, and lost at each of the last LOST_FOR_GOOD
#: steps; never_found: never in range; reacquired: after robot.relocate_at, back in range within
#: REACQUIRE_WITHIN steps; reacquire_steps: how many it took (NaN: never).
TRACK_SCORES = ("lost_fraction", "lost_for_good", "never_found", "first_contact", "reacquired", "reacquire_steps")
LOST_FOR_GOOD = 10  # steps
REACQUIRE_WITHIN = 12  # steps: closing 60 m on a hotspot that moves 5 m a step takes at least 8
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


def track_scores(lost: np.ndarray, relocated: np.ndarray | None = None) -> dict[str, float]:
    """The lost-track scores (TRACK_SCORES) of one mission from its per-step ``lost`` (T,) and
    ``relocated`` (T,) flags."""
    lost = np.asarray(lost, dtype=bool)
    contact = np.flatnonzero(~lost)
    first = int(contact[0]) if contact.size else -1
    out = dict(
        lost_fraction=float(lost[first:].mean()) if first >= 0 else np.nan,
        lost_for_good=float(first >= 0 and lost.size > LOST_FOR_GOOD and bool(lost[-LOST_FOR_GOOD:].all())),
        never_found=float(first < 0),
        first_contact=float(first) if first >= 0 else np.nan,
        reacquired=np.nan, reacquire_steps=np.nan,
    )
    if relocated is not None and np.any(relocated):
        r0 = int(np.flatnonzero(relocated)[0])
        back = np.flatnonzero(~lost[r0:])
        out["reacquire_steps"] = float(back[0]) if back.size else np.nan
        out["reacquired"] = float(back.size > 0 and back[0] <= REACQUIRE_WITHIN)
    return out


def per_run_scores(run: Run) -> dict[str, float]:
    m = run.metrics.sort_values("step")
    r = m["rmse"].to_numpy(dtype=float)
    scores = dict(
        mean_rmse=float(r.mean()),
        final_rmse=float(r[-1]),
        mean_distance=float(m["distance"].to_numpy(dtype=float).mean()),
        auc_rmse=float(np.trapezoid(r, m["step"].to_numpy())) if r.size > 1 else float(r[0]),
    )
    if "lost" in m:
        scores.update(track_scores(m["lost"].to_numpy(), m["relocated"].to_numpy() if "relocated" in m else None))
    else:  # a run written before the lost-track measure
        scores.update({k: np.nan for k in TRACK_SCORES})
    return scores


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
            for s in TRACK_SCORES:  # over the missions that have the score
                x = p[s].to_numpy(dtype=float)
                x = x[np.isfinite(x)]
                row[s] = float(x.mean()) if x.size else np.nan
                row[f"{s}_n"] = int(x.size)
            out.append(row)
    return pd.DataFrame(out)


def _fmt(x: float, ci: tuple[float, float]) -> str:
    if not np.isfinite(ci[0]):
        return f"{x:.3g}"
    half = (ci[1] - ci[0]) / 2
    return f"{x:.3g} ± {half:.2g}"


def _share(r, s: str) -> str:
    n = int(r.get(f"{s}_n", 0) or 0)
    return "—" if n == 0 else f"{round(r[s] * n)}/{n}"


def markdown(table) -> str:
    heads = ["group", "planner", "seeds", "mean RMSE", "final RMSE", "mean distance [m]", "AUC RMSE",
             "p (mean RMSE vs MPTS)", "p (distance vs MPTS)"]
    track = "lost_fraction_n" in table and bool((table["lost_fraction_n"] + table["never_found_n"]).sum())
    kidnapped = "reacquired_n" in table and bool(table["reacquired_n"].sum())
    if track:
        heads += ["lost fraction", "lost for good", "never found"]
    if kidnapped:
        heads += [f"re-acquired within {REACQUIRE_WITHIN} steps"]
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for _, r in table.iterrows():
        cells = [r["group"], label(r["planner"], bool(r.get("baseline", False))), str(r["n_seeds"])]
        for s in SCORES:
            cells.append(_fmt(r[s], (r[f"{s}_ci_lo"], r[f"{s}_ci_hi"])))
        for s in ("mean_rmse", "mean_distance"):
            p = r.get(f"{s}_p_vs_mpts", np.nan)
            cells.append("—" if r["planner"] == REFERENCE or not np.isfinite(p) else f"{p:.2g}")
        if track:
            cells.append("—" if not r["lost_fraction_n"] else f"{r['lost_fraction']:.2f}")
            cells += [_share(r, "lost_for_good"), _share(r, "never_found")]
        if kidnapped:
            cells.append(_share(r, "reacquired"))
        lines.append("| " + " | ".join(cells) + " |")
    note = ("Values are mean ± half-width of the 95% bootstrap CI across seeds; p: paired Wilcoxon signed-rank "
            "test against MPTS on shared seeds, Holm-corrected over the tests of a group (every planner × every score).")
    if track:
        note += (" Lost: no hotspot in sensing range at the end of a step (its density at the robot below 3 sensor-noise "
                 f"stds); lost fraction: of the steps from the first contact on; lost for good: lost over the last "
                 f"{LOST_FOR_GOOD} steps after a contact.")
    return "\n".join(lines) + "\n\n" + note + "\n"
