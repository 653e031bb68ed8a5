"""vfixtures: virtual fixtures for surgical robots, from Python.

The constrained robot control of Li and Taylor (ICRA 2005: spatial motion
constraints generated from the patient's anatomy, for sinus surgery), implemented in
Rust and exposed here:

* :class:`Scene` — a scene file (robot URDF, tool, anatomy meshes, reference path,
  registration): kinematics batched over ``(N, dof)`` arrays, the tool's contact
  pairs and distances to every mesh, the :class:`Path`;
* :func:`register` — fiducial registration with FRE and TRE;
* :class:`Controller` — one constrained control step (paper eq. 3-11) per call;
* :func:`run_experiment`, :func:`run_trial` — the paper's experiment in simulation,
  as pandas DataFrames; :func:`sweep` — parameter grids on local processes or Ray;
* :class:`Client` — a shared-memory client of the daemon ``vfd``;
* :class:`Recording` — a ``vfd`` recording (MCAP) as DataFrames.

Frames and units: the robot frame (the URDF base), metres, radians, seconds; poses
are 4x4 homogeneous matrices. Arrays are float64; every error is a
:class:`VfError`.

>>> import numpy as np, vfixtures
>>> scene = vfixtures.Scene.load(vfixtures.bundled_scene("nasal_phantom"))
>>> scene.fk(scene.home_q).shape, scene.fk(np.tile(scene.home_q, (10, 1))).shape
((4, 4), (10, 4, 4))
>>> ctl = vfixtures.Controller(scene)
>>> r = ctl.step(scene.home_q, force=[0.0, 0.0, 1.0])
>>> r.dq.shape == (scene.dof,), r.state
(True, 'ENABLED')
"""

from __future__ import annotations

import os
import pathlib

from . import errors
from ._native import (
    MAX_DOF,
    Client,
    Contacts,
    Controller,
    Distances,
    Path,
    Projection,
    Registration,
    Scene,
    State,
    StepResult,
    __version__,
    daemon_status,
    expected_fre_rms,
    expected_tre_rms,
    register,
)
from .errors import (
    ControllerError,
    DaemonError,
    DaemonNotRunning,
    DaemonTimeout,
    LeaseHeld,
    MissingFileError,
    NonFiniteError,
    RangeError,
    RecordingError,
    RegistrationError,
    RequestRejected,
    SceneError,
    SettingError,
    ShapeError,
    SimulationError,
    SweepError,
    VfError,
)
from .recording import Recording
from .sim import MODES, TRIALS_COLUMNS, Experiment, Trial, run_experiment, run_trial, setting_names
from .sweep import SweepResult, sweep

__all__ = [
    "MAX_DOF",
    "MODES",
    "TRIALS_COLUMNS",
    "Client",
    "Contacts",
    "Controller",
    "ControllerError",
    "DaemonError",
    "DaemonNotRunning",
    "DaemonTimeout",
    "Distances",
    "Experiment",
    "LeaseHeld",
    "MissingFileError",
    "NonFiniteError",
    "Path",
    "Projection",
    "RangeError",
    "Recording",
    "RecordingError",
    "Registration",
    "RegistrationError",
    "RequestRejected",
    "Scene",
    "SceneError",
    "SettingError",
    "ShapeError",
    "SimulationError",
    "State",
    "StepResult",
    "SweepError",
    "SweepResult",
    "Trial",
    "VfError",
    "__version__",
    "bundled_scene",
    "daemon_status",
    "errors",
    "expected_fre_rms",
    "expected_tre_rms",
    "register",
    "run_experiment",
    "run_trial",
    "scene_file",
    "setting_names",
    "sweep",
]


def bundled_scene(name: str = "nasal_phantom") -> pathlib.Path:
    """The path of a scene of the project's ``assets/scenes`` (``nasal_phantom``,
    ``trident``), found from ``VF_ASSETS`` or from the working directory and its
    parents (the wheel does not carry the assets: they are the project's files).

    Raises MissingFileError when it is not found.
    """
    candidates = []
    env = os.environ.get("VF_ASSETS")
    if env:
        candidates.append(pathlib.Path(env) / "scenes" / f"{name}.toml")
    here = pathlib.Path.cwd().resolve()
    for d in (here, *here.parents):
        candidates.append(d / "assets" / "scenes" / f"{name}.toml")
    for c in candidates:
        if c.is_file():
            return c
    raise MissingFileError(
        f"scene {name!r}: no assets/scenes/{name}.toml in VF_ASSETS, the working "
        f"directory or its parents (set VF_ASSETS to the project's assets folder)",
        f"assets/scenes/{name}.toml",
    )


def scene_file(name_or_path: "str | os.PathLike[str]") -> pathlib.Path:
    """A scene file given as a path (returned resolved), or as the name of a bundled
    scene (found as :func:`bundled_scene` finds it).

    Raises MissingFileError when a name is not found.
    """
    p = pathlib.Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p.resolve()
    return bundled_scene(str(name_or_path)).resolve()
