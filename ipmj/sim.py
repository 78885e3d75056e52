"""Closed-loop runs at 1 kHz: a plant, a controller, a reference, a disturbance.

``simulate`` runs the MuJoCo plant with the controller evaluated from inside MuJoCo's control
callback; ``simulate_analytic`` runs the same protocol on the analytic model (a plain RK4
loop). Both return a ``Run``.

How the callback behaves (design.md):

- MuJoCo calls ``mjcb_control`` at every ``mj_forward`` and at each of RK4's four stages. The
  loop marks the first physics step of each control tick as pending; the first callback of
  that step evaluates the controller on the state at the tick and writes the force into
  ``ctrl``; every other call leaves ``ctrl`` as it is (zero-order hold). So the controller
  runs exactly once per tick however often MuJoCo calls back.
- ``mujoco.set_mjcb_control`` is process-wide. ``control_callback`` installs one dispatcher
  that routes each call to the handler of that ``MjData`` (others go to the callback that was
  there before), and restores the previous callback on every exit path.
- MuJoCo's automatic reset is disabled by ``CartPolePlant``; a non-finite state ends the run
  as ``diverged``, a non-finite force or a controller exception as ``error``, a pendulum past
  the angle limit or a cart past the track limit as ``fell``. Every sample up to the end is
  kept.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import traceback
from collections.abc import Callable, Iterator
from typing import Any

import mujoco
import numpy as np

from ipmj.controllers.base import Controller
from ipmj.disturbances import NoDisturbance
from ipmj.dynamics import rk4_step, wrap_angle
from ipmj.params import CartPoleParams, check_configuration
from ipmj.plant import CartPolePlant

__all__ = [
    "Run",
    "STATUSES",
    "STATE_NAMES",
    "simulate",
    "simulate_analytic",
    "control_callback",
    "ticks_per_step",
]

#: Names and units of the state columns, in the paper's order.
STATE_NAMES = ("theta", "theta_dot", "x", "x_dot")
STATE_UNITS = ("rad", "rad/s", "m", "m/s")
_PI = math.pi
#: Possible run statuses.
STATUSES = ("completed", "fell", "diverged", "error")
#: Only for a run read back from a truncated log (``ipmj.log.read(..., allow_incomplete=True)``).
INCOMPLETE = "incomplete"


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

    ARRAY_FIELDS = (
        "time", "state", "reference", "force_commanded", "force_applied", "disturbance",
        "internals", "final_state",
    )

    def __len__(self) -> int:
        return len(self.time)

    @property
    def model_xml(self) -> str | None:
        """The MJCF actually simulated, or None (analytic runs). Built on first use from the
        plant's parameters (about 15 ms, so the run itself does not pay for it)."""
        src = self.model_xml_source
        if isinstance(src, CartPoleParams):
            from ipmj.plant import build_xml

            self.model_xml_source = src = build_xml(src)
        return src

    @property
    def ok(self) -> bool:
        return self.status == "completed"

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


def ticks_per_step(control_period: float, timestep: float) -> int:
    """Physics steps per control tick; ``ValueError`` unless the period is a whole multiple."""
    if not (math.isfinite(control_period) and control_period > 0):
        raise ValueError(f"control_period must be positive and finite, got {control_period!r}")
    n = round(control_period / timestep)
    if n < 1 or abs(n * timestep - control_period) > 1e-9 * control_period:
        raise ValueError(
            f"control_period {control_period!r} s is not an integer multiple of the timestep {timestep!r} s"
        )
    return n


# --- the process-wide callback ------------------------------------------------------------

_handlers: dict[int, tuple[mujoco.MjData, Callable]] = {}
_previous: list[Callable | None] = []


