"""Closed-loop runs at 1 kHz: a plant, a controller, a reference, a disturbance.

``simulate`` runs the MuJoCo plant with the controller evaluated from inside MuJoCo's control
callback; ``simulate_analytic`` runs the same protocol on the analytic model (a plain RK4
loop). Both return a ``Run`` (``ipmj.run``).

Two engines run ``simulate``, with the same rules and the same results:

- ``native`` (the default): the controller's compiled twin (``ipmj.native``) is MuJoCo's
  native control callback and the run is stepped in C, ``mj_step(model, data, nstep)`` in
  large batches: every run costs about what the bare physics costs. Every controller class
  of ``ipmj.controllers`` has a twin (``ipmj.native.lower.supports``); its arithmetic is the
  Python class's, operation for operation, and the runs are equal bit for bit.
- ``python``: the controller object itself, called from a Python callback. It is the
  reference the native engine is tested against, and the engine of any other controller:
  ``engine="native"`` falls back to it with a ``PythonEngineFallback`` warning, once per
  controller class (and, silently, for a reference that is not finite everywhere).

How the callback behaves (docs/design.md), in both engines:

- MuJoCo calls ``mjcb_control`` at every ``mj_forward`` and at each of RK4's four stages. The
  first callback of the first physics step of each control tick evaluates the controller on
  the state at the tick and writes the force into ``ctrl``; every other call leaves ``ctrl``
  as it is (zero-order hold). So the controller runs exactly once per tick however often
  MuJoCo calls back.
- ``mujoco.set_mjcb_control`` is process-wide: ``ipmj.callbacks.control_callback`` routes
  each call to the handler of that ``MjData`` (others go to the callback that was there
  before) and restores the previous callback on every exit path.
- MuJoCo's automatic reset is disabled by ``CartPolePlant``; a non-finite state ends the run
  as ``diverged``, a non-finite force or a controller exception as ``error``, a pendulum past
  the angle limit or a cart past the track limit as ``fell``. Every sample up to the end is
  kept.
"""

from __future__ import annotations

import math
import warnings

import mujoco
import numpy as np

from ipmj.callbacks import control_callback
from ipmj.controllers.base import Controller
from ipmj.disturbances import NoDisturbance
from ipmj.dynamics import rk4_step, wrap_angle
from ipmj.params import CartPoleParams, check_configuration
from ipmj.plant import CartPolePlant
from ipmj.sensors import SensorModel
from ipmj.stops import angle_beyond, cart_beyond, nonfinite_force, nonfinite_state
from ipmj.recorder import Recorder, assemble_run, check_limits
from ipmj.run import STATE_NAMES, STATE_UNITS, STATUSES, Run, RunError

__all__ = [
    "Run",
    "RunError",
    "STATUSES",
    "STATE_NAMES",
    "STATE_UNITS",
    "ENGINES",
    "check_limits",
    "PythonEngineFallback",
    "simulate",
    "simulate_analytic",
    "control_callback",
    "ticks_per_step",
]

_PI = math.pi
#: Engines of ``simulate`` (module docstring).
ENGINES = ("native", "python")


class PythonEngineFallback(UserWarning):
    """A controller without a compiled twin ran on the Python engine (issued once per class)."""


_fallen_back: set[type] = set()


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


# --- the tick machinery of the Python engine (and the analytic plant) ---------------------


def _prepare(controller, reference, disturbance, duration, control_period, seed, rng, *, known: bool = False,
             sensors: SensorModel | None = None):
    # A controller with a compiled twin is one of ipmj's own: no need for the (slow) check
    # of the runtime protocol.
    if not known and not isinstance(controller, Controller):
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
    noise = sensors.sample_noise(rng, n) if sensors is not None else None  # after: same disturbance
    return times, np.asarray(ref, dtype=float), np.asarray(dist, dtype=float), noise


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


def _has_twin(controller: object) -> bool:
    """Whether ``controller`` runs natively; warns (once per class) where it does not."""
    from ipmj.native.lower import supports

    if supports(controller):
        return True
    cls = type(controller)
    if cls not in _fallen_back and isinstance(controller, Controller):
        _fallen_back.add(cls)
        warnings.warn(f"{cls.__module__}.{cls.__qualname__} has no compiled twin in ipmj.native: "
                      "it runs on the Python engine", PythonEngineFallback, stacklevel=3)
    return False


def _run_python(plant, rec: Recorder, steps: int) -> None:
    model, data = plant.model, plant.data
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

    n = len(rec.times)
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


