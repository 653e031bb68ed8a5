"""The paper's experiment in simulation, with results as pandas DataFrames.

Each trial is a closed loop of a simulated operator, the controller and the rapier
robot (the ``experiment`` binary's trials; ``docs/experiment.md``). Trials run on Rust
threads with the GIL released.

>>> import vfixtures, pathlib
>>> scene = str(vfixtures.bundled_scene("nasal_phantom"))
>>> t = vfixtures.run_trial(scene, "hands_on", subject=9, settings={"time_limit_s": 1.0})
>>> t.summary["end"], round(float(t.profile.time_s.iloc[-1]), 2)
('timed_out', 0.99)
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, Iterable, Mapping, Optional, Sequence, Union

import numpy as np
import pandas as pd

from . import _native

__all__ = [
    "MODES",
    "TRIALS_COLUMNS",
    "Experiment",
    "Trial",
    "run_experiment",
    "run_trial",
    "setting_names",
]

PathLike = Union[str, "os.PathLike[str]"]

#: The three modes of the paper, in the order of its tables.
MODES = ("hands_on", "teleop", "freehand")

#: The columns of the experiment's ``trials.csv``, in order (the Rust CSV writer's).
TRIALS_COLUMNS = tuple(_native.TRIALS_COLUMNS)


def setting_names() -> list[str]:
    """Every name the ``settings=`` argument accepts (controller, simulator and
    experiment settings, ``margin_m`` and ``k``)."""
    return list(_native.setting_names())


@dataclass
class Experiment:
    """The result of :func:`run_experiment`.

    ``trials``: one row per trial, the columns of ``trials.csv``
    (:data:`TRIALS_COLUMNS`). ``profiles``: one row per profile sample (every
    ``sample_period_s``) with the trial's ``scene``, ``subject``, ``trial`` and
    ``mode``; ``joint_speed_<i>`` columns per joint. ``scenes``: one row per scene
    (triangles, path length, registration FRE and TRE). ``paper``: the paper's
    numbers (Tables I and II, Section IV).
    """

    trials: pd.DataFrame
    profiles: pd.DataFrame
    scenes: pd.DataFrame
    paper: Dict[str, Any] = field(repr=False)


@dataclass
class Trial:
    """One trial: ``summary`` (a row of ``trials.csv`` as a dict) and ``profile``
    (its samples as a DataFrame)."""

    summary: Dict[str, Any]
    profile: pd.DataFrame


def _frames(raw: Mapping[str, Any]) -> Experiment:
    trials = pd.DataFrame({k: raw["trials"][k] for k in TRIALS_COLUMNS})
    p = dict(raw["profiles"])
    joint = np.asarray(p.pop("joint_speed"))
    idx = np.asarray(p.pop("trial_index"), dtype=np.int64)
    cols: Dict[str, Any] = {c: trials[c].to_numpy()[idx] for c in ("scene", "subject", "trial", "mode")}
    cols.update(p)
    for j in range(joint.shape[1] if joint.ndim == 2 else 0):
        cols[f"joint_speed_{j}"] = joint[:, j]
    profiles = pd.DataFrame(cols)
    return Experiment(
        trials=trials,
        profiles=profiles,
        scenes=pd.DataFrame(raw["scenes"]),
        paper=dict(raw["paper"]),
    )


def _progress_bar(enabled: bool) -> Optional[Callable[[int, int], None]]:
    if not enabled:
        return None
    from tqdm.auto import tqdm

    bar: Dict[str, Any] = {}

    def update(done: int, total: int) -> None:
        if "bar" not in bar:
            bar["bar"] = tqdm(total=total, desc="trials", unit="trial")
        b = bar["bar"]
        b.update(done - b.n)
        if done >= total:
            b.close()

    return update


def run_experiment(
    scenes: Union[PathLike, Sequence[PathLike]],
    *,
    subjects: int = 10,
    trials: int = 5,
    modes: Iterable[str] = MODES,
    seed: int = 2005,
    workers: Optional[int] = None,
    settings: Optional[Mapping[str, Any]] = None,
    only_subjects: Optional[Sequence[int]] = None,
    only_trials: Optional[Sequence[int]] = None,
    progress: Union[bool, Callable[[int, int], None]] = False,
) -> Experiment:
    """Runs the paper's experiment (``subjects`` x ``trials`` x ``modes`` on each
    scene) in simulation and returns its tables.

    ``settings`` overrides controller, simulator and experiment settings by name
    (:func:`setting_names`; SI units; ``k`` is the admittance gain of eq. 4,
    ``margin_m`` every mesh's margin). ``only_subjects`` / ``only_trials`` run part
    of the experiment: each trial is the same, bit for bit, as in the full run.
    ``workers`` defaults to the number of CPUs. ``progress=True`` shows a progress
    bar; a callable is called with ``(done, total)`` after each trial.

    Raises MissingFileError, SceneError (a scene that does not load), SettingError.
    """
    if isinstance(scenes, (str, os.PathLike)):
        scenes = [scenes]
    cb = progress if callable(progress) else _progress_bar(bool(progress))
    raw = _native.run_experiment(
        [os.fspath(s) for s in scenes],
        subjects=subjects,
        trials=trials,
        modes=list(modes),
        seed=seed,
        workers=workers,
        settings=dict(settings) if settings else None,
        only_subjects=list(only_subjects) if only_subjects is not None else None,
        only_trials=list(only_trials) if only_trials is not None else None,
        progress=cb,
    )
    return _frames(raw)


def run_trial(
    scene: PathLike,
    mode: str = "hands_on",
    subject: int = 0,
    trial: int = 0,
    *,
    subjects: int = 10,
    trials: int = 5,
    seed: int = 2005,
    settings: Optional[Mapping[str, Any]] = None,
) -> Trial:
    """Runs one trial of the experiment: ``subject`` (of ``subjects``, 0 the most
    novice) in ``mode``, its ``trial``-th repetition; the same trial, bit for bit,
    as in :func:`run_experiment` with the same ``subjects``, ``trials`` and ``seed``.
    """
    e = run_experiment(
        [scene],
        subjects=subjects,
        trials=trials,
        modes=[mode],
        seed=seed,
        workers=1,
        settings=settings,
        only_subjects=[subject],
        only_trials=[trial],
    )
    row = {str(k): v for k, v in e.trials.iloc[0].to_dict().items()}
    prof = e.profiles.drop(columns=["scene", "subject", "trial", "mode"]).reset_index(drop=True)
    return Trial(summary=row, profile=prof)
