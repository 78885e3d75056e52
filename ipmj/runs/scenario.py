"""A scenario: which controller, gain set, task, condition and configuration a run has.

``run_scenario`` turns one into a ``Run`` on the MuJoCo plant: it takes the process's Table I
plant of the configuration (``ipmj.plant.mjcf.shared_plant``, compiled once), applies the
condition's parameter variation as an in-place edit, builds the controller (designed on the
nominal model, as the paper's are; built once per process and scenario, reset by every run),
with the scenario's plant options (damping, dry friction, force limit:
``ipmj.plant.parameters.CartPoleParams``) applied on top of the condition's parameters, and simulates
with the task's reference and limits and the condition's disturbance, seeded, on the native
engine by default. The scenario's reading of the paper (``ipmj.paper.readings``) reaches the gains
and the build. The scenario (its reading included) and the resolved gains go into the run's
metadata, so a log is enough to re-run it (``replay``).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import math
import threading
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

from ipmj.gains.build import build_controller
from ipmj.problem.conditions import condition as get_condition
from ipmj.gains import sets as gainsets
from ipmj.gains.sets import check_family, check_gain_set, check_tune, default_gain_set, resolve_gains
from ipmj.gains.plugins import is_plugin, load as load_plugin, spec_stem, versions as plugin_versions
from ipmj.plant.parameters import ACTUATOR_LIMIT, LATER_FIELDS, TABLE_I, CartPoleParams, check_configuration, field_values
from ipmj.plant.parameters import PLANT_OPTIONS as PARAMETER_OPTIONS, plant_option_fields
from ipmj.plant.mjcf import CartPolePlant, shared_plant
from ipmj.paper.readings import DEFAULT_READING, check_reading
from ipmj import settings as job_settings
from ipmj.problem.tasks import Task, check_task_configuration, task as get_task
from ipmj.plant.sensors import IDEAL, SensorModel, delay_ticks
from ipmj.loop.simulation import ENGINES, Run, has_twin, simulate

if TYPE_CHECKING:
    from ipmj.loop.simulation import RunSpec

__all__ = ["Scenario", "run_scenario", "scenario_run", "run_scenarios", "replay", "replay_controller", "check_plugins",
           "ENGINES", "PLANT_OPTIONS", "SENSOR_OPTIONS"]



@dataclasses.dataclass(frozen=True)
@plant_option_fields(after="duration")
class Scenario:
    """Attributes:
        controller: a family of ``ipmj.gains.sets.FAMILIES``, or a plug-in spec
            (``module.path:NAME`` or a registered name: ``ipmj.gains.plugins``).
        task: ``position``, ``velocity`` or ``balance``.
        condition: ``nominal``, ``disturbance``, ``mass_variation``, ``mass_length_variation``.
        configuration: ``upright`` or ``hanging``.
        gains: ``paper``, ``design`` (lqr only) or ``tuned``; for a plug-in ``default`` or
            ``tuned`` (``ipmj.gains.sets.PLUGIN_GAIN_SETS``). None (the default): ``tuned`` for a
            family, ``default`` for a plug-in.
        seed: seed of the run's random generator.
        duration: s; None for the task's default horizon.
        cart_damping, pivot_damping, cart_coulomb, rod_fraction, ...: the plant options, one
            float field each (``ipmj.plant.parameters.PLANT_OPTIONS``: unit, range, help),
            default 0.
        force_limit: largest force the motor applies, N (default ``ACTUATOR_LIMIT``, 20 N: the
            limit the tuned gains were tuned under and the reproduction runs with, so that a
            default run is the reproduction's; ``math.inf``: none).
        sensor_noise: (4,) standard deviation of the measurement noise per channel
            ``[theta rad, theta_dot rad/s, x m, x_dot m/s]`` (default zeros; a number: all four).
        quantization: (4,) measurement resolution per channel, same units (default zeros: none).
        delay: measurement delay, s, a whole number of control ticks (default 0).
        reading: a reading of the paper, ``ipmj.paper.readings.READINGS`` (default ``as-built``);
            one that does not apply to the controller, task and gains is a ``ValueError``.
        tune: which independent tune the ``tuned`` gains come from (``ipmj.gains.sets``: 0, the
            default, is the tuned-gains file; S >= 1 ``ipmj/tunes/tune_S.json``).
        reference: the task's reference signal (``ipmj.problem.tasks.reference_signal``):
            ``step`` (the default, the paper's), ``ramp`` (a constant-speed move to the step's
            value over 1 s, then a hold) or ``ramp:T`` (over T s).

    ``task_value`` is the run's task as a value: the named task with this reference and the
    job's settling band (``ipmj.settings.current``); everything below reads it, not the name.

    The plant options are checked as ``CartPoleParams`` checks them, the sensor options as
    ``ipmj.plant.sensors`` checks them; at their defaults a scenario, its ``as_dict``, its key and
    its stem are what they were before the options existed; so are they at the default reading
    and tune.
    """

    controller: str
    task: str
    condition: str = "nominal"
    configuration: str = "upright"
    gains: str | None = None
    seed: int = 0
    duration: float | None = None
    # Here: one float field per plant option (plant_option_fields).
    force_limit: float = ACTUATOR_LIMIT
    sensor_noise: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    quantization: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    delay: float = 0.0
    reading: str = DEFAULT_READING
    tune: int = 0
    reference: str = "step"

    def __post_init__(self) -> None:
        plugin = is_plugin(self.controller)
        if plugin:
            load_plugin(self.controller)  # PluginError (a ValueError), one line, if it cannot be used
        else:
            check_family(self.controller)
        if self.gains is None:
            object.__setattr__(self, "gains", default_gain_set(self.controller, task=self.task,
                                                               configuration=self.configuration))
        check_task_configuration(self.task, self.configuration)  # the swing-up runs upright only
        if not isinstance(self.reference, str):
            raise ValueError(f"reference must be a text (step, ramp, ramp:T), got {self.reference!r}")
        self.task_value  # ValueError (one line) for a reference the task cannot take
        get_condition(self.condition)
        check_configuration(self.configuration)
        check_gain_set(self.gains, self.controller)  # design exists only for lqr
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        if self.duration is not None and not (isinstance(self.duration, (int, float)) and 0 < self.duration < 1e6):
            raise ValueError(f"duration must be a positive number of seconds, got {self.duration!r}")
        checked = TABLE_I.replace(**self.plant_options)  # ValueError naming a bad option
        for name in PLANT_OPTIONS:
            object.__setattr__(self, name, getattr(checked, name) + 0.0)  # floats, and -0.0 is 0.0: one scenario
        model = SensorModel(self.sensor_noise, self.quantization, delay_ticks(self.delay, CONTROL_PERIOD))
        object.__setattr__(self, "sensor_noise", tuple(v + 0.0 for v in model.noise_std))
        object.__setattr__(self, "quantization", tuple(v + 0.0 for v in model.quantization))
        object.__setattr__(self, "delay", float(self.delay) + 0.0)
        if plugin and self.tune:
            raise ValueError(f"tunes are the paper's controllers' (ipmj/tunes/), not the plug-in "
                             f"{self.controller!r}'s; got tune {self.tune!r}")
        check_tune(self.tune, self.gains)
        if not plugin:
            check_reading(self.reading, controller=self.controller, task=self.task, gains=self.gains)
        elif self.reading != DEFAULT_READING:
            raise ValueError(f"a reading of the paper applies only to its controllers, not to the plug-in "
                             f"{self.controller!r}; got reading {self.reading!r}")

    @property
    def task_value(self) -> Task:
        """The run's task as a value: ``task``'s definition with ``reference`` and the job's band."""
        return get_task(self.task).with_options(reference=self.reference, band=job_settings.current().band)

    @property
    def sensor_model(self) -> SensorModel:
        """What the controller sees (``ipmj.plant.sensors``)."""
        if self.sensor_noise == self.quantization == SENSOR_OPTIONS["sensor_noise"] and self.delay == 0.0:
            return IDEAL  # the same (frozen) model, without re-checking its defaults every run
        return SensorModel(self.sensor_noise, self.quantization, delay_ticks(self.delay, CONTROL_PERIOD))

    @property
    def plant_options(self) -> dict[str, float]:
        """The plant options by name (``CartPoleParams`` fields), units as in the class doc."""
        return {name: getattr(self, name) for name in PLANT_OPTIONS}

    def as_dict(self) -> dict[str, Any]:
        """Every field by name, JSON-safe: an infinite ``force_limit`` is ``None``; the sensor
        options and the reading only where not at their defaults (as lists)."""
        out = field_values(self)
        if math.isinf(self.force_limit):
            out["force_limit"] = None
        for name, default in SENSOR_OPTIONS.items():  # only where set: older records stay as they were
            if out[name] == default:
                del out[name]
            elif isinstance(default, tuple):
                out[name] = list(out[name])
        for name, default in LATER_FIELDS.items():  # an option added later: only where set
            if out.get(name) == default:
                del out[name]
        if self.reading == DEFAULT_READING:
            del out["reading"]
        if self.tune == 0:
            del out["tune"]
        if self.reference == "step":
            del out["reference"]
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Scenario":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown scenario fields {sorted(unknown)}; allowed: {sorted(known)}")
        d = dict(d)
        # A record without a force limit predates the option (and the limit by default): no limit.
        if d.get("force_limit", None) is None:
            d["force_limit"] = math.inf
        return cls(**d)

    @property
    def horizon(self) -> float:
        """Length of the run, s: ``duration``, or the task's default horizon."""
        return float(self.duration) if self.duration is not None else self.task_value.duration

    @property
    def key(self) -> tuple:
        """``(task, condition, configuration, gains, controller, seed, horizon)``, followed by
        ``(name, value)`` for each plant and sensor option not at its default and for a reading
        not the default: what makes two runs the same run (a ``duration`` of None and the
        task's horizon are the same run)."""
        return (self.task, self.condition, self.configuration, self.gains, self.controller, self.seed,
                self.horizon, *self._changed_options())

    def _changed_options(self) -> tuple[tuple[str, Any], ...]:
        plant = [(name, value) for name, value in self.plant_options.items() if value != PLANT_OPTIONS[name]]
        sensors = [(name, getattr(self, name)) for name, default in SENSOR_OPTIONS.items()
                   if getattr(self, name) != default]
        reading = [("reading", self.reading)] if self.reading != DEFAULT_READING else []
        tune = [("tune", self.tune)] if self.tune else []
        reference = [("reference", self.reference)] if self.reference != "step" else []
        return tuple(plant + sensors + reading + tune + reference)

    @property
    def key_text(self) -> str:
        """``key`` as one string, ``task/condition/configuration/gains/controller/seed/horizon``
        and ``/name=value`` per plant option not at its default."""
        return "/".join(f"{k[0]}={k[1]!r}" if isinstance(k, tuple) else str(k) for k in self.key)

    @property
    def stem(self) -> str:
        """File stem of the run's log and results:
        ``{task}_{condition}_{configuration}_{gains}_{controller}_s{seed}``, with ``_d{horizon}``
        (s) appended when the horizon is not the task's default, then for each plant option not at its
        default its tag and value (``PlantOption.tag``: ``_cd{cart_damping}``, ``_rf{rod_fraction}``),
        ``_pd{pivot_damping}``, ``_cc{cart_coulomb}``, ``_fl{force_limit}`` for the plant options
        and ``_sn{sensor_noise}``, ``_q{quantization}``, ``_dl{delay}`` for the sensor options
        not at their defaults (four numbers joined by ``x``, or one where all four are equal),
        ``_{reading}`` for a reading not the default, ``_t{tune}`` for a tune other than 0 and ``_ramp``
        (``_ramp2``: ``ramp:2``) for a reference other than the step. A plug-in spec is written as
        ``ipmj.gains.plugins.spec_stem`` writes it. Distinct keys, distinct stems."""
        stem = f"{self.task}_{self.condition}_{self.configuration}_{self.gains}_{spec_stem(self.controller)}_s{self.seed}"
        if self.horizon != self.task_value.duration:
            stem += f"_d{_number(self.horizon)}"
        for name, value in self._changed_options():
            stem += f"_{value}" if name == "reading" else f"_t{value}" if name == "tune" else \
                f"_{value.replace(':', '')}" if name == "reference" else f"_{_STEM_TAGS[name]}{_numbers(value)}"
        return stem