def _dispatch(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    entry = _handlers.get(id(data))
    if entry is not None and entry[0] is data:
        entry[1](model, data)
    elif _previous and _previous[0] is not None:
        _previous[0](model, data)


@contextlib.contextmanager
def control_callback(
    data: mujoco.MjData,
    handler: Callable[[mujoco.MjModel, mujoco.MjData], None],
    *,
    handler_checks_data: bool = False,
) -> Iterator[None]:
    """Route MuJoCo's control callback for ``data`` to ``handler`` inside the ``with`` block.

    The callback that was installed before is restored when the last handler leaves, on
    every exit path; calls for other ``MjData`` go to it meanwhile. Compiling a model while
    a callback is installed fails in MuJoCo, so build models before entering.

    Args:
        handler_checks_data: the handler itself ignores calls for any other ``MjData``. Then,
            when it is the only handler and there was no callback before, it is installed
            directly, without the dispatcher (saves about a microsecond per physics step).
    """
    key = id(data)
    if key in _handlers:
        raise RuntimeError("a control handler is already installed for this MjData")
    if not _handlers:
        _previous[:] = [mujoco.get_mjcb_control()]
    _handlers[key] = (data, handler)
    direct = handler_checks_data and len(_handlers) == 1 and _previous[0] is None
    mujoco.set_mjcb_control(handler if direct else _dispatch)
    try:
        yield
    finally:
        del _handlers[key]
        if not _handlers:
            mujoco.set_mjcb_control(_previous[0] if _previous else None)
            _previous.clear()
        else:
            mujoco.set_mjcb_control(_dispatch)


# --- the tick machinery shared by both plants --------------------------------------------


class _Recorder:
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
    ) -> None:
        self.controller = controller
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
        k = self.k
        t = self._t[k]
        self.rows.append((theta, theta_dot, x, x_dot))
        if not math.isfinite(theta + theta_dot + x + x_dot):
            self.stop = ("diverged", f"non-finite state {[theta, theta_dot, x, x_dot]}", t)
            return None
        if abs(theta) > self.angle_limit:
            self.stop = ("fell", f"pendulum angle {theta:.4g} rad beyond the limit of +-{self.angle_limit:.4g} rad", t)
            return None
        if abs(x) > self.track_limit:
            self.stop = ("fell", f"cart at x = {x:.4g} m beyond the track limit of +-{self.track_limit:.4g} m", t)
            return None
        buf = self.buf
        buf[0] = theta
        buf[1] = theta_dot
        buf[2] = x
        buf[3] = x_dot
        controller = self.controller
        try:
            u = float(controller(t, buf, self._r[k]))
            if self.names:
                self.internals.append(tuple(controller.signals()))
        except Exception as exc:  # noqa: BLE001 - kept on the Run and re-raisable
            self.error = exc
            tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
            self.stop = ("error", f"controller raised {tb}", t)
            return None
        if not math.isfinite(u):
            self.stop = ("error", f"controller returned a non-finite force {u!r}", t)
            return None
        self.commanded.append(u)
        applied = u + self._d[k]
        if self._saturates:
            lim = self.force_limit
            applied = lim if applied > lim else (-lim if applied < -lim else applied)
        self.applied.append(applied)
        self.k = k + 1
        return applied

    def finish(self, final_state: np.ndarray, end_time: float, metadata: dict, model_xml) -> Run:
        n = self.count
        status, reason, t_end = self.stop if self.stop else ("completed", "", end_time)
        if self.stop and self.k < n:
            # Ended at a tick: the state there is the final one (the plant may have been
            # stepped once more before the loop could stop).
            final_state = self.rows[-1]

        def column(values: list, width: int | None = None) -> np.ndarray:
            # The sample at which a run ended has no force: NaN, never a made-up number.
            shape = (n,) if width is None else (n, width)
            out = np.full(shape, np.nan)
            if values:
                out[: len(values)] = values
            return out

        return Run(
            time=self.times[:n].copy(),
            state=np.array(self.rows, dtype=float).reshape(n, 4),
            reference=self.reference[:n].copy(),
            force_commanded=column(self.commanded),
            force_applied=column(self.applied),
            disturbance=self.dist[:n].copy(),
            internals=column(self.internals, len(self.names)),
            internal_names=self.names,
            status=status,
            reason=reason,
            end_time=float(t_end),
            final_state=np.asarray(final_state, dtype=float).copy(),
            metadata=metadata,
            model_xml_source=model_xml,
            error=self.error,
        )


def _prepare(controller, reference, disturbance, duration, control_period, seed, rng):
    if not isinstance(controller, Controller):
        raise TypeError(f"controller must implement the Controller protocol, got {type(controller).__name__}")
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be positive and finite, got {duration!r}")
    if rng is None:
        rng = np.random.default_rng(seed)
    elif seed is not None:
        raise ValueError("give either seed or rng, not both")
    n = int(round(duration / control_period))
    times = np.arange(n) * control_period
    ref = reference.sample(times) if hasattr(reference, "sample") else np.array([reference(t) for t in times], float)
    dist = (disturbance or NoDisturbance()).sample(times, rng)
    return times, np.asarray(ref, dtype=float), np.asarray(dist, dtype=float)


def _metadata(controller, reference, disturbance, duration, control_period, seed, params, configuration, extra):
    describe = getattr(controller, "describe", None)
    md = {
        "controller": describe() if callable(describe) else {"name": getattr(controller, "name", "?")},
        "reference": reference.describe() if hasattr(reference, "describe") else repr(reference),
        "disturbance": (disturbance or NoDisturbance()).describe(),
        "duration_s": float(duration),
        "control_period_s": float(control_period),
        "seed": seed,
        "params": params.as_dict(),
        "configuration": configuration,
    }
    md.update(extra or {})
    return md


