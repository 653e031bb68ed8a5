#!/usr/bin/env python3
"""The paper's experiment (Li & Taylor, ICRA 2005, Section III) in simulation, with its
tables and figures made in pandas, scipy and matplotlib.

Runs `vfixtures.run_experiment` (subjects x trials x the three modes on each scene:
the same trials as the `experiment` binary with the same seed) and writes into
`--out`, per scene:

* `tables_<scene>.md`: Table I (robot context: tip error and execution time, hands-on
  vs teleoperation, mean ± sd over the subjects' means, two-sided paired t-test by
  subject, `scipy.stats.ttest_rel`), Table II (tracker context: tip error and time of
  the three modes, with the paper's numbers beside, and the pairwise paired t-tests),
  and the shaft contacts per mode (the paper: none observed in the assisted modes);
* `fig5_<scene>.png`: robot-context tip error along the path, hands-on and
  teleoperation (mean ± sd over trials of each trial's mean per progress bin);
* `fig6_<scene>.png`: commanded tip and joint speeds of one trial per assisted mode
  (the trial whose time is nearest the mode's median), as the paper's Fig. 6;
* `times_<scene>.png`: execution time per subject and mode (subject means as bars,
  single trials as dots);
* `fig7_<scene>.png`: tracker-context tip error along the path, three modes;
* `profiles_<scene>.csv`: the binned profiles drawn in Figs. 5 and 7;

and `trials.csv` (every trial) and `report.md` (the run, then every scene's tables and
figures). As in the `experiment` binary's report, the statistics use the completed
trials only (a trial that timed out or faulted is counted, not averaged).

    python examples/experiment_figures.py --quick                 # 3 subjects x 1 trial
    python examples/experiment_figures.py --scene assets/scenes/nasal_phantom.toml
"""

from __future__ import annotations

import argparse
import os
import math
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import pandas as pd
from scipy import stats  # type: ignore[import-untyped]

import vfixtures

ROOT = Path(__file__).resolve().parents[1]
# Bundled scene names resolve in this project, from any working directory.
os.environ.setdefault("VF_ASSETS", str(ROOT / "assets"))
DEFAULT_SCENES = ("nasal_phantom", "trident")
MODES = vfixtures.MODES  # hands_on, teleop, freehand: the order of the paper's tables
LABEL = {"hands_on": "Hands-on", "teleop": "Teleoperation", "freehand": "Freehand"}
COLOUR = {"hands_on": "#1f77b4", "teleop": "#d62728", "freehand": "#2ca02c"}
PAIRS = (("hands_on", "teleop"), ("hands_on", "freehand"), ("teleop", "freehand"))
METRIC = {
    "robot": "avg_error_robot_mm",
    "tracker": "avg_error_tracker_mm",
    "time": "execution_time_s",
}
BINS = 50


# ----------------------------------------------------------------------------- scenes


def loadable(path: Path) -> Optional[str]:
    """None when the scene loads, else why not (a missing data file: TRIDENT's data
    lives outside the project)."""
    try:
        vfixtures.Scene.load(path)
    except vfixtures.MissingFileError as e:
        return f"missing data file {e.filename}" if e.filename else str(e)
    return None


# ----------------------------------------------------------------------------- statistics


def completed(trials: pd.DataFrame, scene: str, mode: Optional[str] = None) -> pd.DataFrame:
    t = trials[(trials["scene"] == scene) & (trials["end"] == "completed")]
    return t if mode is None else t[t["mode"] == mode]


def subject_means(trials: pd.DataFrame, scene: str, mode: str, metric: str) -> pd.Series:
    """One value per subject: the mean of ``metric`` over its completed trials with a
    finite value (the statistic the paper tested, n = subjects)."""
    t = completed(trials, scene, mode)
    v = t[["subject", METRIC[metric]]].replace([np.inf, -np.inf], np.nan).dropna()
    return v.groupby("subject")[METRIC[metric]].mean()


