"""Settings of a whole job: one value (``JobSettings``) handed to every worker, not a run's name.

A run's identity (``ipmj.runs.scenario.Scenario``) says what is simulated. A job setting says
how a whole job judges what it simulates: the settling band (``band``, the paper's 2% by
default) applies to every run of ``ipmj run``, ``tune``, ``bound``, ``sweep`` and
``reproduce`` alike, and changes no simulation. ``use(settings)`` makes ``settings`` the
process's ``current()`` within a block; the backends (``ipmj.runs.backends``) hand the
current value to each worker task, so that a worker judges as its parent does.

Also here: ``environment_variable``, one variable set within a block (the files a job reads
still travel that way: ``ipmj.gains.sets.gains_file``, ``ipmj.plant.files.plant_file``), and no
OpenGL for the workers (``ipmj.cli.gl.gl_off``).

The bottom floor: it imports nothing of ipmj.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from collections.abc import Iterator
from typing import Any

__all__ = ["SETTLING_BAND", "JobSettings", "check_band", "current", "use", "run_with", "environment_variable"]

#: The settling band, a fraction of the step (or of a regulated output's largest excursion):
#: the paper's 2%. Every index, bound and tuning cost reads it from a task or a job's settings.
SETTLING_BAND = 0.02


def check_band(band: Any) -> float:
    """``band`` as a float if it is a fraction above 0 and at most 0.5; ``ValueError`` naming
    it otherwise (a band of half the step or more cannot tell a settled response from a moving one)."""
    if isinstance(band, bool) or not isinstance(band, (int, float)) or not 0.0 < band <= 0.5:
        raise ValueError(f"band must be a fraction above 0 and at most 0.5 (0.02 is 2%), got {band!r}")
    return float(band)


@dataclasses.dataclass(frozen=True)
class JobSettings:
    """What a whole job shares.

    Attributes:
        band: the settling band, a fraction (``SETTLING_BAND``, 2%, by default).
    """

    band: float = SETTLING_BAND

    def __post_init__(self) -> None:
        object.__setattr__(self, "band", check_band(self.band))

    def describe(self) -> dict[str, Any]:
        """The settings not at their defaults (what a job's record adds)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if getattr(self, f.name) != f.default}


_current = JobSettings()


def current() -> JobSettings:
    """The settings of the job this process works for (``JobSettings()`` outside any)."""
    return _current


@contextlib.contextmanager
def use(settings: JobSettings) -> Iterator[JobSettings]:
    """``settings`` as ``current()`` within the block; the earlier ones afterwards."""
    global _current
    if not isinstance(settings, JobSettings):
        raise TypeError(f"settings must be a JobSettings, got {type(settings).__name__}")
    saved, _current = _current, settings
    try:
        yield settings
    finally:
        _current = saved


def run_with(settings: JobSettings, fn, *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)`` under ``settings``: how a worker runs its parent's task."""
    with use(settings):
        return fn(*args, **kwargs)


@contextlib.contextmanager
def environment_variable(name: str, value: str) -> Iterator[None]:
    """``os.environ[name] = value`` within the block; afterwards its earlier value, or unset."""
    saved = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = saved