#: The plant options a scenario may set, with a scenario's defaults: ``CartPoleParams``'s, but
#: the force limit, ``ACTUATOR_LIMIT`` (a default run is the reproduction's; ``math.inf``, no
#: limit, is then an option set, ``_flinf`` in a stem).
PLANT_OPTIONS: dict[str, float] = {**{o.name: o.default for o in PARAMETER_OPTIONS}, "force_limit": ACTUATOR_LIMIT}
#: The sensor options (``ipmj.plant.sensors``) with their defaults.
SENSOR_OPTIONS: dict[str, Any] = {"sensor_noise": (0.0,) * 4, "quantization": (0.0,) * 4, "delay": 0.0}
#: The control period of every scenario, s (the sensor delay is a whole number of them).
CONTROL_PERIOD = 0.001
_STEM_TAGS = {**{o.name: o.tag for o in PARAMETER_OPTIONS}, "force_limit": "fl",
              "sensor_noise": "sn", "quantization": "q", "delay": "dl"}


def _numbers(value) -> str:
    """``_number`` of a float, or of four joined by ``x`` (one where all are equal)."""
    if not isinstance(value, tuple):
        return _number(value)
    return _number(value[0]) if len(set(value)) == 1 else "x".join(_number(v) for v in value)


def _number(value: float) -> str:
    """The shortest text that reads back as the same float (``repr``), without a final ``.0``."""
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


