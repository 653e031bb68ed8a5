"""vfixtures.sweep: parameter grids of the simulated experiment on local processes
(spawn) and on Ray.

Short trials (a 3 s time limit: every trial ends `timed_out`) keep the file to well
under a minute on 2 cores, most of it Ray's start-up. What is checked: the grid's
cells and their numbering, the parameters on every trial row, bit-for-bit agreement
with a direct `run_experiment` of a cell (same seeds), failed cells reported with
their errors while the other cells succeed (a scene that no longer loads, a setting
out of range, a worker process that dies), the same results from Ray as from local
processes, and the up-front validation of the grid.
"""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path
from typing import Any, Dict, Iterator, Tuple

import numpy as np
import pandas as pd
import pytest

import vfixtures

ROOT = Path(__file__).resolve().parents[2]
# An absolute path: spawned and Ray workers need no VF_ASSETS or working directory.
PHANTOM = str(ROOT / "assets" / "scenes" / "nasal_phantom.toml")

SHORT: Dict[str, Any] = {"time_limit_s": 3.0}
GRID: Dict[str, Any] = {"k_d": [0.1, 0.5], "margin_m": [0.001, 0.0015]}
KW: Dict[str, Any] = dict(subjects=2, trials=1, modes=("hands_on", "teleop"), seed=2005)


class DiesInWorker:
    """A grid value whose unpickling ends the process (exit code 3): the worker that
    receives its cell dies, as a segfaulting or OOM-killed one would. Pickled by
    reference to os._exit, so the worker needs no import of this module."""

    def __reduce__(self) -> Tuple[Any, Tuple[int]]:
        return (os._exit, (3,))

    def __repr__(self) -> str:
        return "DiesInWorker()"


@pytest.fixture(scope="module")
def local_2x2() -> vfixtures.SweepResult:
    return vfixtures.sweep(
        PHANTOM, GRID, settings=SHORT, engine="local", workers=2, progress=False, **KW
    )


def test_local_2x2_grid_gives_four_cells_with_parameters_on_every_trial(
    local_2x2: vfixtures.SweepResult,
) -> None:
    r = local_2x2
    assert r.ok and r.failures.empty and r.engine == "local"
    assert r.grid == GRID
    # Cells in itertools.product order, the first axis slowest.
    assert r.cells["cell"].tolist() == [0, 1, 2, 3]
    assert r.cells[["k_d", "margin_m"]].values.tolist() == [
        [0.1, 0.001],
        [0.1, 0.0015],
        [0.5, 0.001],
        [0.5, 0.0015],
    ]
    assert r.cells["trials"].tolist() == [4, 4, 4, 4]  # 2 subjects x 1 trial x 2 modes
    assert len(r.trials) == 16
    assert list(r.trials.columns) == ["cell", "k_d", "margin_m", *vfixtures.TRIALS_COLUMNS]
    for cell, rows in r.trials.groupby("cell"):
        expected = r.cells.loc[cell, ["k_d", "margin_m"]]
        assert (rows["k_d"] == expected["k_d"]).all()
        assert (rows["margin_m"] == expected["margin_m"]).all()
        assert sorted(zip(rows["subject"], rows["mode"])) == [
            (0, "hands_on"),
            (0, "teleop"),
            (1, "hands_on"),
            (1, "teleop"),
        ]
    assert (r.trials["end"] == "timed_out").all()
    assert r.cells["error_type"].isna().all() and r.cells["error"].isna().all()
    assert (r.cells["wall_time_s"] > 0).all()


def test_cell_summaries_are_those_of_the_cells_trials(local_2x2: vfixtures.SweepResult) -> None:
    r = local_2x2
    for cell, rows in r.trials.groupby("cell"):
        c = r.cells.loc[cell]
        assert c["mean_error_tracker_mm"] == pytest.approx(rows["avg_error_tracker_mm"].mean())
        assert c["mean_error_robot_mm"] == pytest.approx(rows["avg_error_robot_mm"].mean())
        assert c["mean_execution_time_s"] == pytest.approx(rows["execution_time_s"].mean())
        assert c["min_clearance_mm"] == rows["min_clearance_mm"].min()
        assert c["contacts"] == rows["contacts"].sum()
        assert c["timed_out"] == len(rows) and c["completed"] == 0 and c["faulted"] == 0
    by_mode = r.summary("mode")
    assert len(by_mode) == 8
    assert list(by_mode.columns[:4]) == ["cell", "k_d", "margin_m", "mode"]
    assert (by_mode["trials"] == 2).all()
    # k_d (eq. 3) is the pull toward the path: more of it, less robot-context error.
    low, high = (r.cells.loc[r.cells["k_d"] == k, "mean_error_robot_mm"].mean() for k in (0.1, 0.5))
    assert high < low


