"""Settings of a whole job: one value (``JobSettings``) handed to every worker, not a run's name.

A run's identity (``ipmj.runs.scenario.Scenario``) says what is simulated. A job setting says
what a whole job reads and how it judges: the settling band (``band``, the paper's 2% by
default, which changes no simulation), the tuned-gains file, a plug-in's gains file, the
folder of independent tunes, the plant file and the trajectory tracker's plans.
``use(settings)`` makes ``settings`` the process's ``current()`` within a block; the backends
(``ipmj.runs.backends``) hand the current value to each worker task, so that a worker reads
and judges as its parent does. Outside any block, ``current()`` is ``from_environment()``: the
variables of ``ENVIRONMENT`` a user may set, read where the job starts, never a carrier to
the workers.

The bottom floor: it imports nothing of ipmj.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from collections.abc import Iterator
from typing import Any

__all__ = ["SETTLING_BAND", "ENVIRONMENT", "JobSettings", "check_band", "current", "from_environment", "use",
           "using", "run_with"]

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
        tuned_gains: a tuned-gains file in place of ipmj's own (``--tuned-gains``); None: ipmj's.
        plugin_gains: a file of plug-in gains read before the tuned-gains file (``ipmj
            reproduce --gains``); None: none.
        tunes: a folder of ``tune_S.json`` files in place of ipmj's own; None: ipmj's.
        plant_file: a plant file every run is on in place of Table I (``--plant``); None: Table I.
        trajectory_plans: a file of the trajectory tracker's plans of your own, where new
            plans are written; None: ipmj's shipped plans and the bounds.
    """

    band: float = SETTLING_BAND
    tuned_gains: str | None = None
    plugin_gains: str | None = None
    tunes: str | None = None
    plant_file: str | None = None
    trajectory_plans: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "band", check_band(self.band))
        for name in ENVIRONMENT:
            value = getattr(self, name)
            if value is not None and not isinstance(value, str):
                object.__setattr__(self, name, os.fspath(value))

    def judging(self) -> dict[str, Any]:
        """How the job judges, where not the default (``{"band": 0.05}``; what a record adds)."""
        return {} if self.band == SETTLING_BAND else {"band": self.band}

    def replace(self, **changes: Any) -> "JobSettings":
        """A copy with ``changes`` (checked)."""
        return dataclasses.replace(self, **changes)


#: The environment variables a user may set, by the field each fills (read by
#: ``from_environment`` where a job starts).
ENVIRONMENT = {"tuned_gains": "IPMJ_TUNED_GAINS", "plugin_gains": "IPMJ_PLUGIN_GAINS", "tunes": "IPMJ_TUNES",
               "plant_file": "IPMJ_PLANT_FILE", "trajectory_plans": "IPMJ_TRAJECTORY_PLANS"}


def from_environment() -> JobSettings:
    """The settings the environment gives (``ENVIRONMENT``; an empty variable is unset)."""
    return JobSettings(**{name: os.environ.get(var) or None for name, var in ENVIRONMENT.items()})


_current: JobSettings | None = None


def current() -> JobSettings:
    """The settings of the job this process works for: those ``use`` set, else the
    environment's (``from_environment``)."""
    return from_environment() if _current is None else _current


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


@contextlib.contextmanager
def using(**changes: Any) -> Iterator[JobSettings]:
    """``current()`` with ``changes`` (``JobSettings`` fields) within the block."""
    with use(current().replace(**changes)) as settings:
        yield settings


def run_with(settings: JobSettings, fn, *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)`` under ``settings``: how a worker runs its parent's task."""
    with use(settings):
        return fn(*args, **kwargs)