_built = threading.local()


def _gains_and_controller(scenario: Scenario, design_params: CartPoleParams):
    """The scenario's gain set (a fresh copy) and its controller, built once per thread: they
    depend on the family, task, configuration, gain set and design parameters only (and on
    the source of the tuned gains and the tune, so that replacing them is seen)."""
    cache = getattr(_built, "cache", None)
    if cache is None:
        cache = _built.cache = {}
    key = (scenario.controller, scenario.task, scenario.configuration, scenario.gains, scenario.reading,
           scenario.force_limit, design_params, gainsets.tuned_gain_sets, gainsets.tuned_gains_path(), scenario.tune,
           gainsets.tune_file(scenario.tune))
    entry = cache.get(key)
    if entry is None:
        g = resolve_gains(scenario)
        entry = cache[key] = (g, build_controller(scenario.controller, g, task_name=scenario.task,
                                                  configuration=scenario.configuration, params=design_params,
                                                  reading=scenario.reading, force_limit=scenario.force_limit))
    return _copy_json(entry[0]), entry[1]


#: Controllers built from explicit gain data kept per thread (a sweep's worker runs the gains
#: handed to it: ``ipmj.sweep.run``); the oldest goes first.
EXPLICIT_BUILT = 32


def _controller_of(scenario: Scenario, g: dict[str, Any], design_params: CartPoleParams):
    """The controller of ``scenario`` with the explicit gain data ``g``, built once per thread
    per distinct data (by its JSON text; data that has none is built every time): an MPC's
    design costs more than a short run."""
    try:
        text = json.dumps(g, sort_keys=True)
    except (TypeError, ValueError):
        text = None
    key = (scenario.controller, scenario.task, scenario.configuration, scenario.reading, scenario.force_limit,
           design_params, text)
    cache = getattr(_built, "explicit", None)
    if cache is None:
        cache = _built.explicit = {}
    controller = cache.get(key) if text is not None else None
    if controller is None:
        controller = build_controller(scenario.controller, g, task_name=scenario.task,
                                      configuration=scenario.configuration, params=design_params,
                                      reading=scenario.reading, force_limit=scenario.force_limit)
        if text is not None:
            if len(cache) >= EXPLICIT_BUILT:
                del cache[next(iter(cache))]
            cache[key] = controller
    return controller


