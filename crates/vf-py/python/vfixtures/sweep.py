"""Parameter sweeps of the simulated experiment (being written)."""

from __future__ import annotations

from typing import Any

__all__ = ["SweepResult", "sweep"]


class SweepResult:
    """Placeholder until the sweep lands."""


def sweep(*args: Any, **kwargs: Any) -> SweepResult:
    raise NotImplementedError("sweep is being written")