def test_a_cell_matches_a_direct_run_experiment_exactly(local_2x2: vfixtures.SweepResult) -> None:
    cell = 3  # k_d = 0.5, margin_m = 1.5 mm
    direct = vfixtures.run_experiment(
        PHANTOM,
        settings={**SHORT, "k_d": 0.5, "margin_m": 0.0015},
        workers=1,
        **KW,
    ).trials
    swept = local_2x2.trials[local_2x2.trials["cell"] == cell]
    swept = swept[list(vfixtures.TRIALS_COLUMNS)].reset_index(drop=True)
    key = ["subject", "trial", "mode"]
    pd.testing.assert_frame_equal(
        swept.sort_values(key).reset_index(drop=True),
        direct.sort_values(key).reset_index(drop=True),
        check_exact=True,
    )


def test_subject_and_seed_axes() -> None:
    r = vfixtures.sweep(
        PHANTOM,
        {"seed": [2005, 7], "subject": [1]},
        modes=["hands_on"],
        subjects=2,
        settings={"time_limit_s": 1.0},
        workers=2,
        progress=False,
    ).raise_on_failure()
    assert r.cells[["seed", "subject"]].values.tolist() == [[2005, 1], [7, 1]]
    # The subject axis is the trials' own column; the seed axis is experiment_seed
    # (`seed` there is each trial's seed).
    assert list(r.trials.columns[:2]) == ["cell", "experiment_seed"]
    assert (r.trials["subject"] == 1).all()
    assert r.trials["experiment_seed"].tolist() == [2005, 7]
    assert r.trials["seed"].nunique() == 2
    direct = vfixtures.run_experiment(
        PHANTOM,
        subjects=2,
        trials=1,
        modes=["hands_on"],
        seed=2005,
        settings={"time_limit_s": 1.0},
        only_subjects=[1],
        workers=1,
    ).trials
    pd.testing.assert_frame_equal(
        r.trials.loc[r.trials["cell"] == 0, list(vfixtures.TRIALS_COLUMNS)].reset_index(drop=True),
        direct,
        check_exact=True,
    )


def test_failing_cells_are_reported_and_the_others_succeed() -> None:
    # margin_m = 1 m: the scene's own checks refuse it (SceneError); k_d = 2: out of
    # [0, 1] (SettingError). Only (k_d 0.2, margin 1 mm) can run.
    r = vfixtures.sweep(
        PHANTOM,
        {"k_d": [0.2, 2.0], "margin_m": [0.001, 1.0]},
        modes=["hands_on"],
        subjects=1,
        settings=SHORT,
        workers=2,
        progress=False,
    )
    assert not r.ok
    assert r.cells["ok"].tolist() == [True, False, False, False]
    f = r.failures
    assert f.index.tolist() == [1, 2, 3] and f["cell"].tolist() == [1, 2, 3]
    assert f["error_type"].tolist() == ["SceneError", "SettingError", "SceneError"]
    assert "margin" in str(f.loc[1, "error"]) and "1000 mm" in str(f.loc[1, "error"])
    assert "k_d" in str(f.loc[2, "error"])
    assert f["traceback"].str.contains("SettingError|SceneError").all()
    assert (f["trials"] == 0).all() and f["mean_error_tracker_mm"].isna().all()
    # The successful cell's trials are all there.
    assert r.trials["cell"].tolist() == [0]
    assert r.cells.loc[0, "trials"] == 1
    with pytest.raises(vfixtures.SweepError, match=r"3 of 4 sweep cells failed") as e:
        r.raise_on_failure()
    assert "SceneError" in str(e.value) and "k_d=2.0" in str(e.value)


def test_a_worker_that_dies_is_reported_as_its_cell() -> None:
    with warnings.catch_warnings():
        # The cell in flight beside the dying one is re-run alone and says so.
        warnings.simplefilter("ignore", RuntimeWarning)
        r = vfixtures.sweep(
            PHANTOM,
            {"k_d": [0.2, DiesInWorker(), 0.5]},
            modes=["hands_on"],
            subjects=1,
            settings={"time_limit_s": 1.0},
            workers=2,
            progress=False,
        )
    assert r.cells["ok"].tolist() == [True, False, True]
    died = r.failures.loc[1]
    assert died["error_type"] == "WorkerDied"
    assert "exit code 3" in died["error"]
    assert sorted(r.trials["cell"]) == [0, 2]
    # The survivors' trials are the same as a sweep without the dying cell.
    clean = vfixtures.sweep(
        PHANTOM,
        {"k_d": [0.2, 0.5]},
        modes=["hands_on"],
        subjects=1,
        settings={"time_limit_s": 1.0},
        workers=2,
        progress=False,
    )
    cols = list(vfixtures.TRIALS_COLUMNS)
    pd.testing.assert_frame_equal(
        r.trials[cols].reset_index(drop=True), clean.trials[cols].reset_index(drop=True)
    )


