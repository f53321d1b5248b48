"""``stmcts plot PATH... [--out DIR] [--format png|pdf] [--animate RUN]``."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from stmcts.report.load import PlotError, load_runs


def _warn(msg: str) -> None:
    print(f"stmcts plot: warning: {msg}", file=sys.stderr)


def _atomic_text(path: Path, text: str) -> None:
    from stmcts.io import atomic_write

    atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def make_all(paths: list[Path], out: Path, fmt: str = "png") -> dict[str, Path]:
    """Every table and figure for the runs under `paths`, written into `out`. A figure that
    cannot be drawn from the data gets a warning naming it and the cause; the others are still
    written."""
    from stmcts.report import figures
    from stmcts.report.stats import markdown, summary_table

    runs, skipped = load_runs(paths)
    for s in skipped:
        _warn(f"skipped {s}")
    if not runs:
        raise PlotError("no readable completed runs under " + ", ".join(str(p) for p in paths))
    out.mkdir(parents=True, exist_ok=True)
    table = summary_table(runs)
    files = {"summary_csv": out / "summary.csv", "summary_md": out / "summary.md"}
    from stmcts.io import atomic_write

    atomic_write(files["summary_csv"], lambda tmp: table.to_csv(tmp, index=False))
    _atomic_text(files["summary_md"], markdown(table))

    def draw(name: str, make) -> None:
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                result = make()
            for w in caught:
                _warn(str(w.message))
            if result is not None:
                files[name] = result
        except Exception as e:  # noqa: BLE001 - one unplottable figure must not stop the others
            _warn(f"no {name} figure: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")

    draw("rmse", lambda: figures.series_figure(runs, "rmse", "RMSE of the estimate", out / f"rmse.{fmt}"))
    draw("distance", lambda: figures.series_figure(runs, "distance", "robot–hotspot distance [m]", out / f"distance.{fmt}"))
    if all("lost" in r.metrics for r in runs):  # runs written since the lost-track measure
        for r in runs:
            r.metrics["in_range"] = 1.0 - r.metrics["lost"].astype(float)
        draw("in_range", lambda: figures.series_figure(runs, "in_range", "share with the hotspot in range",
                                                       out / f"in_range.{fmt}"))
    if all("forecast_error" in r.metrics for r in runs):  # runs written since the column
        draw("forecast_error", lambda: figures.series_figure(runs, "forecast_error", "forecast velocity error [m/step]",
                                                             out / f"forecast_error.{fmt}"))
    draw("snapshots", lambda: figures.snapshot_figure(runs, out / f"snapshots.{fmt}"))
    for key in figures.sensitivity_axes(runs):
        safe = key.replace(".", "_").replace("/", "_")
        draw(f"sensitivity_{safe}", lambda key=key, safe=safe: figures.sensitivity_figure(runs, key, out / f"sensitivity_{safe}.{fmt}"))
    return files


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="stmcts plot", description="Figures and tables from run or sweep folders.")
    ap.add_argument("paths", nargs="+", type=Path, help="run folders and/or sweep folders")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default: <first path>/plots)")
    ap.add_argument("--format", choices=("png", "pdf"), default="png", help="figure format (default png)")
    ap.add_argument("--animate", type=Path, metavar="RUN", default=None, help="also write a GIF of this run folder")
    args = ap.parse_args(argv)
    out = args.out or (args.paths[0] / "plots")
    made: list[Path] = []  # the folders this call creates, deepest last: removed again if it fails
    try:
        for p in args.paths:
            if not p.exists():
                raise PlotError(f"{p}: no such file or folder")
        if out.exists() and not out.is_dir():
            raise PlotError(f"--out {out}: a file is there, not a folder")
        made = [d for d in (out, *out.parents) if not d.exists()][::-1]
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise PlotError(f"--out {out}: cannot make the folder ({e.strerror or e})") from None
        if args.animate is not None:
            print(f"wrote {_animate(args.animate, out)}")
        files = make_all(args.paths, out, args.format)
    except PlotError as e:
        _remove_if_empty(made)
        print(f"stmcts plot: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    except BaseException:
        _remove_if_empty(made)
        raise
    print(Path(files["summary_md"]).read_text(), end="")
    print(f"wrote {', '.join(str(Path(f).name) for f in files.values())} to {out}")


def _animate(run: Path, out: Path) -> Path:
    """The run's GIF in `out`, written under a temporary name and renamed, so that a failed
    animation leaves no file behind."""
    from stmcts.report.animate import animate

    if not (run / "manifest.json").is_file() or not (run / "samples.parquet").is_file():
        raise PlotError(f"{run}: not a run folder (no manifest.json or samples.parquet)")
    gif = out / f"{run.resolve().name}.gif"
    tmp = out / f".{gif.stem}.partial.gif"  # the writer takes the format from the suffix
    try:
        animate(run, tmp)
        tmp.replace(gif)
    except Exception as e:  # noqa: BLE001 - unreadable YAML/parquet of one run: say which
        raise PlotError(f"{run}: cannot animate ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})") from None
    finally:
        tmp.unlink(missing_ok=True)
    return gif


def _remove_if_empty(made: list[Path]) -> None:
    """Remove the folders a failed call created, deepest first, each only if it is empty (a
    folder the user already had is never in the list)."""
    for d in reversed(made):
        try:
            d.rmdir()
        except OSError:
            return