def _run_native(plant, controller, times, ref, dist, steps, *, angle_limit, track_limit, force_limit, sensors,
                noise):
    """The native engine: ``(stop or None, (state, commanded, applied, internals), measured)``."""
    from ipmj.native import layout
    from ipmj.native.engine import NativeLoop, compile_note
    from ipmj.native.lower import lower

    compile_note()
    loop = NativeLoop(plant, lower(controller), ref, dist, steps_per_tick=steps, angle_limit=angle_limit,
                      track_limit=track_limit, force_limit=force_limit, sensors=sensors, noise=noise)
    with loop:
        res = loop.run()
    stop = None
    if res.stop != layout.STOP_NONE:
        k = res.count - 1
        theta, theta_dot, x, x_dot = res.state[k].tolist()
        t = float(times[k])
        if res.stop == layout.STOP_NONFINITE_STATE:
            stop = ("diverged", nonfinite_state([theta, theta_dot, x, x_dot]), t)
        elif res.stop == layout.STOP_ANGLE:
            stop = ("fell", angle_beyond(theta, angle_limit), t)
        elif res.stop == layout.STOP_TRACK:
            stop = ("fell", cart_beyond(x, track_limit), t)
        else:
            stop = ("error", nonfinite_force(res.stop_force), t)
    return stop, (res.state, res.commanded, res.applied, res.internals), res.measured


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
    engine: str = "native",
    sensors: SensorModel | None = None,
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
        force_limit: saturation of the applied force, N (default: none). The plant's own
            limit (``plant.params.force_limit``, MuJoCo's ``ctrlrange``) applies too: the
            force written into ``ctrl`` and recorded in ``Run.force_applied`` is clamped to
            the smaller of the two, which is what MuJoCo's clamp of ``ctrl`` would apply.
        metadata: extra entries for ``Run.metadata``.
        engine: ``native`` (default; falls back to ``python`` for a controller without a
            compiled twin) or ``python`` (module docstring). Both give the same ``Run``.
        sensors: what the controller sees (``ipmj.sensors.SensorModel``; default: the true
            state); ``Run.measured_state`` records it.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {', '.join(ENGINES)}; got {engine!r}")
    steps = ticks_per_step(control_period, plant.timestep)
    check_limits(angle_limit=angle_limit, track_limit=track_limit, force_limit=force_limit)
    # The recorded force is the force the plant applies: clamped like MuJoCo clamps ctrl.
    force_limit = min(force_limit, plant.params.force_limit)
    sensors = sensors if sensors is not None and sensors.active else None
    native = engine == "native" and _has_twin(controller)
    times, ref, dist, noise = _prepare(controller, reference, disturbance, duration, control_period, seed, rng,
                                       known=native, sensors=sensors)
    native = native and bool(np.all(np.isfinite(ref)))  # the adaptive PID's check stays in Python
    controller.reset()
    plant.reset(initial_state)
    names = tuple(controller.signal_names)
    warnings_before = plant.warning_counts()
    error = None
    if native:
        stop, arrays, measured = _run_native(plant, controller, times, ref, dist, steps, angle_limit=angle_limit,
                                             track_limit=track_limit, force_limit=force_limit, sensors=sensors,
                                             noise=noise)
        at_tick = stop is not None
    else:
        rec = Recorder(controller, times, ref, dist, angle_limit=angle_limit, track_limit=track_limit,
                        force_limit=force_limit, sensors=sensors, noise=noise)
        _run_python(plant, rec, steps)
        stop, arrays, error, measured = rec.stop, rec.arrays(), rec.error, rec.measured_state()
        at_tick = stop is not None and rec.k < rec.count
    n = len(times)
    if stop is None:
        # The state after the last tick: check it like any other.
        state = plant.state()
        if not np.all(np.isfinite(state)):
            stop = ("diverged", nonfinite_state(state.tolist()), n * control_period)
    warned = {k: v - warnings_before.get(k, 0) for k, v in plant.warning_counts().items()}
    warned = {k: v for k, v in warned.items() if v}
    if warned and stop is None:
        stop = ("diverged", f"MuJoCo warnings {warned}", float(plant.data.time))
    md = _metadata(controller, reference, disturbance, duration, control_period, seed, plant.params,
                   plant.configuration, {"plant": "mujoco", "integrator": plant.integrator,
                                         "timestep_s": plant.timestep, "mujoco_warnings": warned,
                                         **({"sensors": sensors.describe()} if sensors else {}), **(metadata or {})})
    state = arrays[0]
    final_state = state[-1] if at_tick else plant.state()
    return assemble_run(times, ref, dist, *arrays, names, stop, n * control_period, final_state, md, plant.params, error,
                     measured)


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
    sensors: SensorModel | None = None,
) -> Run:
    """The protocol of ``simulate`` on the analytic Lagrange model, integrated by RK4 with
    ``timestep`` (s) and the force held over each control tick. Same arguments (the
    controller object itself runs: the Python engine); the recorded applied force is clamped
    to ``min(force_limit, params.force_limit)``, as in ``simulate``."""
    check_configuration(configuration)
    check_limits(angle_limit=angle_limit, track_limit=track_limit, force_limit=force_limit)
    force_limit = min(force_limit, params.force_limit)
    steps = ticks_per_step(control_period, timestep)
    times, ref, dist, noise = _prepare(controller, reference, disturbance, duration, control_period, seed, rng,
                                       sensors=sensors)
    controller.reset()
    sensors = sensors if sensors is not None and sensors.active else None
    rec = Recorder(controller, times, ref, dist, angle_limit=angle_limit, track_limit=track_limit,
                    force_limit=force_limit, sensors=sensors, noise=noise)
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
        rec.stop = ("diverged", nonfinite_state(final.tolist()), len(times) * control_period)
    md = _metadata(controller, reference, disturbance, duration, control_period, seed, params,
                   configuration, {"plant": "analytic", "integrator": "RK4", "timestep_s": timestep,
                                   **({"sensors": sensors.describe()} if sensors else {}), **(metadata or {})})
    return rec.finish(final, len(times) * control_period, md, None)
