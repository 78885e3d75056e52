"""A scenario: which controller, gain set, task, condition and configuration a run has.

``run_scenario`` turns one into a ``Run`` on the MuJoCo plant: it takes the process's Table I
plant of the configuration (``ipmj.plant.shared_plant``, compiled once), applies the
condition's parameter variation as an in-place edit, builds the controller (designed on the
nominal model, as the paper's are; built once per process and scenario, reset by every run),
and simulates with the task's reference and limits and the condition's disturbance, seeded,
on the native engine by default. The scenario and the resolved gains go into the run's
metadata, so a log is enough to re-run it (``replay``).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import threading
from importlib import resources
from typing import Any

from ipmj.conditions import condition as get_condition
from ipmj.controllers.factory import GAIN_SETS, build_controller, check_family, paper_gains
from ipmj.params import TABLE_I, CartPoleParams, check_configuration
from ipmj.plant import CartPolePlant, shared_plant
from ipmj.references import task as get_task
from ipmj.sim import Run, simulate

__all__ = ["Scenario", "run_scenario", "resolve_gains", "tuned_gains", "TUNED_GAINS_FILE", "replay"]

#: The tuned gain sets, written by ``ipmj tune`` (``ipmj/tuning.py``).
TUNED_GAINS_FILE = "tuned_gains.json"


@functools.lru_cache(maxsize=1)
def _tuned_gains_text() -> str:
    # Read once per process: a reproduction resolves gains for every one of its runs.
    return resources.files("ipmj").joinpath(TUNED_GAINS_FILE).read_text()


def tuned_gains() -> dict[str, Any]:
    """The contents of the tuned-gains data file shipped with ipmj (a fresh copy per call)."""
    return json.loads(_tuned_gains_text())


@dataclasses.dataclass(frozen=True)
class Scenario:
    """Attributes:
        controller: a family of ``ipmj.controllers.factory.FAMILIES``.
        task: ``position``, ``velocity`` or ``balance``.
        condition: ``nominal``, ``disturbance``, ``mass_variation``, ``mass_length_variation``.
        configuration: ``upright`` or ``hanging``.
        gains: ``paper`` or ``tuned``.
        seed: seed of the run's random generator.
        duration: s; None for the task's default horizon.
    """

    controller: str
    task: str
    condition: str = "nominal"
    configuration: str = "upright"
    gains: str = "tuned"
    seed: int = 0
    duration: float | None = None

    def __post_init__(self) -> None:
        check_family(self.controller)
        get_task(self.task)
        get_condition(self.condition)
        check_configuration(self.configuration)
        if self.gains not in GAIN_SETS:
            raise ValueError(f"gains must be one of {', '.join(GAIN_SETS)}; got {self.gains!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        if self.duration is not None and not (isinstance(self.duration, (int, float)) and 0 < self.duration < 1e6):
            raise ValueError(f"duration must be a positive number of seconds, got {self.duration!r}")

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Scenario":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown scenario fields {sorted(unknown)}; allowed: {sorted(known)}")
        return cls(**d)

    @property
    def horizon(self) -> float:
        return float(self.duration) if self.duration is not None else get_task(self.task).duration


def resolve_gains(scenario: Scenario) -> dict[str, Any]:
    """The gain set of ``scenario`` as data (``paper`` computed, ``tuned`` from the data file)."""
    if scenario.gains == "paper":
        return paper_gains(scenario.controller, scenario.task, scenario.configuration)
    table = tuned_gains()["gains"]
    try:
        return table[scenario.controller][scenario.configuration][scenario.task]
    except KeyError:
        raise ValueError(
            f"no tuned gains for {scenario.controller} / {scenario.configuration} / {scenario.task} "
            f"in {TUNED_GAINS_FILE}; run `ipmj tune`"
        ) from None


_built = threading.local()


def _gains_and_controller(scenario: Scenario, design_params: CartPoleParams):
    """The scenario's gain set (a fresh copy) and its controller, built once per thread: they
    depend on the family, task, configuration, gain set and design parameters only (and on
    the source of the tuned gains, so that replacing it is seen)."""
    cache = getattr(_built, "cache", None)
    if cache is None:
        cache = _built.cache = {}
    key = (scenario.controller, scenario.task, scenario.configuration, scenario.gains, design_params, tuned_gains)
    entry = cache.get(key)
    if entry is None:
        g = resolve_gains(scenario)
        entry = cache[key] = (g, build_controller(scenario.controller, g, task_name=scenario.task,
                                                  configuration=scenario.configuration, params=design_params))
    return copy.deepcopy(entry[0]), entry[1]


def run_scenario(
    scenario: Scenario,
    *,
    gains: dict[str, Any] | None = None,
    plant: CartPolePlant | None = None,
    design_params: CartPoleParams = TABLE_I,
    engine: str = "native",
) -> Run:
    """Simulate ``scenario`` on MuJoCo.

    Args:
        scenario: what to run.
        gains: explicit gain data (overrides ``scenario.gains``; the tuner uses this).
        plant: a plant to use (its configuration must match); default: the process's
            (``ipmj.plant.shared_plant``). Its parameters are edited in place to the condition's.
        design_params: parameters the controller is designed with (nominal Table I).
        engine: ``native`` or ``python`` (``ipmj.sim.simulate``); the same ``Run`` either way.
    """
    cond = get_condition(scenario.condition)
    t = get_task(scenario.task)
    if plant is None:
        plant = shared_plant(scenario.configuration)
    elif plant.configuration != scenario.configuration:
        raise ValueError(f"plant is {plant.configuration}, scenario is {scenario.configuration}")
    if gains is None:
        g, controller = _gains_and_controller(scenario, design_params)
    else:
        g = gains
        controller = build_controller(scenario.controller, g, task_name=scenario.task,
                                      configuration=scenario.configuration, params=design_params)
    plant.set_params(cond.params(TABLE_I))
    return simulate(
        plant, controller, reference=t.reference, duration=scenario.horizon,
        disturbance=cond.disturbance, seed=scenario.seed, angle_limit=t.angle_limit,
        track_limit=t.track_limit, engine=engine,
        metadata={"scenario": scenario.as_dict(), "gains": g, "condition": cond.describe(),
                  "task": t.describe(), "design_params": design_params.as_dict()},
    )


def replay(run: Run) -> Run:
    """Re-simulate a logged run from its metadata and model attachment.

    The plant is compiled from the attached MJCF; the recorded parameters are then applied
    by the same in-place edit the original run used, so that the replay is bit-identical.
    """
    md = run.metadata
    if "scenario" not in md or not run.model_xml:
        raise ValueError("this run has no scenario metadata or no model attachment: it cannot be replayed")
    scenario = Scenario.from_dict(md["scenario"])
    params = CartPoleParams.from_mapping(md["params"])
    plant = CartPolePlant(TABLE_I, configuration=scenario.configuration, xml=run.model_xml)
    if plant.params != params:
        raise ValueError(f"the attached model's parameters {plant.params} differ from the metadata's {params}")
    return run_scenario(scenario, gains=md["gains"], plant=plant,
                        design_params=CartPoleParams.from_mapping(md["design_params"]))
