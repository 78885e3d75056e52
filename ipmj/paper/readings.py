"""Readings of the paper: where its text allows more than one controller, each choice by name.

The paper is ambiguous in places where the choice can decide a verdict (issue 14, item 5).
ipmj builds one reading by default (``as-built``, what the code has always done: runs under
it are bit-identical to runs before readings existed); each other reading changes exactly one
thing, and the reproduction runs it beside the default and says whether a verdict changes
(``ipmj.experiments.readings_section``). A reading is part of a scenario (``Scenario.reading``), so
its runs have their own keys, file stems and log metadata, and ``replay`` repeats them.

``as-built``
    Table II's Position row alone on the position task (VI.A); the normalised MIT rule
    (``ipmj.controllers.mrac``, ``normalised=True``).
``table2-velocity-loop``
    Table II prints a Position and a Velocity PID under one caption, "PID constants cart's
    position control". Read as one controller: on the position task the Position row acts on
    the cart position (reference: the step) and the Velocity row on the cart speed (reference
    0), the two outputs summed (``ipmj.controllers.pid.LoopSum``, as Fig. 4 sums its loops).
    Fig. 3 ("PID control of cart's position") is not in the transcribed text, so nothing
    there says cascade; the velocity reference is 0 because the derivative of a step
    reference is 0 after the step (a zero-mean impulse at t = 0 the loop never sees at 1 kHz),
    and summing is the structure the paper draws for its other two-loop controller. Why it
    matters: with the Position row alone the hanging loop is unstable at low frequency (there
    the cart and bob move as one mass, ``(M+m) x'' = F``, and the PID closes
    ``(M+m) s^3 + Kd s^2 + Kp s + Ki``: Routh needs ``Kp Kd > (M+m) Ki``, and
    ``0.6 x 10 = 6 < 1.4 x 16 = 22.4``); the velocity loop adds ``Kp_v`` to the ``s^2``
    coefficient and ``Ki_v`` to the ``s`` one (``20 x 9.5 = 190 > 1.409 x 16``): stable.
    Applies to every family built from Table II's rows (pid, mrac, fuzzy, hybrid: each gets
    its family's loop on each row), with the ``paper`` gain set, on the position task.
``mit-unnormalised``
    Equations (13)-(19) print the plain MIT rule, ``d theta / dt = -gamma e_m y_m``, with no
    normaliser; ipmj's default divides by ``alpha + y_m^2 + phi^2``. This reading runs the
    rule as printed, with the same adaptation gains (the paper gives none; ipmj's
    ``MRAC_ADAPTATION``, read in the unnormalised rule's units 1/(s unit^2)). For the
    paper's 0.3 m (m/s) steps the normaliser is about 0.19 at rest on the step, so the
    printed rule adapts about 5 times slower there (and up to 100 times slower for small
    signals). Applies to the families with an adaptive part (mrac, hybrid), ``paper`` gains.

Readings apply to the ``paper`` gain set only: they are readings of the paper's numbers. The
``tuned`` gains are the optimum of ipmj's own tuning under the as-built controllers; the same
numbers under another structure or update law would be a detuned set, not a reading.

This module is plain data (no import of the rest of ipmj): ``ipmj.gains.sets`` (the velocity
loop's gains) and ``ipmj.gains.build`` (the MIT rule's normaliser) read it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from types import MappingProxyType

__all__ = ["DEFAULT_READING", "READINGS", "Reading", "reading", "check_reading"]

#: The reading every scenario has unless it names another: what ipmj has always built.
DEFAULT_READING = "as-built"


@dataclasses.dataclass(frozen=True)
class Reading:
    """One reading of the paper.

    Attributes:
        name: its name (a key of ``READINGS``).
        changes: one line: what it changes against ``as-built``.
        velocity_loop: on the position task, Table II's Velocity row on the cart speed
            (reference 0), summed with the Position row's loop.
        normalised_mit_rule: the adaptive PIDs use the normalised MIT rule
            (``AdaptivePID(normalised=...)``).
        families: the controller families it applies to (all, for ``as-built``).
        tasks: the tasks it applies to (all, for ``as-built``).
        gains: the gain sets it applies to; empty: every gain set.
        tables: roman ids of the paper's tables whose runs it can change.
    """

    name: str
    changes: str
    velocity_loop: bool = False
    normalised_mit_rule: bool = True
    families: tuple[str, ...] = ("hybrid", "lqr", "pid", "mrac", "fuzzy")
    tasks: tuple[str, ...] = ("position", "velocity", "balance")
    gains: tuple[str, ...] = ()
    tables: tuple[str, ...] = ()

    def problem(self, *, controller: str, task: str, gains: str | None = None) -> str | None:
        """Why this reading does not apply to a run of ``controller`` on ``task`` with
        ``gains`` (None: not checked), as one sentence; None where it applies."""
        what = (f"reading {self.name!r} applies to {', '.join(self.families)} on the "
                f"{'/'.join(self.tasks)} task with {'/'.join(self.gains) or 'any'} gains")
        if controller not in self.families:
            return f"{what}; got controller {controller!r}"
        if task not in self.tasks:
            return f"{what}; got task {task!r}"
        if gains is not None and self.gains and gains not in self.gains:
            return f"{what}; got gains {gains!r}"
        return None

    def applies(self, *, controller: str, task: str, gains: str | None = None) -> bool:
        """Whether ``problem`` finds nothing."""
        return self.problem(controller=controller, task=task, gains=gains) is None


_ALL_TABLES = ("IV", "V", "VI", "VII", "VIII", "IX", "X", "XI", "XII", "XIII", "XIV", "XV")

#: The readings by name, the default first (module docstring for each one's why).
READINGS: Mapping[str, Reading] = MappingProxyType({r.name: r for r in (
    Reading(DEFAULT_READING,
            "none: Table II's Position row alone on the position task; the normalised MIT rule"),
    Reading("table2-velocity-loop",
            "position task: Table II's Velocity row on the cart speed (reference 0) summed with "
            "the Position row's loop on the cart position",
            velocity_loop=True, families=("pid", "mrac", "fuzzy", "hybrid"), tasks=("position",),
            gains=("paper",), tables=("IV", "VI", "VIII")),
    Reading("mit-unnormalised",
            "the MIT rule of eqs. (13)-(19) as printed, without the normaliser alpha + y_m^2 + phi^2 "
            "(same adaptation gains)",
            normalised_mit_rule=False, families=("mrac", "hybrid"), gains=("paper",), tables=_ALL_TABLES),
)})


def reading(name: str) -> Reading:
    """The reading called ``name``; ``ValueError`` listing the choices otherwise."""
    try:
        return READINGS[name]
    except (KeyError, TypeError):
        raise ValueError(f"reading must be one of {', '.join(READINGS)}; got {name!r}") from None


def check_reading(name: str, *, controller: str, task: str, gains: str | None = None) -> str:
    """``name`` if that reading exists and applies to the run (``Reading.problem``), else
    ``ValueError`` saying why."""
    problem = reading(name).problem(controller=controller, task=task, gains=gains)
    if problem is not None:
        raise ValueError(problem)
    return name