def _copy_json(value: Any, memo: dict[int, Any] | None = None) -> Any:
    """``copy.deepcopy(value)`` for JSON-like data (what a gain set's ``as_dict`` gives), at a
    fraction of its cost: dicts and lists are copied (a container met twice is copied once,
    as deepcopy does), strings, numbers, booleans and None are immutable and kept; anything
    else goes to ``copy.deepcopy``."""
    if type(value) in _IMMUTABLE:
        return value
    memo = {} if memo is None else memo
    if id(value) in memo:
        return memo[id(value)]
    # (Leaves are mostly numbers: tested here rather than by a call each.)
    if type(value) is dict:
        out = memo[id(value)] = {}
        for k, v in value.items():
            out[k if type(k) in _IMMUTABLE else _copy_json(k, memo)] = (
                v if type(v) in _IMMUTABLE else _copy_json(v, memo))
    elif type(value) is list:
        out = memo[id(value)] = []
        out.extend(v if type(v) in _IMMUTABLE else _copy_json(v, memo) for v in value)
    else:
        out = memo[id(value)] = copy.deepcopy(value)
    return out


_IMMUTABLE = frozenset({str, int, float, bool, type(None)})


def run_scenario(
    scenario: Scenario,
    *,
    gains: dict[str, Any] | None = None,
    plant: CartPolePlant | None = None,
    design_params: CartPoleParams = TABLE_I,
    engine: str = "native",
    params: Mapping[str, float] | None = None,
) -> Run:
    """Simulate ``scenario`` on MuJoCo.

    Args:
        scenario: what to run.
        gains: explicit gain data (overrides ``scenario.gains``; the tuner uses this).
        plant: a plant to use (its configuration must match); default: the process's
            (``ipmj.plant.mjcf.shared_plant``). Its parameters are edited in place to the condition's.
        design_params: parameters the controller is designed with (nominal Table I, without
            the scenario's plant options: the controllers are designed on the paper's model and
            meet damping, dry friction and a force limit as unmodelled plant behaviour).
        engine: ``native`` or ``python`` (``ipmj.loop.simulation.simulate``); the same ``Run`` either way.
        params: physical parameters of the plant the run meets, by ``CartPoleParams`` field
            (``M`` kg, ``m`` kg, ``l`` m, ``g`` m/s^2), in place of Table I's; the scenario's
            plant options and the condition's variation apply on top (``mass_variation`` then
            scales this ``M``). The controller stays designed on ``design_params``: a sweep
            (``ipmj.sweep``) varies the plant, not the design. Recorded in the metadata as
            ``plant_params`` (``replay`` reads it). None: Table I.
    """
    if plant is None:
        plant = shared_plant(scenario.configuration)
    elif plant.configuration != scenario.configuration:
        raise ValueError(f"plant is {plant.configuration}, scenario is {scenario.configuration}")
    spec = scenario_run(scenario, gains=gains, design_params=design_params, params=params)
    plant.set_params(spec.params)
    return simulate(
        plant, spec.controller, reference=spec.reference, duration=spec.duration,
        disturbance=spec.disturbance, seed=spec.seed, angle_limit=spec.angle_limit,
        track_limit=spec.track_limit, engine=engine, sensors=spec.sensors, metadata=spec.metadata,
        initial_state=spec.initial_state,
    )


