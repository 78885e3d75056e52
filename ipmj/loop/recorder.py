"""The Python engine's tick: checks the measured state, evaluates the controller once, records
the run, and assembles the ``Run`` (shared with the native engine).

``Recorder.tick`` is what ``ipmj.loop.simulation`` calls once per control tick: the true state is checked
for a fall or a non-finite value, the controller gets the measured state (``ipmj.plant.sensors``),
its output must be a real number, and the applied force is the command plus the disturbance,
saturated at the force limit.
"""

from __future__ import annotations

import math
import numbers
import traceback

import numpy as np

from ipmj.controllers.base import Controller
from ipmj.loop.record import Run
from ipmj.plant.sensors import SensorModel
from ipmj.loop.stops import angle_beyond, cart_beyond, nonfinite_force, nonfinite_state

__all__ = ["Recorder", "assemble_run", "as_force", "check_limits"]


def as_force(value: object) -> float | None:
    """A controller's output as a float, or None if it is not a real number: ``bool`` and
    ``str`` are refused (``float(True)`` and ``float("0.5")`` would pass silently)."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        return None
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "iuf":
        return float(value)
    return None


def check_limits(*, angle_limit: float, track_limit: float, force_limit: float) -> None:
    """``ValueError`` unless each limit is a positive number (``inf``: none); NaN would switch
    fall detection or saturation off silently, a negative force limit would push on every tick."""
    for name, value, unit in (("angle_limit", angle_limit, "rad"), ("track_limit", track_limit, "m"),
                              ("force_limit", force_limit, "N")):
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real) or not value > 0:
            raise ValueError(f"{name} must be a positive number of {unit} (inf for none), got {value!r}")


class Recorder:
    """Evaluates the controller once per tick and records the run.

    Samples go into Python lists (a list append costs less than a numpy row write at 1 kHz)
    and become arrays once, in ``finish``.
    """

    def __init__(
        self,
        controller: Controller,
        times: np.ndarray,
        reference: np.ndarray,
        disturbance: np.ndarray,
        *,
        angle_limit: float,
        track_limit: float,
        force_limit: float,
        sensors: SensorModel | None = None,
        noise: np.ndarray | None = None,
    ) -> None:
        self.controller = controller
        self.sensors = sensors if sensors is not None and sensors.active else None
        self.noise = noise
        self.measured: list[list[float]] = []
        self.times = times
        self.reference = reference
        self.dist = disturbance
        self._t = times.tolist()
        self._r = reference.tolist()
        self._d = disturbance.tolist()
        self.rows: list[tuple[float, float, float, float]] = []
        self.commanded: list[float] = []
        self.applied: list[float] = []
        self.names = tuple(controller.signal_names)
        self.internals: list[tuple[float, ...]] = []
        self.buf = np.zeros(4)  # the measured state handed to the controller
        self.angle_limit = angle_limit
        self.track_limit = track_limit
        self.force_limit = force_limit
        self._saturates = math.isfinite(force_limit)
        self.k = 0
        self.stop: tuple[str, str, float] | None = None
        self.error: BaseException | None = None

    @property
    def count(self) -> int:
        return len(self.rows)

    def tick(self, theta: float, theta_dot: float, x: float, x_dot: float) -> float | None:
        """Record tick ``k`` and return the force to apply, or None if the run ends here."""
        seen = self.observe(theta, theta_dot, x, x_dot)
        if seen is None:
            return None
        k = self.k
        t = self._t[k]
        buf = self.buf
        if seen is not self.rows[k]:
            buf[:] = seen
        else:
            buf[0] = theta
            buf[1] = theta_dot
            buf[2] = x
            buf[3] = x_dot
        controller = self.controller
        try:
            out = controller(t, buf, self._r[k])
            u = out if out.__class__ is float else as_force(out)  # one comparison when all is well
            if self.names:
                self.internals.append(tuple(controller.signals()))
        except Exception as exc:  # noqa: BLE001 - kept on the Run and re-raisable
            self.error = exc
            tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
            self.stop = ("error", f"controller raised {tb}", t)
            return None
        return self.act(out, u)

    def observe(self, theta: float, theta_dot: float, x: float, x_dot: float):
        """The first half of a tick: record the true state of tick ``k`` and what the sensors
        measure of it, and check it (a fall, a non-finite value). Returns what the controller
        sees (the measured row, or the true one: the recorded tuple itself), or None if the run
        ends here (``stop`` set). ``ipmj.envs`` calls it, then ``act``, with an agent between."""
        k = self.k
        row = (theta, theta_dot, x, x_dot)
        self.rows.append(row)
        sensors = self.sensors
        seen = row
        if sensors is not None:  # what the controller sees; the checks below use the true state
            seen = sensors.measure(self.rows, k, self.noise)
            self.measured.append(seen)
        if not math.isfinite(theta + theta_dot + x + x_dot):
            self.stop = ("diverged", nonfinite_state([theta, theta_dot, x, x_dot]), self._t[k])
            return None
        if abs(theta) > self.angle_limit:
            self.stop = ("fell", angle_beyond(theta, self.angle_limit), self._t[k])
            return None
        if abs(x) > self.track_limit:
            self.stop = ("fell", cart_beyond(x, self.track_limit), self._t[k])
            return None
        return seen

    def act(self, out: object, u: float | None = None) -> float | None:
        """The second half of a tick: the controller's output ``out`` (``u``: it as a float, if
        already converted) must be a finite real number of newtons; the applied force is it
        plus the tick's disturbance, saturated at the force limit. Returns that force, or None
        if the run ends here (``stop`` set)."""
        k = self.k
        if u is None:
            u = out if out.__class__ is float else as_force(out)
        if u is None:
            self.stop = ("error", f"controller returned {out!r} ({type(out).__name__}), not a real number of newtons",
                         self._t[k])
            return None
        if not math.isfinite(u):
            self.stop = ("error", nonfinite_force(u), self._t[k])
            return None
        self.commanded.append(u)
        applied = u + self._d[k]
        if self._saturates:
            lim = self.force_limit
            applied = lim if applied > lim else (-lim if applied < -lim else applied)
        self.applied.append(applied)
        self.k = k + 1
        return applied

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(state, commanded, applied, internals)`` over the recorded ticks; the sample at
        which a run ended has no force: NaN, never a made-up number."""
        n = self.count

        def column(values: list, width: int | None = None) -> np.ndarray:
            shape = (n,) if width is None else (n, width)
            out = np.full(shape, np.nan)
            if values:
                out[: len(values)] = values
            return out

        state = np.array(self.rows, dtype=float).reshape(n, 4)
        return state, column(self.commanded), column(self.applied), column(self.internals, len(self.names))

    def measured_state(self) -> np.ndarray | None:
        """(count, 4) what the controller saw, or None if it saw the true state."""
        return None if self.sensors is None else np.array(self.measured, dtype=float).reshape(self.count, 4)

    def finish(self, final_state: np.ndarray, end_time: float, metadata: dict, model_xml) -> Run:
        state, commanded, applied, internals = self.arrays()
        # Ended at a tick: the state there is the final one (the plant may have been
        # stepped once more before the loop could stop).
        at_tick = self.stop is not None and self.k < self.count
        return assemble_run(self.times, self.reference, self.dist, state, commanded, applied, internals, self.names,
                         self.stop, end_time, state[-1] if at_tick else final_state, metadata, model_xml,
                         self.error, self.measured_state())


def assemble_run(times, reference, disturbance, state, commanded, applied, internals, names, stop, end_time,
              final_state, metadata, model_xml, error, measured=None) -> Run:
    """The ``Run`` of arrays recorded over ``len(state)`` ticks; ``stop`` is ``(status,
    reason, time)`` or None for a completed run."""
    n = len(state)
    status, reason, t_end = stop if stop else ("completed", "", end_time)
    return Run(
        time=times[:n].copy(),
        state=state,
        reference=reference[:n].copy(),
        force_commanded=commanded,
        force_applied=applied,
        disturbance=disturbance[:n].copy(),
        internals=internals,
        internal_names=names,
        status=status,
        reason=reason,
        end_time=float(t_end),
        final_state=np.asarray(final_state, dtype=float).copy(),
        metadata=metadata,
        model_xml_source=model_xml,
        error=error,
        measured=measured,
    )