def mean_sd(s: pd.Series) -> Tuple[int, float, float]:
    n = int(s.size)
    mean = float(s.mean()) if n else math.nan
    sd = float(s.std(ddof=1)) if n > 1 else math.nan
    return n, mean, sd


def paired(trials: pd.DataFrame, scene: str, a: str, b: str, metric: str) -> Tuple[int, float, float]:
    """Two-sided paired t-test of the subject means of modes ``a`` and ``b`` over the
    subjects with both: (pairs, mean difference a - b, p)."""
    both = pd.concat(
        [subject_means(trials, scene, a, metric), subject_means(trials, scene, b, metric)],
        axis=1,
        join="inner",
    ).dropna()
    n = len(both)
    if n == 0:
        return 0, math.nan, math.nan
    diff = float((both.iloc[:, 0] - both.iloc[:, 1]).mean())
    if n < 2 or np.allclose(both.iloc[:, 0], both.iloc[:, 1], rtol=0, atol=0):
        return n, diff, math.nan
    p = float(stats.ttest_rel(both.iloc[:, 0], both.iloc[:, 1]).pvalue)
    return n, diff, p


def fmt_pm(mean: float, sd: float, digits: int) -> str:
    if not math.isfinite(mean):
        return "-"
    return f"{mean:.{digits}f} ± {sd:.{digits}f}" if math.isfinite(sd) else f"{mean:.{digits}f}"


def fmt_num(v: float, digits: int) -> str:
    return f"{v:.{digits}f}" if math.isfinite(v) else "-"


def fmt_p(p: float, n: int) -> str:
    if not math.isfinite(p):
        return f"- (n = {n})" if n < 2 else "-"
    return f"{p:.2g}" if p < 1e-3 else f"{p:.4f}"


def counts(trials: pd.DataFrame, scene: str, mode: str) -> str:
    t = trials[(trials["scene"] == scene) & (trials["mode"] == mode)]
    return f"{int((t['end'] == 'completed').sum())}/{len(t)}"


# ----------------------------------------------------------------------------- tables


def table_one(trials: pd.DataFrame, scene: str, paper: Dict[str, Any]) -> str:
    """Table I: robot context, hands-on vs teleoperation."""
    e = paired(trials, scene, "hands_on", "teleop", "robot")
    t = paired(trials, scene, "hands_on", "teleop", "time")
    lines = [
        "### Table I: robot context, hands-on vs teleoperation",
        "",
        "| Mode | Avg error (mm) | paper | p | paper p | Time (s) | paper | p | paper p "
        "| subjects | completed trials |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i, mode in enumerate(("hands_on", "teleop")):
        n, em, esd = mean_sd(subject_means(trials, scene, mode, "robot"))
        _, tm, tsd = mean_sd(subject_means(trials, scene, mode, "time"))
        pe, pt = paper[mode]["error_robot_mm"], paper[mode]["time_s"]
        first = i == 0
        lines.append(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |".format(
                LABEL[mode],
                fmt_pm(em, esd, 3),
                f"{pe[0]:.3f} ± {pe[1]:.2f}" if pe else "-",
                fmt_p(e[2], e[0]) if first else "",
                f"{paper['p_robot_error']}" if first else "",
                fmt_pm(tm, tsd, 2),
                f"{pt[0]:.2f} ± {pt[1]:.2f}",
                fmt_p(t[2], t[0]) if first else "",
                "0 (as printed)" if first else "",
                n,
                counts(trials, scene, mode),
            )
        )
    lines += [
        "",
        f"Mean ± sd over the subjects' means; p: two-sided paired t-test by subject "
        f"(scipy.stats.ttest_rel), hands-on vs teleoperation, over {e[0]} subject pair(s) "
        f"(error; hands-on - teleoperation = {fmt_num(e[1], 3)} mm) and {t[0]} (time; "
        f"{fmt_num(t[1], 2)} s).",
        "",
    ]
    return "\n".join(lines)