def scenario_run(scenario: Scenario, *, gains: dict[str, Any] | None = None,
                 design_params: CartPoleParams = TABLE_I, params: Mapping[str, float] | None = None) -> RunSpec:
    """What ``run_scenario`` simulates, as an ``ipmj.loop.simulation.RunSpec`` (the plant's
    parameters, the controller, the reference, the condition's disturbance, the limits and
    the metadata): the arguments are ``run_scenario``'s. Raises what building the controller
    raises (``ValueError`` for gains its law refuses)."""
    from ipmj.loop.simulation import RunSpec

    cond = get_condition(scenario.condition)
    t = scenario.task_value
    if gains is None:
        g, controller = _gains_and_controller(scenario, design_params)
    else:
        g = gains
        controller = _controller_of(scenario, g, design_params)
    friction: dict[str, float] = {}
    from_file = None
    if params is None:  # a plant file's plant, inside ipmj.plant.files.plant_file
        from ipmj.plant.files import BODY, active_plant

        active = active_plant()
        if active is not None:
            body, name, path = active
            from_file = {"name": name, "path": path}
            params = {k: getattr(body, k) for k in BODY}
            # Its friction where the scenario gives none.
            friction = {o.name: getattr(body, o.name) for o in PARAMETER_OPTIONS
                        if not getattr(scenario, o.name) and getattr(body, o.name)}
    extra = {} if params is None else {"plant_params": {k: float(v) for k, v in params.items()}}
    if from_file is not None:
        extra["plant_file"] = from_file
    if is_plugin(scenario.controller):
        extra["plugin"] = plugin_versions(scenario.controller)
        _check_compiled_step(scenario, controller)
    if set(extra.get("plant_params", {})) & set(PLANT_OPTIONS):
        raise ValueError(f"params must not set the plant options {sorted(PLANT_OPTIONS)} (the scenario's own), "
                         f"got {sorted(params)}")
    changes = {**extra.get("plant_params", {}), **scenario.plant_options, **friction}
    return RunSpec(
        params=_plant_params(tuple(cond.variation.factors.items()), tuple(changes.items())),
        controller=controller, reference=t.reference, duration=scenario.horizon, disturbance=cond.disturbance,
        seed=scenario.seed, angle_limit=t.angle_limit, track_limit=t.track_limit, sensors=scenario.sensor_model,
        initial_state=t.initial_state(),
        metadata={"scenario": scenario.as_dict(), "gains": g, "condition": cond.describe(),
                  "task": t.describe(), "design_params": design_params.as_dict(), **extra},
    )


