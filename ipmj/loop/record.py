"""``Run``: one closed-loop run sampled at the control ticks (what both engines return), and
``compare_runs``: whether two runs are one run (what ``ipmj replay`` checks a re-simulation
against its log).

Re-exported by ``ipmj.loop.simulation``, so ``from ipmj.loop.simulation import Run`` keeps working.

The comparison: every recorded array is compared value by value (the times, the states, the
reference, the forces, each internal signal by name, the final state), and so is the end
time; a NaN equals a NaN only where both sides hold one, so a NaN on one side only is a
difference (``inf``, and counted). The length, the status, the reason and the internal
signals' names must be equal.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ipmj.plant.parameters import CartPoleParams

__all__ = ["Run", "RunError", "STATUSES", "STATE_NAMES", "STATE_UNITS", "ARRAYS", "Comparison", "compare_runs",
           "difference"]

#: Names and units of the state columns, in the paper's order.
STATE_NAMES = ("theta", "theta_dot", "x", "x_dot")
STATE_UNITS = ("rad", "rad/s", "m", "m/s")
#: Possible run statuses.
STATUSES = ("completed", "fell", "diverged", "error")


class RunError(RuntimeError):
    """Raised by ``Run.raise_for_status`` for a run that ended in ``error`` or ``diverged``."""


@dataclasses.dataclass(eq=False)
class Run:
    """One closed-loop run, sampled at the control ticks.

    Sample ``k`` holds the tick at ``time[k]``: the measured state, the reference, and the
    forces held over ``[time[k], time[k] + control_period)``. A run that ended at a tick
    before the controller was evaluated has NaN forces in its last sample.

    Attributes:
        time: (N,) s.
        state: (N, 4) ``[theta, theta_dot, x, x_dot]`` (rad, rad/s, m, m/s).
        reference: (N,) the task's reference (m or m/s).
        force_commanded: (N,) the controller's force, N.
        force_applied: (N,) the force on the cart (commanded + disturbance, saturated), N.
        disturbance: (N,) N.
        internals: (N, K) the controller's internal signals, named by ``internal_names``.
        internal_names: K names.
        status: one of ``STATUSES``.
        reason: why the run ended (empty for ``completed``).
        end_time: simulated time at which it ended, s.
        final_state: (4,) state at ``end_time`` (after the last tick for a completed run).
        metadata: JSON-friendly description (plant, controller, task, condition, seed...).
        model_xml_source: the MJCF actually simulated (after parametric edits), or the
            parameters to build it from on first access of ``model_xml``; None if none.
        error: the controller's exception, if one ended the run (not serialised).
        measured: (N, 4) the state the controller saw (``ipmj.plant.sensors``), or None where it
            saw the true state; ``measured_state`` is either.
    """

    time: np.ndarray
    state: np.ndarray
    reference: np.ndarray
    force_commanded: np.ndarray
    force_applied: np.ndarray
    disturbance: np.ndarray
    internals: np.ndarray
    internal_names: tuple[str, ...]
    status: str
    reason: str
    end_time: float
    final_state: np.ndarray
    metadata: dict[str, Any] = dataclasses.field(default_factory=dict)
    model_xml_source: str | CartPoleParams | None = None
    error: BaseException | None = None
    measured: np.ndarray | None = None

    ARRAY_FIELDS = (
        "time", "state", "reference", "force_commanded", "force_applied", "disturbance",
        "internals", "final_state", "measured_state",
    )

    @property
    def measured_state(self) -> np.ndarray:
        """(N, 4) what the controller saw: ``measured``, or ``state`` without a sensor model."""
        return self.state if self.measured is None else self.measured

    def __len__(self) -> int:
        return len(self.time)

    @property
    def model_xml(self) -> str | None:
        """The MJCF actually simulated, or None (analytic runs). Built on first use from the
        plant's parameters (an MJCF rewrite, so the run itself does not pay for it)."""
        src = self.model_xml_source
        if isinstance(src, CartPoleParams):
            from ipmj.plant.mjcf import build_xml

            self.model_xml_source = src = build_xml(src)
        return src

    def signal(self, name: str) -> np.ndarray:
        """A column by name: a state name, ``reference``, a force, or an internal signal."""
        if name in STATE_NAMES:
            return self.state[:, STATE_NAMES.index(name)]
        if name in self.internal_names:
            return self.internals[:, self.internal_names.index(name)]
        if name in ("reference", "force_commanded", "force_applied", "disturbance", "time"):
            return getattr(self, name)
        raise KeyError(f"no signal {name!r}; have {', '.join(STATE_NAMES + self.internal_names)}")

    def raise_for_status(self) -> "Run":
        """Raise ``RunError`` (chained to the controller's exception) for error/diverged."""
        if self.status in ("error", "diverged"):
            raise RunError(f"run {self.status} at t = {self.end_time:.3f} s: {self.reason}") from self.error
        return self

    def equals(self, other: "Run") -> bool:
        """Bit-for-bit equality of every array, the status, reason, names and metadata."""
        if not isinstance(other, Run):
            return False
        for f in self.ARRAY_FIELDS:
            a, b = getattr(self, f), getattr(other, f)
            if a.shape != b.shape or not np.array_equal(a, b, equal_nan=True):
                return False
        return (
            self.internal_names == other.internal_names
            and self.status == other.status
            and self.reason == other.reason
            and self.end_time == other.end_time
            and self.metadata == other.metadata
            and self.model_xml == other.model_xml
        )