def table_two(trials: pd.DataFrame, scene: str, paper: Dict[str, Any]) -> str:
    """Table II: tracker context, the three modes, with the paper's numbers beside."""
    lines = [
        "### Table II: tracker context, three modes",
        "",
        "| Mode | Error mean (mm) | sd | paper mean | paper sd | Time mean (s) | sd "
        "| paper mean | paper sd | subjects | completed trials |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for mode in MODES:
        n, em, esd = mean_sd(subject_means(trials, scene, mode, "tracker"))
        _, tm, tsd = mean_sd(subject_means(trials, scene, mode, "time"))
        pe, pt = paper[mode]["error_tracker_mm"], paper[mode]["time_s"]
        lines.append(
            f"| {LABEL[mode]} | {fmt_num(em, 3)} | {fmt_num(esd, 3)} | {pe[0]:.3f} | {pe[1]:.3f} "
            f"| {fmt_num(tm, 2)} | {fmt_num(tsd, 2)} | {pt[0]:.2f} | {pt[1]:.2f} | {n} "
            f"| {counts(trials, scene, mode)} |"
        )
    lines += [
        "",
        "Pairwise two-sided paired t-tests by subject:",
        "",
        "| Comparison | pairs | difference (mm) | p (tracker error) | paper | difference (s) "
        "| p (time) | paper |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for a, b in PAIRS:
        n, de, pe_ = paired(trials, scene, a, b, "tracker")
        _, dt, pt_ = paired(trials, scene, a, b, "time")
        if (a, b) == ("hands_on", "teleop"):
            paper_e, paper_t = f"< {paper['p_tracker_error_upper']:g}", "0 (Table I)"
        else:
            paper_e, paper_t = '"significantly better" (no p given)', "not tested"
        lines.append(
            f"| {LABEL[a]} vs {LABEL[b]} | {n} | {fmt_num(de, 3)} | {fmt_p(pe_, n)} | {paper_e} "
            f"| {fmt_num(dt, 2)} | {fmt_p(pt_, n)} | {paper_t} |"
        )
    lines.append("")
    return "\n".join(lines)


def table_contacts(trials: pd.DataFrame, scene: str) -> str:
    lines = [
        "### Shaft contact (all trials, any end)",
        "",
        "| Mode | trials | contact events | trials with contact | max penetration (mm) "
        "| min clearance (mm) |",
        "|---|---|---|---|---|---|",
    ]
    for mode in MODES:
        t = trials[(trials["scene"] == scene) & (trials["mode"] == mode)]
        if t.empty:
            lines.append(f"| {LABEL[mode]} | 0 | - | - | - | - |")
            continue
        lines.append(
            f"| {LABEL[mode]} | {len(t)} | {int(t['contacts'].sum())} "
            f"| {int((t['contacts'] > 0).sum())} | {t['max_penetration_mm'].max():.3f} "
            f"| {t['min_clearance_mm'].min():.3f} |"
        )
    lines += [
        "",
        'Paper: "the tool shaft itself did not hit the skull phantom" in the assisted modes '
        "(by observation).",
        "",
    ]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- profiles


def binned_profiles(
    trials: pd.DataFrame, profiles: pd.DataFrame, scene: str, column: str, bins: int = BINS
) -> pd.DataFrame:
    """Per mode and progress bin: the mean and sd over completed trials of each trial's
    mean of ``column`` in the bin. The path [0, L] (L: the largest progress of the
    scene's completed trials) is cut into ``bins`` equal bins."""
    keys = ["subject", "trial", "mode"]
    done = completed(trials, scene)[keys]
    p = profiles[profiles["scene"] == scene].merge(done, on=keys, how="inner")
    p = p[np.isfinite(p[column]) & np.isfinite(p["progress_mm"])]
    empty = pd.DataFrame(columns=["mode", "bin", "centre_mm", "mean", "sd", "trials"])
    if p.empty:
        return empty
    length = float(p["progress_mm"].max())
    length = length if length > 0 else 1.0
    width = length / bins
    p = p.assign(bin=np.clip(np.floor(p["progress_mm"] / width), 0, bins - 1).astype(int))
    per_trial = p.groupby([*keys, "bin"], as_index=False)[column].mean()
    g = per_trial.groupby(["mode", "bin"])[column]
    out = pd.DataFrame({"mean": g.mean(), "sd": g.std(ddof=1).fillna(0.0), "trials": g.size()})
    out = out.reset_index()
    out.insert(2, "centre_mm", (out["bin"] + 0.5) * width)
    return out


def representative_trial(trials: pd.DataFrame, scene: str, mode: str) -> Optional[pd.Series]:
    """The completed trial whose time is nearest the median time of the mode's
    completed trials (ties: lowest subject, then trial)."""
    t = completed(trials, scene, mode)
    t = t[np.isfinite(t["execution_time_s"])]
    if t.empty:
        return None
    median = float(t["execution_time_s"].median())
    t = t.assign(gap=(t["execution_time_s"] - median).abs())
    return t.sort_values(["gap", "subject", "trial"]).iloc[0]


# ----------------------------------------------------------------------------- figures


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_profile(binned: pd.DataFrame, modes: Sequence[str], title: str, path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 5.8), constrained_layout=True)
    for mode in modes:
        b = binned[binned["mode"] == mode].sort_values("bin")
        if b.empty:
            ax.plot([], [], color=COLOUR[mode], label=f"{LABEL[mode]} (no completed trial)")
            continue
        # A gap in the bins breaks the line (bins no trial reached are left out).
        b = b.set_index("bin").reindex(range(int(b["bin"].min()), int(b["bin"].max()) + 1))
        n = int(b["trials"].max())
        ax.fill_between(
            b["centre_mm"], (b["mean"] - b["sd"]).clip(lower=0), b["mean"] + b["sd"],
            color=COLOUR[mode], alpha=0.18, linewidth=0,
        )
        ax.plot(b["centre_mm"], b["mean"], color=COLOUR[mode], linewidth=2,
                label=f"{LABEL[mode]} ({n} trials)")
    ax.set_xlabel("Progress along the path (mm)")
    ax.set_ylabel("Tip error (mm)")
    ax.set_ylim(bottom=0)
    ax.set_xlim(left=0)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_velocities(
    trials: pd.DataFrame, profiles: pd.DataFrame, scene: str, path: Path
) -> List[str]:
    plt = _plt()
    modes = ("hands_on", "teleop")
    fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex=True, constrained_layout=True)
    chosen: List[str] = []
    joint_cols = [c for c in profiles.columns if c.startswith("joint_speed_")]
    for col, mode in enumerate(modes):
        rep = representative_trial(trials, scene, mode)
        top, bottom = axes[0][col], axes[1][col]
        if rep is None:
            top.set_title(f"{LABEL[mode]}: no completed trial")
            continue
        p = profiles[
            (profiles["scene"] == scene)
            & (profiles["mode"] == mode)
            & (profiles["subject"] == rep["subject"])
            & (profiles["trial"] == rep["trial"])
        ]
        chosen.append(f"{LABEL[mode]}: subject {rep['subject']}, trial {rep['trial']} "
                      f"({rep['execution_time_s']:.1f} s)")
        top.plot(p["time_s"], p["tip_speed_mm_s"], color=COLOUR[mode], linewidth=1)
        top.set_title(f"{LABEL[mode]} (subject {rep['subject']}, trial {rep['trial']}): tip")
        top.set_ylabel("Commanded tip speed (mm/s)")
        for j, c in enumerate(joint_cols):
            if (p[c].abs() > 0).any():
                bottom.plot(p["time_s"], p[c], linewidth=1, label=f"joint {j + 1}")
        bottom.set_title(f"{LABEL[mode]}: joints")
        bottom.set_ylabel("Commanded joint speed (m/s, rad/s)")
        bottom.set_xlabel("Time (s)")
        bottom.legend(fontsize=7, ncol=2, loc="upper right")
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
    fig.suptitle(f"Commanded velocities, median-time trial per mode ({scene})")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return chosen