@functools.lru_cache(maxsize=256)
def _plant_params(factors: tuple[tuple[str, float], ...], changes: tuple[tuple[str, float], ...]) -> CartPoleParams:
    """Table I with ``changes`` then a condition's variation ``factors`` (``Condition.params``),
    both as (name, value) pairs: a run's plant. Cached, which is exact: ``CartPoleParams`` is
    frozen, and equal keys are equal numbers giving the same parameters (the changes are
    floats; the only unequal floats that compare equal, 0.0 and -0.0, are normalised or
    refused, NaN is refused; pairs refused raise and are not kept)."""
    return TABLE_I.replace(**dict(changes)).scaled(**dict(factors))


def run_scenarios(scenarios: Sequence[Scenario], *, gains: Sequence[dict[str, Any] | None] | None = None,
                  params: Sequence[Mapping[str, float] | None] | None = None, design_params: CartPoleParams = TABLE_I,
                  return_exceptions: bool = False) -> list[Any]:
    """``run_scenario`` of each scenario (with ``gains[i]`` and ``params[i]`` where given), the
    runs of each configuration stepped together in one model (``ipmj.loop.simulation.simulate_batch``):
    the same ``Run``s, in order, at a fraction of the cost.

    ``return_exceptions`` (as ``asyncio.gather``'s): a scenario that cannot be built, or a
    batch whose run raised (then each of its runs is tried alone), gives the exception in its
    place instead of raising it: what the tuner, the reproduction and the sweeps make a result of."""
    from ipmj.loop.simulation import simulate_batch

    for name, given in (("gains", gains), ("params", params)):
        if given is not None and len(given) != len(scenarios):
            raise ValueError(f"{name} must have one entry per scenario ({len(scenarios)}), got {len(given)}")
    out: list[Any] = [None] * len(scenarios)
    specs = {}
    for i, s in enumerate(scenarios):
        try:
            specs[i] = scenario_run(s, gains=None if gains is None else gains[i], design_params=design_params,
                                    params=None if params is None else params[i])
        except Exception as exc:
            if not return_exceptions:
                raise
            out[i] = exc
    for configuration in dict.fromkeys(scenarios[i].configuration for i in specs):
        members = [i for i in specs if scenarios[i].configuration == configuration]
        try:
            runs = simulate_batch([specs[i] for i in members], configuration=configuration)
        except Exception:
            if not return_exceptions:
                raise
            runs = []
            for i in members:  # a law that refuses its gains only once running: each run alone
                try:
                    runs += simulate_batch([specs[i]], configuration=configuration)
                except Exception as exc:
                    runs.append(exc)
        for i, run in zip(members, runs):
            out[i] = run
    return out


#: s, of the run on which a plug-in's compiled step is checked against its Python object.
STEP_CHECK_SECONDS = 0.5
#: The largest difference allowed there, relative to ``max(1, |the Python engine's value|)``.
STEP_CHECK_TOLERANCE = 1e-12
_checked_steps: dict[tuple[str, str, str], str | None] = {}


def _check_compiled_step(scenario: Scenario, controller: Any) -> None:
    """The first time in a process that a plug-in with a compiled step is built for a task and
    configuration: one ``STEP_CHECK_SECONDS`` run of it on each engine (the nominal plant, the
    task's reference), which must agree to ``STEP_CHECK_TOLERANCE`` in the state, the force and
    the signals, with the same length and status; else ``PluginError`` (one line), now and at
    every later build in the process."""
    from ipmj.loop.native.lower import has_compiled_step
    from ipmj.gains.plugins import PluginError

    step = getattr(controller, "compiled_step", None)
    if step is None:
        return
    if not has_compiled_step(controller):
        raise PluginError(f"controller spec {scenario.controller!r}: compiled_step must be a numba.njit function, got "
                          f"{type(step).__name__} (or leave it out: the Python engine runs the object)")
    key = (scenario.controller, scenario.task, scenario.configuration)
    if key not in _checked_steps:
        t = scenario.task_value
        runs = {engine: simulate(CartPolePlant(TABLE_I, configuration=scenario.configuration), controller,
                                 reference=t.reference, duration=STEP_CHECK_SECONDS, angle_limit=t.angle_limit,
                                 track_limit=t.track_limit, engine=engine) for engine in ENGINES}
        _checked_steps[key] = _step_difference(runs["python"], runs["native"])
    why = _checked_steps[key]
    if why is not None:
        raise PluginError(f"controller spec {scenario.controller!r}: its compiled step differs from its Python object "
                          f"({why}; task {scenario.task}, {scenario.configuration}, a {STEP_CHECK_SECONDS:g} s run): "
                          "refused")