def simulate(
    plant: CartPolePlant,
    controller: Controller,
    *,
    reference,
    duration: float,
    disturbance=None,
    seed: int | None = None,
    rng: np.random.Generator | None = None,
    control_period: float = 0.001,
    initial_state: np.ndarray | None = None,
    angle_limit: float = math.pi / 2,
    track_limit: float = math.inf,
    force_limit: float = math.inf,
    metadata: dict | None = None,
) -> Run:
    """Run ``controller`` on the MuJoCo ``plant`` for ``duration`` seconds.

    Args:
        plant: a plant whose parameters and configuration are already set (conditions are
            in-place edits: ``plant.set_params``). Its data is reset to ``initial_state``
            (default: the configuration's equilibrium).
        controller: a ``Controller``; ``reset()`` is called first.
        reference: an object with ``sample(times)`` (``ipmj.references.Step``) or a callable.
        duration: s; the run has ``round(duration / control_period)`` ticks.
        disturbance: an ``ipmj.disturbances`` object, added to the commanded force.
        seed, rng: the run's randomness: one ``numpy.random.Generator`` (or a seed for one).
        control_period: s, an integer multiple of the plant's timestep (default 1 ms).
        angle_limit, track_limit: |theta| (rad) and |x| (m) beyond which the run ``fell``.
        force_limit: saturation of the applied force, N (default: none).
        metadata: extra entries for ``Run.metadata``.
    """
    steps = ticks_per_step(control_period, plant.timestep)
    times, ref, dist = _prepare(controller, reference, disturbance, duration, control_period, seed, rng)
    controller.reset()
    plant.reset(initial_state)
    model, data = plant.model, plant.data
    rec = _Recorder(controller, times, ref, dist, angle_limit=angle_limit, track_limit=track_limit,
                    force_limit=force_limit)
    qpos, qvel, ctrl = data.qpos, data.qvel, data.ctrl
    iq, ix, dq, dx = plant.qpos_theta, plant.qpos_x, plant.dof_theta, plant.dof_x
    offset = plant.offset
    tick = rec.tick
    pending = False
    stopped = False

    def handler(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        nonlocal pending, stopped
        if not pending or d is not data:
            return
        pending = False
        q = qpos.tolist()
        v = qvel.tolist()
        theta = q[iq] - offset
        if theta > _PI or theta <= -_PI:
            theta = wrap_angle(theta)
        force = tick(theta, v[dq], q[ix], v[dx])
        if force is None:
            stopped = True
        else:
            ctrl[0] = force

    warnings_before = plant.warning_counts()
    n = len(times)
    step = mujoco.mj_step
    with control_callback(data, handler, handler_checks_data=True):
        if steps == 1:
            for _k in range(n):
                pending = True
                step(model, data)
                if stopped:
                    break
        else:
            for _k in range(n):
                pending = True
                for _ in range(steps):
                    step(model, data)
                if stopped:
                    break
    if rec.stop is None:
        # The state after the last tick: check it like any other.
        state = plant.state()
        if not np.all(np.isfinite(state)):
            rec.stop = ("diverged", f"non-finite state {state.tolist()}", n * control_period)
    warnings = {k: v - warnings_before.get(k, 0) for k, v in plant.warning_counts().items()}
    warnings = {k: v for k, v in warnings.items() if v}
    if warnings and rec.stop is None:
        rec.stop = ("diverged", f"MuJoCo warnings {warnings}", float(data.time))
    md = _metadata(controller, reference, disturbance, duration, control_period, seed, plant.params,
                   plant.configuration, {"plant": "mujoco", "integrator": plant.integrator,
                                         "timestep_s": plant.timestep, "mujoco_warnings": warnings, **(metadata or {})})
    return rec.finish(plant.state(), n * control_period, md, plant.params)


def simulate_analytic(
    params: CartPoleParams,
    controller: Controller,
    *,
    configuration: str = "upright",
    reference,
    duration: float,
    disturbance=None,
    seed: int | None = None,
    rng: np.random.Generator | None = None,
    control_period: float = 0.001,
    timestep: float = 0.001,
    initial_state: np.ndarray | None = None,
    angle_limit: float = math.pi / 2,
    track_limit: float = math.inf,
    force_limit: float = math.inf,
    metadata: dict | None = None,
) -> Run:
    """The protocol of ``simulate`` on the analytic Lagrange model, integrated by RK4 with
    ``timestep`` (s) and the force held over each control tick. Same arguments."""
    check_configuration(configuration)
    steps = ticks_per_step(control_period, timestep)
    times, ref, dist = _prepare(controller, reference, disturbance, duration, control_period, seed, rng)
    controller.reset()
    rec = _Recorder(controller, times, ref, dist, angle_limit=angle_limit, track_limit=track_limit,
                    force_limit=force_limit)
    # Integrated unwrapped, like MuJoCo's hinge; the angle is wrapped only when measured.
    state = np.zeros(4) if initial_state is None else np.asarray(initial_state, dtype=float).copy()
    for _k in range(len(times)):
        force = rec.tick(wrap_angle(float(state[0])), float(state[1]), float(state[2]), float(state[3]))
        if force is None:
            break
        for _ in range(steps):
            state = rk4_step(state, force, timestep, params, configuration)
    final = state.copy()
    final[0] = wrap_angle(float(final[0]))
    if rec.stop is None and not np.all(np.isfinite(final)):
        rec.stop = ("diverged", f"non-finite state {final.tolist()}", len(times) * control_period)
    md = _metadata(controller, reference, disturbance, duration, control_period, seed, params,
                   configuration, {"plant": "analytic", "integrator": "RK4", "timestep_s": timestep, **(metadata or {})})
    return rec.finish(final, len(times) * control_period, md, None)
