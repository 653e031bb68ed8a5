"""Reading ``vfd run`` recordings (MCAP files) into pandas DataFrames and numpy arrays.

The tables are those of ``vfd export --csv`` (``docs/daemon.md``): ``cycles`` (one row
per control cycle), ``constraints`` (one row per contact pair per cycle) and
``events`` (changes of the clients' intent, the operating state and the safety code);
codes by name, lengths in metres, times in nanoseconds. Per-joint and per-axis values
are also given as 2-D arrays in :attr:`Recording.arrays`.
"""

from __future__ import annotations

import os
from typing import Dict, Union

import numpy as np
import pandas as pd

from . import _native

__all__ = ["Recording"]

#: Columns of ``cycles`` that are 2-D arrays: per joint or per axis.
_MATRIX_COLUMNS = {
    "input": ("input_x", "input_y", "input_z"),
    "force_tool_n": ("force_x", "force_y", "force_z"),
    "tip_position": ("tip_x", "tip_y", "tip_z"),
}
_JOINT_COLUMNS = ("q_measured", "q_setpoint", "dq")
_CATEGORIES = ("operating_state", "mode", "safety", "limiter", "hold", "solver")


class Recording:
    """A recording read whole into memory (the GIL released while reading).

    Attributes: ``cycles``, ``constraints``, ``events`` (DataFrames), ``arrays``
    (``q_measured``, ``q_setpoint``, ``dq`` of shape ``(cycles, dof)``, ``input``,
    ``force_tool_n``, ``tip_position`` of shape ``(cycles, 3)``), ``run_metadata``
    and ``scene_metadata`` (dicts of strings), ``complete`` (False for a file cut by
    a killed daemon: every record up to its last complete chunk is read).

    Raises MissingFileError for a missing file, RecordingError for a file that is
    not a recording of this version.
    """

    def __init__(self, path: Union[str, "os.PathLike[str]"]) -> None:
        self.path = os.fspath(path)
        raw = _native.read_recording(self.path)
        c = dict(raw["cycles"])
        self.arrays: Dict[str, np.ndarray] = {}
        for name in (*_MATRIX_COLUMNS, *_JOINT_COLUMNS):
            self.arrays[name] = np.asarray(c.pop(name))
        for name in _CATEGORIES:
            c[name] = pd.Categorical(c[name])
        cycles = pd.DataFrame(c)
        for name, cols in _MATRIX_COLUMNS.items():
            for j, col in enumerate(cols):
                cycles[col] = self.arrays[name][:, j]
        dof = self.arrays["q_measured"].shape[1]
        for j in range(dof):
            cycles[f"q{j}"] = self.arrays["q_measured"][:, j]
            cycles[f"setpoint{j}"] = self.arrays["q_setpoint"][:, j]
            cycles[f"dq{j}"] = self.arrays["dq"][:, j]
        self.cycles: pd.DataFrame = cycles
        self.constraints: pd.DataFrame = pd.DataFrame(raw["constraints"])
        self.events: pd.DataFrame = pd.DataFrame(raw["events"])
        self.run_metadata: Dict[str, str] = dict(raw["run_metadata"])
        self.scene_metadata: Dict[str, str] = dict(raw["scene_metadata"])
        self.complete: bool = bool(raw["complete"])

    def __len__(self) -> int:
        return len(self.cycles)

    @property
    def dof(self) -> int:
        """Number of joints."""
        return int(self.arrays["q_measured"].shape[1])

    @property
    def time_s(self) -> np.ndarray:
        """Each cycle's time since the first, s."""
        t = self.cycles["time_ns"].to_numpy(dtype=np.int64)
        return (t - t[0]) * 1e-9 if len(t) else np.zeros(0)

    def __repr__(self) -> str:
        return (
            f"Recording({self.path!r}, cycles={len(self.cycles)}, "
            f"constraints={len(self.constraints)}, complete={self.complete})"
        )