def _step_difference(python: Run, native: Run) -> str | None:
    """What differs between the two engines' runs beyond the tolerance, or None."""
    import numpy as np

    from ipmj.loop.record import difference

    if (python.status, len(python)) != (native.status, len(native)):
        return (f"the Python engine's run {python.status} after {len(python)} ticks, the native one's "
                f"{native.status} after {len(native)}")
    for name in ("state", "force_commanded", "internals"):
        a, b = getattr(python, name), getattr(native, name)
        d = difference(a, b)  # inf where only one side is NaN
        if d.size and (d.shape != a.shape or (d > STEP_CHECK_TOLERANCE * np.fmax(1.0, np.abs(a))).any()):
            return f"{name} by up to {float(d.max()):.3g}"
    return None


def check_plugins(scenarios: Sequence[Scenario]) -> None:
    """Build the controller of each plug-in scenario among ``scenarios`` once, with its gains
    resolved, before any run: a spec whose factory raises, returns no controller or has no
    gains there raises ``ValueError`` (one line, ``ipmj.gains.plugins.PluginError``) now, not in
    every run. Warns here (``ipmj.loop.simulation.PythonEngineFallback``, once per class) for a plug-in
    with no compiled step, before its runs go to workers that stay quiet."""
    for s in dict.fromkeys(s for s in scenarios if is_plugin(s.controller)):
        has_twin(scenario_run(s).controller)


def replay_controller(run: Run, controller: str | None = None) -> str:
    """The controller of a logged run, once it may be replayed; else ``ValueError`` (one line),
    before any import of what the log names. A family of ``ipmj.gains.sets.FAMILIES`` may; so may
    a name registered under ``ipmj.gains.plugins.ENTRY_POINT_GROUP`` (code the user installed, found
    among installed distributions only and imported without the working folder on the path);
    a ``module.path:NAME`` only where ``controller`` (the command line's ``--controller``)
    names it too. A ``controller`` that differs from the log's is refused."""
    record = run.metadata.get("scenario")
    spec = record.get("controller") if isinstance(record, Mapping) else None
    if not isinstance(spec, str):
        raise ValueError(f"the log's scenario controller must be one of {', '.join(gainsets.FAMILIES)} or a "
                         f"plug-in spec, got {spec!r}: it cannot be replayed")
    if controller is not None and controller != spec:
        raise ValueError(f"--controller {controller!r} differs from the log's controller {spec!r}: refused "
                         f"(replay runs the log's controller)")
    if controller is None and is_plugin(spec):
        if ":" in spec:
            raise ValueError(f"the log's controller {spec!r} is a plug-in module, code that replay does not "
                             f"import from a file: pass --controller {spec!r} if you trust it")
        load_plugin(spec, from_file=True)  # a registered name: installed code, or PluginError
    return spec


def replay(run: Run, *, controller: str | None = None) -> Run:
    """Re-simulate a logged run from its metadata and model attachment.

    The plant is compiled from the attached MJCF (``ipmj.log`` has checked it); the recorded
    parameters are then applied by the same in-place edit the original run used, so that the
    replay is bit-identical. A plug-in module is imported only where ``controller`` names it,
    equal to the log's (``replay_controller``); the working folder is importable only then, as
    for ``ipmj run --controller``.
    """
    md = run.metadata
    if "scenario" not in md or not run.model_xml:
        raise ValueError("this run has no scenario metadata or no model attachment: it cannot be replayed")
    replay_controller(run, controller)
    scenario = Scenario.from_dict(md["scenario"])
    params = CartPoleParams.from_mapping(md["params"])
    plant = CartPolePlant(TABLE_I, configuration=scenario.configuration, xml=run.model_xml)
    if plant.params != params:
        raise ValueError(f"the attached model's parameters {plant.params} differ from the metadata's {params}")
    return run_scenario(scenario, gains=md["gains"], plant=plant,
                        design_params=CartPoleParams.from_mapping(md["design_params"]),
                        params=md.get("plant_params"))
