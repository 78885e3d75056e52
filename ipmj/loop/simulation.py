"""Closed-loop runs at 1 kHz: a plant, a controller, a reference, a disturbance.

``simulate`` runs the MuJoCo plant with the controller evaluated from inside MuJoCo's control
callback; ``simulate_analytic`` runs the same protocol on the analytic model (a plain RK4
loop). Both return a ``Run`` (``ipmj.loop.record``).

Two engines run ``simulate``, with the same rules and the same results:

- ``native`` (the default): the controller's compiled twin (``ipmj.loop.native``) is MuJoCo's
  native control callback and the run is stepped in C, ``mj_step(model, data, nstep)`` in
  large batches: every run costs about what the bare physics costs. Every controller class
  of ``ipmj.controllers`` has a twin (``ipmj.loop.native.lower.supports``); its arithmetic is the
  Python class's, operation for operation, and the runs are equal bit for bit.
- ``python``: the controller object itself, called from a Python callback. It is the plain
  engine the native engine is tested against, and the engine of any other controller:
  ``engine="native"`` falls back to it with a ``PythonEngineFallback`` warning, once per
  controller class (and, silently, for a reference that is not finite everywhere).

How the callback behaves (docs/design.md), in both engines:

- MuJoCo calls ``mjcb_control`` at every ``mj_forward`` and at each of RK4's four stages. The
  first callback of the first physics step of each control tick evaluates the controller on
  the state at the tick and writes the force into ``ctrl``; every other call leaves ``ctrl``
  as it is (zero-order hold). So the controller runs exactly once per tick however often
  MuJoCo calls back.
- ``mujoco.set_mjcb_control`` is process-wide: ``ipmj.loop.callbacks.control_callback`` routes
  each call to the handler of that ``MjData`` (others go to the callback that was there
  before) and restores the previous callback on every exit path.
- MuJoCo's automatic reset is disabled by ``CartPolePlant``; a non-finite state ends the run
  as ``diverged``, a non-finite force or a controller exception as ``error``, a pendulum past
  the angle limit or a cart past the track limit as ``fell``. Every sample up to the end is
  kept.
- Every tick is accounted for: a run that went through without a stop but whose callback
  evaluated fewer ticks than the run has (the callback was removed or replaced mid-run, by a
  controller or anything else calling ``mujoco.set_mjcb_control``) ends as ``error``.
- A controller's sample times (``sample_times()``: one per loop; a plug-in's, where it
  declares them, or its ``control_period``) must equal the run's control period: a law built
  for 1 ms and run at 2 ms would integrate at half speed. ``check_sample_times`` refuses the
  run, in one line, before it starts.

``simulate_batch`` runs many runs stepped together in one MuJoCo model: each is what
``simulate`` returns for it on a plant of its parameters (the same ``Run``, bit for bit:
``tests/test_batch.py``), but the runs that can share a model go on the copies of one
``ipmj.loop.native.batch.BatchPlant`` and are stepped by one ``mj_step`` per physics step. MuJoCo's
per-step cost of this small model is mostly fixed, so a batch costs a fraction of its runs one
at a time (``benchmarks/bench_batch.py`` measures it); the tuner's candidates run this way
(``ipmj.tuning.cost.evaluate_batch``). Runs share a batch when they run natively (a compiled
twin, a finite reference) with the same number of ticks, steps per tick and gravity, and
without dry friction (a constraint: MuJoCo's solver iterates on a model's constraints
together, so a batch would change its iterations); any other run, and every run of a batch
in which MuJoCo raised a warning (warnings are per ``mjData``: a warning of one copy would be
seen by all), runs alone through ``simulate``.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np

from ipmj.loop.callbacks import control_callback
from ipmj.controllers.base import Controller
from ipmj.plant.disturbances import NoDisturbance
from ipmj.plant.equations import rk4_step, wrap_angle
from ipmj.plant.parameters import CartPoleParams, check_configuration
from ipmj.plant.mjcf import CartPolePlant, shared_plant
from ipmj.plant.sensors import SensorModel
from ipmj.loop.stops import angle_beyond, cart_beyond, nonfinite_force, nonfinite_state
from ipmj.loop.recorder import Recorder, assemble_run, check_limits
from ipmj.loop.record import STATE_NAMES, STATE_UNITS, STATUSES, Run, RunError

__all__ = [
    "Run",
    "RunError",
    "STATUSES",
    "STATE_NAMES",
    "STATE_UNITS",
    "ENGINES",
    "check_limits",
    "PythonEngineFallback",
    "has_twin",
    "simulate",
    "simulate_analytic",
    "RunSpec",
    "simulate_batch",
    "control_callback",
    "ticks_per_step",
    "check_sample_times",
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


def check_sample_times(controller: object, control_period: float) -> None:
    """``ValueError`` (one line) unless every sample time ``controller`` declares equals
    ``control_period`` (s): its ``sample_times()`` (ipmj's controllers: one per loop), else a
    numeric ``control_period`` attribute (a plug-in's); one that declares neither is not checked."""
    declared = getattr(controller, "sample_times", None)
    if callable(declared):
        times = tuple(declared())
    else:
        period = getattr(controller, "control_period", None)
        times = (period,) if isinstance(period, (int, float)) and not isinstance(period, bool) else ()
    for dt in times:
        if not (isinstance(dt, (int, float, np.floating)) and abs(float(dt) - control_period)
                <= 1e-9 * control_period):
            name = getattr(controller, "name", type(controller).__name__)
            raise ValueError(f"controller {name!r} has sample time {dt!r} s but the run's control period is "
                             f"{control_period!r} s: build the controller with control_period={control_period!r} "
                             f"(ipmj.gains.build.build_controller(..., sample_time={control_period!r}))")


def _unaccounted(count: int, times: np.ndarray) -> tuple[str, str, float] | None:
    """The ``error`` stop (at the first tick not evaluated) of a run that went through without
    a stop but whose callback evaluated ``count`` of its ``len(times)`` ticks; None where it
    evaluated every one."""
    n = len(times)
    if count >= n:
        return None
    return ("error", f"the control callback ran {count} of {n} ticks (was it replaced?)", float(times[count]))


# --- the tick machinery of the Python engine (and the analytic plant) ---------------------


def _prepare(controller, reference, disturbance, duration, control_period, seed, rng, *, known: bool = False,
             sensors: SensorModel | None = None):
    # A controller with a compiled twin is one of ipmj's own: no need for the (slow) check
    # of the runtime protocol.
    if not known and not isinstance(controller, Controller):
        raise TypeError(f"controller must implement the Controller protocol, got {type(controller).__name__}")
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be positive and finite, got {duration!r}")
    disturbance = disturbance or NoDisturbance()
    if rng is None:
        # Seeding a generator costs about two physics steps: a run that draws nothing from it
        # does without (a seed other than a plain one is still handed to numpy to be checked).
        if not (_draws_nothing(disturbance, sensors) and (seed is None or (type(seed) is int and seed >= 0))):
            rng = np.random.default_rng(seed)
    elif seed is not None:
        raise ValueError("give either seed or rng, not both")
    n = int(round(duration / control_period))
    times = np.arange(n) * control_period
    ref = reference.sample(times) if hasattr(reference, "sample") else np.array([reference(t) for t in times], float)
    dist = disturbance.sample(times, rng)
    noise = sensors.sample_noise(rng, n) if sensors is not None else None  # after: same disturbance
    return times, np.asarray(ref, dtype=float), np.asarray(dist, dtype=float), noise


def _draws_nothing(disturbance, sensors: SensorModel | None) -> bool:
    """Whether a run of ``disturbance`` (not None) and ``sensors`` draws nothing from its
    generator: no disturbance, and no sensor noise."""
    return type(disturbance) is NoDisturbance and (
        sensors is None or (type(sensors) is SensorModel and not any(sensors.noise_std)))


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


def has_twin(controller: object) -> bool:
    """Whether ``controller`` runs natively; warns (once per class) where it does not."""
    from ipmj.loop.native.lower import supports

    if supports(controller):
        return True
    cls = type(controller)
    if cls not in _fallen_back and isinstance(controller, Controller):
        _fallen_back.add(cls)
        warnings.warn(f"{cls.__module__}.{cls.__qualname__} has no compiled twin in ipmj.loop.native: "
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
                noise, control_period):
    """The native engine: ``_native_outcome``'s ``(stop, arrays, measured, at_tick)``."""
    from ipmj.loop.native.engine import NativeLoop, compile_note
    from ipmj.loop.native.lower import lower

    compile_note()
    loop = NativeLoop(plant, lower(controller, control_period=control_period), ref, dist, steps_per_tick=steps,
                      angle_limit=angle_limit,
                      track_limit=track_limit, force_limit=force_limit, sensors=sensors, noise=noise)
    with loop:
        res = loop.run()
    return _native_outcome(res, times, angle_limit, track_limit)


def _native_outcome(res, times, angle_limit, track_limit):
    """A ``NativeResult`` as ``(stop or None, (state, commanded, applied, internals), measured,
    at_tick)``: ``at_tick``, the run ended at a tick (its last record is the final state). A
    run without a stop must have evaluated every tick, once (else an ``error`` stop, not at a
    tick: ``_unaccounted``)."""
    from ipmj.loop.native import layout

    arrays = (res.state, res.commanded, res.applied, res.internals)
    if res.stop == layout.STOP_NONE:
        stop = _unaccounted(min(res.count, res.evaluations), times)
        if stop is None and res.evaluations != res.count:
            stop = ("error", f"the control callback evaluated the controller {res.evaluations} times in "
                             f"{res.count} ticks", float(times[-1]))
        return stop, arrays, res.measured, False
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
    return stop, arrays, res.measured, True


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
        reference: an object with ``sample(times)`` (``ipmj.problem.tasks.Step``) or a callable.
        duration: s; the run has ``round(duration / control_period)`` ticks.
        disturbance: an ``ipmj.plant.disturbances`` object, added to the commanded force.
        seed: a seed for the run's one ``numpy.random.Generator`` (or give ``rng``).
        rng: the run's randomness: one ``numpy.random.Generator``.
        control_period: s, an integer multiple of the plant's timestep (default 1 ms).
        angle_limit: |theta| (rad) beyond which the run ``fell``.
        track_limit: |x| (m) beyond which the run ``fell``.
        force_limit: saturation of the applied force, N (default: none). The plant's own
            limit (``plant.params.force_limit``, MuJoCo's ``ctrlrange``) applies too: the
            force written into ``ctrl`` and recorded in ``Run.force_applied`` is clamped to
            the smaller of the two, which is what MuJoCo's clamp of ``ctrl`` would apply.
        metadata: extra entries for ``Run.metadata``.
        engine: ``native`` (default; falls back to ``python`` for a controller without a
            compiled twin) or ``python`` (module docstring). Both give the same ``Run``.
        sensors: what the controller sees (``ipmj.plant.sensors.SensorModel``; default: the true
            state); ``Run.measured_state`` records it.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {', '.join(ENGINES)}; got {engine!r}")
    steps = ticks_per_step(control_period, plant.timestep)
    check_limits(angle_limit=angle_limit, track_limit=track_limit, force_limit=force_limit)
    check_sample_times(controller, control_period)
    # The recorded force is the force the plant applies: clamped like MuJoCo clamps ctrl.
    force_limit = min(force_limit, plant.params.force_limit)
    sensors = sensors if sensors is not None and sensors.active else None
    native = engine == "native" and has_twin(controller)
    times, ref, dist, noise = _prepare(controller, reference, disturbance, duration, control_period, seed, rng,
                                       known=native, sensors=sensors)
    native = native and bool(np.isfinite(ref).all())  # the adaptive PID's check stays in Python
    controller.reset()
    plant.reset(initial_state)
    names = tuple(controller.signal_names)
    warnings_before = plant.warning_counts()
    error = None
    if native:
        stop, arrays, measured, at_tick = _run_native(plant, controller, times, ref, dist, steps,
                                                      angle_limit=angle_limit, track_limit=track_limit,
                                                      force_limit=force_limit, sensors=sensors, noise=noise,
                                                      control_period=control_period)
    else:
        rec = Recorder(controller, times, ref, dist, angle_limit=angle_limit, track_limit=track_limit,
                        force_limit=force_limit, sensors=sensors, noise=noise)
        _run_python(plant, rec, steps)
        stop, arrays, error, measured = rec.stop, rec.arrays(), rec.error, rec.measured_state()
        at_tick = stop is not None and rec.k < rec.count
        if stop is None:  # went through: every tick must have been evaluated
            stop = _unaccounted(rec.count, times)
    warned = {k: v - warnings_before.get(k, 0) for k, v in plant.warning_counts().items()}
    warned = {k: v for k, v in warned.items() if v}
    return _finish(controller, reference, disturbance, duration, control_period, seed, metadata, sensors,
                   plant.params, plant.configuration, plant.integrator, plant.timestep, plant.state,
                   float(plant.data.time), warned, times, ref, dist, arrays, names, stop, at_tick, error, measured)


def _finish(controller, reference, disturbance, duration, control_period, seed, metadata, sensors, params,
            configuration, integrator, timestep, read_state, data_time, warned, times, ref, dist, arrays, names, stop,
            at_tick, error, measured) -> Run:
    """The ``Run`` of a MuJoCo run once stepped: the final checks, the metadata, the records
    (``read_state()``: the plant's state now, paper order)."""
    n = len(times)
    state = None
    if stop is None:
        # The state after the last tick: check it like any other.
        state = read_state()
        if not np.isfinite(state).all():
            stop = ("diverged", nonfinite_state(state.tolist()), n * control_period)
    if warned and stop is None:
        stop = ("diverged", f"MuJoCo warnings {warned}", data_time)
    md = _metadata(controller, reference, disturbance, duration, control_period, seed, params,
                   configuration, {"plant": "mujoco", "integrator": integrator,
                                   "timestep_s": timestep, "mujoco_warnings": warned,
                                   **({"sensors": sensors.describe()} if sensors else {}), **(metadata or {})})
    final_state = arrays[0][-1] if at_tick else read_state() if state is None else state  # (copied)
    return assemble_run(times, ref, dist, *arrays, names, stop, n * control_period, final_state, md, params, error,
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
    check_sample_times(controller, control_period)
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


#: Fewest runs worth a batch model.
MIN_BATCH = 2


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run of ``simulate_batch``: the plant's parameters and ``simulate``'s arguments
    (same meanings and units; the plant's configuration is the batch's)."""

    params: CartPoleParams
    controller: Controller
    reference: Any
    duration: float
    disturbance: Any = None
    seed: int | None = None
    control_period: float = 0.001
    initial_state: np.ndarray | None = None
    angle_limit: float = math.pi / 2
    track_limit: float = math.inf
    force_limit: float = math.inf
    metadata: dict | None = None
    sensors: SensorModel | None = None


def _alone(spec: RunSpec, configuration: str) -> Run:
    plant = shared_plant(configuration)
    plant.set_params(spec.params)
    return simulate(plant, spec.controller, reference=spec.reference, duration=spec.duration,
                    disturbance=spec.disturbance, seed=spec.seed, control_period=spec.control_period,
                    initial_state=spec.initial_state, angle_limit=spec.angle_limit, track_limit=spec.track_limit,
                    force_limit=spec.force_limit, metadata=spec.metadata, sensors=spec.sensors)


def simulate_batch(runs: Sequence[RunSpec], *, configuration: str) -> list[Run]:
    """Every run of ``runs`` on the MuJoCo cart-pole of ``configuration`` (``upright`` or
    ``hanging``), in order: the ``Run`` that ``simulate`` gives for it (module docstring)."""
    check_configuration(configuration)
    out: list[Run | None] = [None] * len(runs)
    groups: dict[tuple, list[int]] = {}
    timestep = shared_plant(configuration).timestep
    for i, spec in enumerate(runs):
        if not isinstance(spec, RunSpec):
            raise TypeError(f"runs[{i}] must be a RunSpec, got {type(spec).__name__}")
        check_sample_times(spec.controller, spec.control_period)
        # Dry friction is a constraint, and MuJoCo's solver iterates on all of a model's
        # constraints together: a run with it would not be its own run in a batch.
        if spec.params.cart_coulomb == 0.0 and has_twin(spec.controller):
            n = int(round(spec.duration / spec.control_period))
            key = (n, ticks_per_step(spec.control_period, timestep), spec.params.g)
            groups.setdefault(key, []).append(i)
    for (_n, steps, _g), members in groups.items():
        if len(members) >= MIN_BATCH:
            runs_out = _batch([runs[i] for i in members], configuration, steps)
            if runs_out is not None:
                for i, run in zip(members, runs_out):
                    out[i] = run
    for i, spec in enumerate(runs):
        if out[i] is None:
            out[i] = _alone(spec, configuration)
    return out  # type: ignore[return-value]


def _batch(specs: list[RunSpec], configuration: str, steps: int) -> list[Run] | None:
    """The runs of ``specs`` on one batch plant, or None where they must run alone."""
    from ipmj.loop.native.batch import NativeBatch, batch_plant
    from ipmj.loop.native.engine import RunContext, compile_note
    from ipmj.loop.native.lower import lower

    prepared = []
    for spec in specs:
        check_limits(angle_limit=spec.angle_limit, track_limit=spec.track_limit, force_limit=spec.force_limit)
        sensors = spec.sensors if spec.sensors is not None and spec.sensors.active else None
        times, ref, dist, noise = _prepare(spec.controller, spec.reference, spec.disturbance, spec.duration,
                                           spec.control_period, spec.seed, None, known=True, sensors=sensors)
        if not np.all(np.isfinite(ref)):
            return None  # the adaptive PID's check of the reference stays in Python: simulate's path
        prepared.append((spec, sensors, times, ref, dist, noise))
    compile_note()
    plant = batch_plant(len(specs), configuration)
    plant.set_params([spec.params for spec in specs])
    plant.reset([spec.initial_state for spec in specs])
    contexts = []
    for j, (spec, sensors, times, ref, dist, noise) in enumerate(prepared):
        spec.controller.reset()
        ids = plant.ids[j]
        contexts.append(RunContext(plant.data, (ids["qpos_theta"], ids["qpos_x"], ids["dof_theta"], ids["dof_x"]),
                                   plant.offset, ids["motor"],
                                   lower(spec.controller, control_period=spec.control_period), ref, dist,
                                   steps_per_tick=steps, angle_limit=spec.angle_limit, track_limit=spec.track_limit,
                                   force_limit=min(spec.force_limit, spec.params.force_limit), sensors=sensors,
                                   noise=noise))
    with NativeBatch(plant, contexts, steps_per_tick=steps) as batch:
        results = batch.run()
    if plant.warning_counts():
        return None
    out = []
    for j, ((spec, sensors, times, ref, dist, _noise), res) in enumerate(zip(prepared, results)):
        stop, arrays, measured, at_tick = _native_outcome(res, times, spec.angle_limit, spec.track_limit)
        out.append(_finish(spec.controller, spec.reference, spec.disturbance, spec.duration, spec.control_period,
                           spec.seed, spec.metadata, sensors, spec.params, configuration, plant.integrator,
                           plant.timestep, lambda j=j: plant.state(j), float(plant.data.time), {}, times, ref, dist,
                           arrays, tuple(spec.controller.signal_names), stop, at_tick, None, measured))
    return out