# ---------------------------------------------------------------------------- Ray


@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[Any]:
    ray = pytest.importorskip("ray")
    if ray.is_initialized():
        ray.shutdown()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield ray
    finally:
        ray.shutdown()


def test_ray_gives_the_same_results_as_local(
    ray_cluster: Any, local_2x2: vfixtures.SweepResult
) -> None:
    r = vfixtures.sweep(PHANTOM, GRID, settings=SHORT, engine="ray", progress=False, **KW)
    assert r.engine == "ray" and r.ok
    # sweep did not shut down the Ray it found running.
    assert ray_cluster.is_initialized()
    pd.testing.assert_frame_equal(r.trials, local_2x2.trials, check_exact=True)
    same = [c for c in r.cells.columns if c not in ("wall_time_s", "worker")]
    pd.testing.assert_frame_equal(r.cells[same], local_2x2.cells[same], check_exact=True)


def test_ray_reports_failed_cells(ray_cluster: Any) -> None:
    r = vfixtures.sweep(
        PHANTOM,
        {"margin_m": [0.001, 1.0, DiesInWorker()]},
        modes=["hands_on"],
        subjects=1,
        settings={"time_limit_s": 1.0},
        engine="ray",
        progress=False,
    )
    assert r.cells["ok"].tolist() == [True, False, False]
    assert r.failures["error_type"].tolist() == ["SceneError", "WorkerCrashedError"]
    assert r.trials["cell"].tolist() == [0]


# ---------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "grid, kwargs, message",
    [
        ({"kd": [0.1]}, {}, r"grid: unknown name 'kd' \(did you mean 'k_d'.*valid names: .*margin_m"),
        ({"k_d": []}, {}, r"grid\['k_d'\]: the list of values is empty"),
        ({"k_d": 0.2}, {}, r"grid\['k_d'\]: expected a list of values"),
        ({"k_d": "0.2"}, {}, r"grid\['k_d'\]: expected a list of values"),
        ({"k_d": [0.2, 0.2]}, {}, r"the value 0.2 is given twice"),
        ({"subject": [10]}, {}, r"grid\['subject'\]: 10 is not a subject index \(0 .. 9"),
        ({"subject": [0.5]}, {}, r"is not a subject index"),
        ({"seed": [-1]}, {}, r"grid\['seed'\]: -1 is not a seed"),
        ({"k_d": [0.2]}, {"engine": "dask"}, r"unknown engine 'dask'; valid engines: local, ray"),
        ({"k_d": [0.2]}, {"modes": ["remote"]}, r"unknown mode 'remote'"),
        ({"k_d": [0.2]}, {"settings": {"kd": 0.1}}, r"settings: unknown name 'kd'"),
        ({"k_d": [0.2]}, {"workers": 0}, r"workers: expected an integer >= 1"),
        ({"k_d": [0.2]}, {"subjects": 0}, r"subjects: expected an integer >= 1"),
        ({"k_d": [0.2]}, {"address": "auto"}, r"address: only for engine='ray'"),
        ([("k_d", [0.2])], {}, r"grid: expected a mapping"),
    ],
)
def test_grid_validation(grid: Any, kwargs: Dict[str, Any], message: str) -> None:
    with pytest.raises(vfixtures.SweepError, match=message):
        vfixtures.sweep(PHANTOM, grid, progress=False, **kwargs)


def test_every_setting_name_and_special_axis_is_a_valid_axis_name() -> None:
    with pytest.raises(vfixtures.SweepError) as e:
        vfixtures.sweep(PHANTOM, {"nonsense": [1]}, progress=False)
    for name in [*vfixtures.setting_names(), "subject", "seed"]:
        assert name in str(e.value)


def test_ray_not_installed(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    with pytest.raises(vfixtures.SweepError, match=r"pip install vfixtures\[ray\]"):
        vfixtures.sweep(PHANTOM, {"k_d": [0.2]}, engine="ray", progress=False)


def test_numpy_values_and_arrays_are_accepted_as_value_lists() -> None:
    r = vfixtures.sweep(
        PHANTOM,
        {"k_d": np.array([0.2]), "subject": np.arange(1)},
        modes=["hands_on"],
        subjects=1,
        settings={"time_limit_s": 0.5},
        workers=1,
        progress=False,
    ).raise_on_failure()
    assert r.grid == {"k_d": [0.2], "subject": [0]}
    assert type(r.grid["k_d"][0]) is float