def plot_times(trials: pd.DataFrame, scene: str, path: Path) -> None:
    plt = _plt()
    t = trials[trials["scene"] == scene]
    subjects = sorted(t["subject"].unique())
    fig, ax = plt.subplots(figsize=(max(8, 1.1 * len(subjects) + 3), 5), constrained_layout=True)
    width = 0.8 / len(MODES)
    for k, mode in enumerate(MODES):
        m = t[t["mode"] == mode]
        done = m[m["end"] == "completed"]
        means = done.groupby("subject")["execution_time_s"].mean().reindex(subjects)
        x = np.arange(len(subjects)) + (k - (len(MODES) - 1) / 2) * width
        ax.bar(x, means.to_numpy(), width=width * 0.9, color=COLOUR[mode], alpha=0.55,
               label=f"{LABEL[mode]} (subject mean)")
        pos = {s: x[i] for i, s in enumerate(subjects)}
        ax.plot([pos[s] for s in done["subject"]], done["execution_time_s"], "o",
                color=COLOUR[mode], markersize=3)
        other = m[m["end"] != "completed"]
        if not other.empty:
            ax.plot([pos[s] for s in other["subject"]], other["execution_time_s"], "x",
                    color="black", markersize=6)
    ax.set_xticks(np.arange(len(subjects)))
    ax.set_xticklabels([str(s) for s in subjects])
    ax.set_xlabel("Subject (0 = most novice)")
    ax.set_ylabel("Execution time (s)")
    ax.set_title(f"Execution time per subject and mode ({scene}); dots: trials, "
                 f"x: timed out or faulted")
    ax.grid(alpha=0.3, axis="y")
    ax.legend()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- main


