#!/usr/bin/env python3
"""Sweep the guidance gain k_d (paper eq. 3) and the safety margin against path
accuracy, execution time and clearance, on local processes or a Ray cluster.

Each cell of the grid k_d x margin x subject is one `vfixtures.run_experiment` of one
simulated subject (hands-on and teleoperation, `--trials` trials each) with those
settings. Writes into `--out`:

* `sweep_trials.csv`: every trial, with the cell's k_d and margin;
* `sweep_cells.csv`: one row per cell (ok or the error, wall time, summaries);
* `sweep_summary.csv`: per k_d, margin and mode: tracker-context error, robot-context
  error and execution time (mean and sd over the subject means, as the paper's
  tables), the smallest true clearance over the trials, contacts, trial ends;
* `sweep_kd_margin.png`: three panels against k_d (tracker-context error, execution
  time, minimum clearance), one line per margin (solid hands-on, dashed teleoperation).

    python examples/sweep_ray.py --subjects 2 --trials 1                 # local processes
    python examples/sweep_ray.py --engine ray                            # a local Ray
    python examples/sweep_ray.py --engine ray --address ray://head:10001 # a cluster

On a cluster, every node needs `vfixtures` (the same version) and the scene files at
the same absolute path (pass `--scene` with a path that exists everywhere).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
import pandas as pd

import vfixtures

ROOT = Path(__file__).resolve().parents[1]
# Bundled scene names resolve in this project, from any working directory.
os.environ.setdefault("VF_ASSETS", str(ROOT / "assets"))
MODE_LABEL = {"hands_on": "hands-on", "teleop": "teleoperation", "freehand": "freehand"}
MODE_STYLE = {"hands_on": "-", "teleop": "--", "freehand": ":"}


def floats(text: str) -> List[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def summarise(trials: pd.DataFrame) -> pd.DataFrame:
    """Per k_d, margin and mode: mean and sd over subject means (the paper's
    statistic) of the errors and the time; extremes over all trials."""
    keys = ["k_d", "margin_m", "mode"]
    per_subject = trials.groupby([*keys, "subject"], as_index=False)[
        ["avg_error_tracker_mm", "avg_error_robot_mm", "execution_time_s"]
    ].mean()
    g = per_subject.groupby(keys)
    out = pd.DataFrame(
        {
            "subjects": g["subject"].nunique(),
            "error_tracker_mm": g["avg_error_tracker_mm"].mean(),
            "error_tracker_sd_mm": g["avg_error_tracker_mm"].std(),
            "error_robot_mm": g["avg_error_robot_mm"].mean(),
            "error_robot_sd_mm": g["avg_error_robot_mm"].std(),
            "time_s": g["execution_time_s"].mean(),
            "time_sd_s": g["execution_time_s"].std(),
        }
    )
    t = trials.groupby(keys)
    out["min_clearance_mm"] = t["min_clearance_mm"].min()
    out["max_penetration_mm"] = t["max_penetration_mm"].max()
    out["contacts"] = t["contacts"].sum()
    out["trials"] = t.size()
    for end in ("completed", "timed_out", "faulted"):
        out[end] = trials.assign(n=trials["end"] == end).groupby(keys)["n"].sum()
    return out.reset_index()


def plot(summary: pd.DataFrame, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), constrained_layout=True)
    panels = [
        ("error_tracker_mm", "error_tracker_sd_mm", "Tracker-context tip error (mm)"),
        ("time_s", "time_sd_s", "Execution time (s)"),
        ("min_clearance_mm", None, "Smallest true clearance (mm)"),
    ]
    margins = sorted(summary["margin_m"].unique())
    colours = plt.get_cmap("viridis")(np.linspace(0.0, 0.85, max(len(margins), 1)))
    for ax, (col, sd, label) in zip(axes, panels):
        for colour, margin in zip(colours, margins):
            for mode, rows in summary[summary["margin_m"] == margin].groupby("mode"):
                rows = rows.sort_values("k_d")
                err = rows[sd].fillna(0.0) if sd else None
                ax.errorbar(
                    rows["k_d"],
                    rows[col],
                    yerr=err,
                    color=colour,
                    linestyle=MODE_STYLE.get(str(mode), "-"),
                    marker="o",
                    markersize=4,
                    capsize=3,
                    label=f"margin {margin * 1e3:g} mm, {MODE_LABEL.get(str(mode), mode)}",
                )
                late = rows[rows["timed_out"] > 0]
                ax.plot(late["k_d"], late[col], linestyle="none", marker="x", markersize=9,
                        color="red")
            if col == "min_clearance_mm":
                ax.axhline(margin * 1e3, color=colour, linewidth=0.8, linestyle=":")
        if col == "min_clearance_mm":
            ax.axhline(0.0, color="black", linewidth=0.8)
        ax.set_xlabel("k_d (eq. 3)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[1].set_title(title)
    axes[2].text(
        0.02, 0.98,
        "dotted: the margin the controller keeps (on the registered anatomy)\n"
        "red x: some trials timed out (no progress along the path)",
        transform=axes[2].transAxes, fontsize=8, va="top",
    )
    handles, labels = axes[0].get_legend_handles_labels()
    axes[0].legend(handles, labels, fontsize=7, loc="best")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--engine", choices=["local", "ray"], default="local")
    ap.add_argument("--address", default=None, help="Ray cluster address (engine ray)")
    ap.add_argument("--workers", type=int, default=None,
                    help="processes (local) or a cap on Ray tasks in flight; default: the CPUs")
    ap.add_argument("--scene", default="nasal_phantom", help="scene file or bundled scene name")
    ap.add_argument("--subjects", type=int, default=10)
    ap.add_argument("--trials", type=int, default=1, help="trials per subject and mode")
    ap.add_argument("--k-d", default="0,0.1,0.2,0.5,1.0", help="k_d values, comma-separated")
    ap.add_argument("--margins-mm", default="0.5,1,1.5", help="margins (mm), comma-separated")
    ap.add_argument("--modes", default="hands_on,teleop")
    ap.add_argument("--time-limit", type=float, default=None,
                    help="seconds per trial (default: the experiment's 120)")
    ap.add_argument("--seed", type=int, default=2005)
    ap.add_argument("--out", type=Path, default=Path("sweep_out"))
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)

    try:
        scene = vfixtures.scene_file(args.scene)
        info = vfixtures.Scene.load(scene)  # fail (or skip) before starting workers
    except vfixtures.MissingFileError as e:
        print(f"sweep_ray: skipping scene {args.scene!r}: {e}", file=sys.stderr)
        return 0
    settings: Dict[str, Any] = {}
    if args.time_limit is not None:
        settings["time_limit_s"] = args.time_limit
    grid: Dict[str, List[Any]] = {
        "k_d": floats(args.k_d),
        "margin_m": [m * 1e-3 for m in floats(args.margins_mm)],
        "subject": list(range(args.subjects)),
    }
    modes = [m for m in args.modes.split(",") if m]
    n_cells = int(np.prod([len(v) for v in grid.values()]))
    print(
        f"sweep: {info.name}, k_d {grid['k_d']} x margin {floats(args.margins_mm)} mm x "
        f"{args.subjects} subjects = {n_cells} cells of {len(modes)} mode(s) x "
        f"{args.trials} trial(s); engine {args.engine}"
    )
    t0 = time.perf_counter()
    result = vfixtures.sweep(
        scene,
        grid,
        modes=modes,
        subjects=args.subjects,
        trials=args.trials,
        seed=args.seed,
        settings=settings,
        engine=args.engine,
        workers=args.workers,
        address=args.address,
        progress=not args.no_progress,
    )
    wall = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    result.trials.to_csv(args.out / "sweep_trials.csv", index=False)
    result.cells.drop(columns=["traceback"]).to_csv(args.out / "sweep_cells.csv", index=False)
    simulated = float(result.trials["execution_time_s"].sum())
    print(
        f"{result}: {wall:.1f} s wall, {simulated:.0f} s simulated "
        f"({simulated / max(wall, 1e-9):.1f}x real time over all workers)"
    )
    if not result.failures.empty:
        print(f"{len(result.failures)} cell(s) failed:")
        for _, row in result.failures.iterrows():
            print(
                f"  k_d={row['k_d']} margin={row['margin_m'] * 1e3:g} mm subject={row['subject']}: "
                f"{row['error_type']}: {row['error']}"
            )
    if result.trials.empty:
        print("no trial ran; nothing to summarise", file=sys.stderr)
        return 1
    summary = summarise(result.trials)
    summary.to_csv(args.out / "sweep_summary.csv", index=False)
    png = args.out / "sweep_kd_margin.png"
    plot(
        summary,
        png,
        f"{info.name}: {args.subjects} subject(s) x {args.trials} trial(s) per point",
    )
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        cols = ["k_d", "margin_m", "mode", "error_tracker_mm", "error_robot_mm", "time_s",
                "min_clearance_mm", "contacts", "completed", "timed_out", "faulted"]
        table = summary[cols].rename(columns={"margin_m": "margin_mm"})
        table["margin_mm"] = table["margin_mm"] * 1e3
        print(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(f"wrote {args.out / 'sweep_trials.csv'}, sweep_cells.csv, sweep_summary.csv, {png.name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
