"""The exceptions of :mod:`vfixtures`: one hierarchy under :class:`VfError`.

Each class also derives from the builtin exception a Python programmer would catch
for the same failure, so ``except ValueError`` or ``except FileNotFoundError`` keep
working. Messages name the argument, field, file or value that failed.

>>> import vfixtures
>>> try:
...     vfixtures.Scene.load("no/such/scene.toml")
... except vfixtures.MissingFileError as e:
...     print(type(e).__name__, isinstance(e, FileNotFoundError), e.filename)
MissingFileError True no/such/scene.toml
"""

from __future__ import annotations

import errno

__all__ = [
    "VfError",
    "ShapeError",
    "NonFiniteError",
    "RangeError",
    "MissingFileError",
    "SceneError",
    "SettingError",
    "RegistrationError",
    "ControllerError",
    "SimulationError",
    "RecordingError",
    "SweepError",
    "DaemonError",
    "DaemonNotRunning",
    "LeaseHeld",
    "RequestRejected",
    "DaemonTimeout",
]


class VfError(Exception):
    """Base class of every error raised by vfixtures."""


class ShapeError(VfError, ValueError):
    """An array argument has the wrong shape or dtype (the message names the
    argument and the expected shape)."""


class NonFiniteError(VfError, ValueError):
    """An argument holds a NaN or infinite value (the message names the entry)."""


class RangeError(VfError, ValueError):
    """An argument is outside its domain (a path parameter outside [0, 1], an
    unknown link name, a negative timeout)."""


class MissingFileError(VfError, FileNotFoundError):
    """A file does not exist; ``filename`` is the file."""

    def __init__(self, message: str, filename: str | None = None) -> None:
        super().__init__(errno.ENOENT, message, filename)

    def __str__(self) -> str:
        return str(self.strerror)


class SceneError(VfError):
    """A scene file, or a file it names, does not parse or validate."""


class SettingError(VfError, ValueError):
    """A setting has an unknown name or a value out of range."""


class RegistrationError(VfError, ValueError):
    """A registration cannot be computed (too few, mismatched or collinear points)."""


class ControllerError(VfError):
    """The controller cannot be built for a scene."""


class SimulationError(VfError):
    """A simulated trial or experiment could not run."""


class RecordingError(VfError):
    """A file is not a readable recording of this version."""


class SweepError(VfError):
    """A sweep could not run (bad grid, unknown engine); failed cells are reported
    in the result, not raised."""


class DaemonError(VfError):
    """A failure talking to the daemon ``vfd``."""


class DaemonNotRunning(DaemonError, ConnectionError):
    """No daemon serves the prefix, or the client lost it (it re-attaches on the
    next call once one is back)."""


class LeaseHeld(DaemonError):
    """Another client holds the command lease; ``holder`` is its client id."""

    holder: int


class RequestRejected(DaemonError):
    """The daemon refused a request; ``reason`` is its reject code's name."""

    reason: str


class DaemonTimeout(DaemonError, TimeoutError):
    """Nothing arrived from the daemon in time."""