def stem(scene: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in scene)


def scene_report(
    e: vfixtures.Experiment, info: pd.Series, out: Path
) -> Tuple[str, List[Path]]:
    scene = str(info["name"])
    s = stem(scene)
    trials, profiles = e.trials, e.profiles
    robot = binned_profiles(trials, profiles, scene, "error_robot_mm")
    tracker = binned_profiles(trials, profiles, scene, "error_tracker_mm")
    pd.concat(
        [robot.assign(context="robot"), tracker.assign(context="tracker")], ignore_index=True
    ).rename(columns={"mean": "mean_error_mm", "sd": "sd_error_mm"})[
        ["context", "mode", "bin", "centre_mm", "trials", "mean_error_mm", "sd_error_mm"]
    ].to_csv(out / f"profiles_{s}.csv", index=False)  # the experiment binary's columns
    figs = {
        "fig5": out / f"fig5_{s}.png",
        "fig6": out / f"fig6_{s}.png",
        "times": out / f"times_{s}.png",
        "fig7": out / f"fig7_{s}.png",
    }
    plot_profile(robot, ("hands_on", "teleop"),
                 f"Robot context: tip error, mean ± sd ({scene})", figs["fig5"])
    chosen = plot_velocities(trials, profiles, scene, figs["fig6"])
    plot_times(trials, scene, figs["times"])
    plot_profile(tracker, MODES, f"Tracker context: tip error, mean ± sd ({scene})", figs["fig7"])

    head = (
        f"## Scene `{scene}`\n\n"
        f"{int(info['triangles']):,} triangles, path {info['path_length_mm']:.1f} mm; "
        f"registration FRE {info['fre_rms_mm']:.3f} mm RMS (paper: "
        f"{e.paper['registration_fre_mm']} mm), TRE at the path {info['tre_path_rms_mm']:.3f} mm "
        f"RMS.\n"
    )
    tables = "\n".join(
        [head, table_one(trials, scene, e.paper), table_two(trials, scene, e.paper),
         table_contacts(trials, scene)]
    )
    (out / f"tables_{s}.md").write_text(tables)
    figures = (
        "### Figures\n\n"
        f"Fig. 5: robot-context tip error along the path (mean ± sd over completed trials "
        f"of each trial's mean per bin, {BINS} bins).\n\n![Fig. 5]({figs['fig5'].name})\n\n"
        f"Fig. 6: commanded tip and joint speeds of the median-time trial per assisted mode "
        f"({'; '.join(chosen) or 'none'}).\n\n![Fig. 6]({figs['fig6'].name})\n\n"
        f"Execution time per subject and mode.\n\n![Times]({figs['times'].name})\n\n"
        f"Fig. 7: tracker-context tip error along the path, three modes.\n\n"
        f"![Fig. 7]({figs['fig7'].name})\n\n"
        f"The binned numbers of Figs. 5 and 7: [`profiles_{s}.csv`](profiles_{s}.csv).\n"
    )
    return tables + "\n" + figures, list(figs.values())


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", action="append", default=None,
                    help="scene file or bundled name (repeatable; default: nasal_phantom "
                         "and trident, trident skipped when its data is absent)")
    ap.add_argument("--subjects", type=int, default=None, help="default 10 (--quick: 3)")
    ap.add_argument("--trials", type=int, default=None, help="per subject and mode; default 5 "
                                                            "(--quick: 1)")
    ap.add_argument("--quick", action="store_true", help="3 subjects x 1 trial")
    ap.add_argument("--seed", type=int, default=2005)
    ap.add_argument("--workers", type=int, default=None, help="trial threads (default: CPUs)")
    ap.add_argument("--out", type=Path, default=Path("experiment_figures"))
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    subjects = args.subjects or (3 if args.quick else 10)
    trials = args.trials or (1 if args.quick else 5)

    scenes: List[Path] = []
    for name in args.scene or DEFAULT_SCENES:
        try:
            path = vfixtures.scene_file(name)
        except vfixtures.MissingFileError as e:
            print(f"skipping scene {name!r}: {e}", file=sys.stderr)
            continue
        why = loadable(path)
        if why is not None:
            print(f"skipping scene {name!r} ({path}): {why}", file=sys.stderr)
            continue
        scenes.append(path)
    if not scenes:
        print("no scene to run", file=sys.stderr)
        return 1

    print(f"experiment: {', '.join(p.stem for p in scenes)}; {subjects} subjects x {trials} "
          f"trials x {len(MODES)} modes; seed {args.seed}")
    t0 = time.perf_counter()
    exp = vfixtures.run_experiment(
        scenes, subjects=subjects, trials=trials, modes=MODES, seed=args.seed,
        workers=args.workers, progress=not args.no_progress,
    )
    wall = time.perf_counter() - t0
    simulated = float(exp.trials["execution_time_s"].sum())
    ends = exp.trials["end"].value_counts().to_dict()
    print(f"{len(exp.trials)} trials in {wall:.1f} s ({simulated:.0f} s simulated, "
          f"{simulated / max(wall, 1e-9):.1f}x real time); ends: {ends}")

    args.out.mkdir(parents=True, exist_ok=True)
    exp.trials.to_csv(args.out / "trials.csv", index=False)
    report = [
        "# The paper's experiment in simulation (vfixtures)\n",
        f"{subjects} subjects x {trials} trials x {len(MODES)} modes per scene, seed "
        f"{args.seed}; {len(exp.trials)} trials in {wall:.1f} s ({simulated:.0f} s "
        f"simulated); ends: {ends}. Numbers are mean ± sd over the subjects' means of "
        f"their completed trials; p: two-sided paired t-test by subject. Paper: "
        f"{exp.paper['subjects']} subjects x {exp.paper['trials_per_subject']} trials.\n",
    ]
    written: List[Path] = []
    for _, info in exp.scenes.iterrows():
        text, files = scene_report(exp, info, args.out)
        report.append(text)
        written += files
        print()
        print((args.out / f"tables_{stem(str(info['name']))}.md").read_text())
    (args.out / "report.md").write_text("\n".join(report))
    print(f"wrote {args.out}/report.md, trials.csv, tables_*.md, profiles_*.csv and "
          f"{len(written)} figures: {', '.join(p.name for p in written)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