# --- whether two runs are one run ----------------------------------------------------------

#: The per-tick arrays compared (besides each internal signal), in the order they are reported.
ARRAYS = ("time", "state", "measured_state", "reference", "force_commanded", "force_applied", "disturbance")


def difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``|a - b|`` value by value: 0 where equal (NaN and NaN, or the same infinity), ``inf``
    where only one side is NaN; a single ``inf`` where the shapes differ."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return np.array([np.inf])
    with np.errstate(invalid="ignore"):
        d = np.where((a == b) | (np.isnan(a) & np.isnan(b)), 0.0, np.abs(a - b))
    return np.where(np.isnan(d), np.inf, d)  # NaN on one side only


def _one_sided_nans(a: np.ndarray, b: np.ndarray) -> int:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return int((np.isnan(a) ^ np.isnan(b)).sum()) if a.shape == b.shape else 0


@dataclasses.dataclass(frozen=True)
class Comparison:
    """How a run differs from the one it should equal.

    Attributes:
        largest: what was compared (``ARRAYS``, ``internals``, ``end_time``, ``final_state``) ->
            the largest difference over the ticks both runs have (``inf``: a NaN on one side
            only, or arrays of different shapes).
        one_sided_nans: the same keys -> how many values are NaN on one side only.
        mismatches: what differs besides values, one line each (length, status, reason,
            internal signals' names).
    """

    largest: dict[str, float]
    one_sided_nans: dict[str, int]
    mismatches: tuple[str, ...]

    @property
    def worst(self) -> float:
        """The largest of ``largest``."""
        return max(self.largest.values(), default=0.0)

    @property
    def equal(self) -> bool:
        """No difference at all: every value, the length, status, reason and names."""
        return not self.mismatches and self.worst == 0.0


def compare_runs(expected: Run, actual: Run) -> Comparison:
    """How ``actual`` (a re-simulation) differs from ``expected`` (the log's run)."""
    n = min(len(expected), len(actual))
    pairs: dict[str, tuple[np.ndarray, np.ndarray]] = {
        name: (getattr(expected, name)[:n], getattr(actual, name)[:n]) for name in ARRAYS}
    mismatches = []
    if len(expected) != len(actual):
        mismatches.append(f"length: {len(actual)} samples, logged {len(expected)}")
    if actual.status != expected.status:
        mismatches.append(f"status: {actual.status}, logged {expected.status}")
    if actual.reason != expected.reason:
        mismatches.append(f"reason: {actual.reason!r}, logged {expected.reason!r}")
    if tuple(actual.internal_names) != tuple(expected.internal_names):
        mismatches.append(f"internal signals: {', '.join(actual.internal_names) or 'none'}, "
                          f"logged {', '.join(expected.internal_names) or 'none'}")
    common = [k for k in expected.internal_names if k in actual.internal_names]
    pairs["internals"] = (
        np.stack([expected.internals[:n, expected.internal_names.index(k)] for k in common], axis=-1)
        if common else np.zeros((n, 0)),
        np.stack([actual.internals[:n, actual.internal_names.index(k)] for k in common], axis=-1)
        if common else np.zeros((n, 0)))
    pairs["end_time"] = (np.float64(expected.end_time), np.float64(actual.end_time))
    pairs["final_state"] = (expected.final_state, actual.final_state)
    largest = {name: float(difference(a, b).max(initial=0.0)) for name, (a, b) in pairs.items()}
    nans = {name: _one_sided_nans(a, b) for name, (a, b) in pairs.items()}
    return Comparison(largest, nans, tuple(mismatches))
