"""The tuning cost: one number per candidate gain set, over the paper's conditions of its task.

The runs of a candidate (``tuning_runs``): the task's section's conditions (section VI.A,
position and velocity: nominal, disturbance, cart mass +20%; VI.B, balance: nominal,
disturbance, pendulum length +5% with cart mass +15%), the disturbance over ``NOISE_SEEDS``,
every run ``horizon_for`` the task (4, 6 or 8 s) long with the hard actuator limit ``ACTUATOR_LIMIT`` (the plant
saturates the force, the same for every family). The candidate's cost is the mean over the
three conditions of the run costs (the disturbance's being the mean over its seeds).

Cost of a run that completed (``run_cost``), in seconds::

    J = T_s(y) + OVERSHOOT_WEIGHT * OS(y) + ITAE_WEIGHT * ITAE(y) / |r|
        [balance: + T_s(theta) (noise-free conditions) + ITAE_WEIGHT * ITAE(theta) / ANGLE_SCALE]

with ``y`` the tracked output (cart position or velocity), ``T_s`` the 2% settling time, ``OS``
the percent overshoot and ``ITAE`` as ``ipmj.indices.evaluation`` computes them (the indices the
verdicts compare), ``r`` the step. ``T_s`` is piecewise constant in the gains; the ITAE is the
smooth term that shapes the landscape between its steps. A response that has not settled by
the end of the run counts ``T_s = horizon + NOT_SETTLED_PENALTY`` (its ITAE still grades
it). Under input noise the pendulum angle's settling time (band relative to its largest
excursion) measures the noise floor, not the controller's transient (with the earlier tuned
gains of every family it landed at 6-9 s of a 10 s run and 15-18 s of a 20 s one): there the
angle enters by its ITAE only. A run that fell, diverged or erred costs
``INFEASIBLE + (horizon - end time)``: large, and lasting longer still ranks better. A gain
set its law refuses (a ``ValueError``, a plug-in's refusal of the candidate's gains included)
costs as one that erred; a failure of the environment is raised instead: an ``OSError``, a
``MemoryError``, a plug-in that cannot be loaded at all
(``ipmj.runs.failures.environment_failure``).

The swing-up (``ipmj.problem.tasks.SWINGUP``, upright only; issue 47) is an upright task: VI.B's
conditions, every run ``HORIZONS["swingup"]`` (8 s) long. Its run cost, in seconds::

    J = T_up + ITAE_WEIGHT * ITAE(E - E_up) / ENERGY_SCALE

with ``T_up`` the swing-up time of the ``swing-up`` measure (``ipmj.indices.evaluation``: the
pendulum in its upright band and the cart in its band about 0 to the end of the run, the bands
widened to the noise floor under the disturbance, so that it counts in every condition), a run
not swung up counting ``T_up = horizon + NOT_SETTLED_PENALTY``; and the smooth term the
time-weighted integral of the pendulum's energy error (``ipmj.indices.evaluation.swingup_energy_error``:
its energy less the upright one on the run's own plant, J) over the energy it must gain from
hanging at rest, ``ENERGY_SCALE = 2 m g l`` of Table I (in s^2: 1.0 for the energy
controller's defaults, which swing up in 3.9 s, so ``T_up`` weighs most). ``T_up`` moves in
steps as the pump needs one swing more or less and as the catch holds or not; the energy term
ranks the candidates between them and among those not swung up (one that pumps to the upright
energy and misses the catch ranks above one that never gets there). A run that left the track
(``fell``), diverged or erred is ``INFEASIBLE`` as above, and so is one whose cart came within
``TRACK_MARGIN`` of the track's end (beyond 90% of the half-travel, 0.36 m of 0.4 m), from the
time it did: without that margin the search rides the track's end (its best came within 13 mm
of it), and another noise seed or a heavier cart than the tuning runs' then leaves the track.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ipmj.indices import metrics
from ipmj.indices.evaluation import evaluate, swingup_energy_error
from ipmj.plant.parameters import ACTUATOR_LIMIT, TABLE_I
from ipmj.problem.tasks import SWINGUP, Task, check_task_configuration, task as get_task
from ipmj.gains.records import FAMILIES

__all__ = [
    "TUNING_HORIZON", "HORIZONS", "horizon_for", "NOISE_SEEDS", "OVERSHOOT_WEIGHT", "ITAE_WEIGHT", "ANGLE_SCALE",
    "ENERGY_SCALE", "TRACK_MARGIN", "NOT_SETTLED_PENALTY", "INFEASIBLE", "SECTION_CONDITIONS", "conditions_for",
    "tuning_runs", "run_cost",
    "evaluate_batch", "evaluate_singly", "candidate_cost", "describe",
]

#: Horizons of the tuning runs, s: shorter than the tables' 30 s (VI.A) and 20 s (VI.B), for
#: speed (the tests run the shipped gains over the tables' horizons). ``cart``: VI.A's tasks
#: with the pendulum hanging, loops on the cart alone that settle within about 0.5 s;
#: ``pendulum``: the rest, where the pendulum is held up or regulated (about 1 to 3 s). At 4 s
#: these stalled in regions where some run has not settled (costs 1.5 times those at 5 s).
#: ``swingup``: the swing-up's (its task runs 10 s). A pumped swing-up of Table I's pendulum
#: takes about 4 s (the energy controller's defaults: 3.9 s nominal, 4.3 s with the longer
#: pendulum), and a run must go on as long again: it shows the catch holding and the cart
#: settling for as long as the swing-up took, past the final window (5%, 0.4 s) that must find
#: it settled; a candidate twice as slow as the defaults is still graded by its time. At 6 s a
#: catch that drifts to the track's end after 2 s would pass unseen.
HORIZONS = {"cart": 4.0, "pendulum": 6.0, "swingup": 8.0}
#: The longest of them (what ``ipmj tune --horizon`` replaces).
TUNING_HORIZON = max(HORIZONS.values())


def horizon_for(task_name: str, configuration: str) -> float:
    """The horizon of the tuning runs of ``task_name`` on ``configuration``, s (``HORIZONS``);
    ``ValueError`` (one line) for the swing-up on any configuration but upright."""
    get_task(task_name)
    if task_name == SWINGUP.name:
        check_task_configuration(task_name, configuration)
        return HORIZONS["swingup"]
    return HORIZONS["cart" if configuration == "hanging" and task_name != "balance" else "pendulum"]
#: Seeds of the disturbance runs of every candidate (the same for all: common random numbers).
NOISE_SEEDS = (1, 2, 3)
#: Cost per percent of overshoot, s: 10% of overshoot weighs as much as 0.5 s of settling.
OVERSHOOT_WEIGHT = 0.05
#: Weight of the normalised ITAE terms, 1/s (ITAE / |r| is in s^2).
ITAE_WEIGHT = 1.0
#: Scale of the pendulum angle's ITAE, rad: about the largest excursion of a 0.3 m move.
ANGLE_SCALE = 0.1
#: Scale of the swing-up's energy-error ITAE, J: the energy the pendulum gains from hanging at
#: rest to upright at rest, ``2 m g l`` of Table I (1.41 J).
ENERGY_SCALE = 2.0 * TABLE_I.m * TABLE_I.g * TABLE_I.l
#: Fraction of the swing-up's half-travel its tuning runs keep clear at each end of the track
#: (module docstring): room for the noise seeds and plants the search does not run.
TRACK_MARGIN = 0.1
#: Added to the horizon as the settling time of a response that has not settled, s.
NOT_SETTLED_PENALTY = 5.0
#: Base cost of a run that fell, diverged or raised.
INFEASIBLE = 1000.0
#: The paper's conditions of each section.
SECTION_CONDITIONS = {"VI.A": ("nominal", "disturbance", "mass_variation"),
                      "VI.B": ("nominal", "disturbance", "mass_length_variation")}


def conditions_for(task_name: str) -> tuple[str, ...]:
    """The conditions a task's candidates run under (module docstring): VI.B's for the upright
    tasks (balance and the swing-up), VI.A's for the others."""
    get_task(task_name)
    return SECTION_CONDITIONS["VI.B" if task_name in ("balance", SWINGUP.name) else "VI.A"]


def tuning_runs(family: str, configuration: str, task_name: str, *, horizon: float | None = None,
                seeds: tuple[int, ...] = NOISE_SEEDS) -> list[tuple[Any, float]]:
    """The runs of one candidate (``family``: a family or a plug-in spec; every candidate's
    gains are given explicitly): ``(Scenario, weight)`` pairs, weights summing to 1 (the mean
    over conditions, the disturbance's weight shared by its seeds); every run ``horizon`` s long
    (default ``horizon_for``) with the force limit ``ACTUATOR_LIMIT``."""
    from ipmj.runs.scenario import Scenario

    if horizon is None:
        horizon = horizon_for(task_name, configuration)
    out = []
    conds = conditions_for(task_name)
    for cond in conds:
        cond_seeds = seeds if cond == "disturbance" else (0,)
        for seed in cond_seeds:
            s = Scenario(controller=family, task=task_name, condition=cond, configuration=configuration,
                         gains="paper" if family in FAMILIES else "default", seed=seed, duration=horizon,
                         force_limit=ACTUATOR_LIMIT)
            out.append((s, 1.0 / (len(conds) * len(cond_seeds))))
    return out


def _settling(ts: float | None, horizon: float) -> float:
    return horizon + NOT_SETTLED_PENALTY if ts is None else ts


def run_cost(run, task: Task | str, *, angle_settling: bool = True) -> tuple[float, dict[str, Any]]:
    """The cost of one run of ``task`` (a ``Task``, as ``Scenario.task_value`` gives it, or a
    task's name) and the indices behind it (module docstring); ``angle_settling``: whether the
    pendulum angle's settling time counts (balance, noise-free conditions)."""
    t = get_task(task) if isinstance(task, str) else task
    task_name = t.name
    horizon = float(run.metadata.get("scenario", {}).get("duration") or t.duration)
    if run.status != "completed":
        return INFEASIBLE + (horizon - run.end_time), {"status": run.status, "end_time": run.end_time}
    if task_name == SWINGUP.name:
        return _swingup_cost(run, t, horizon)
    measure = "cart velocity" if t.output == "velocity" else "cart position"
    idx = evaluate(run, t, measure)["indices"]
    j = (_settling(idx["settling_time"], horizon) + OVERSHOOT_WEIGHT * idx["overshoot_pct"]
         + ITAE_WEIGHT * idx["itae"] / t.reference.size)
    info: dict[str, Any] = {"status": run.status, "settling_time": idx["settling_time"],
                            "overshoot_pct": idx["overshoot_pct"], "itae": idx["itae"], "peak_force": idx["peak_force"]}
    if task_name == "balance":
        angle = evaluate(run, t, "pendulum angle")["indices"]
        j += ITAE_WEIGHT * angle["itae"] / ANGLE_SCALE
        if angle_settling:
            j += _settling(angle["settling_time"], horizon)
        info.update(angle_settling_time=angle["settling_time"], angle_itae=angle["itae"])
    return float(j), info


def _swingup_cost(run, t, horizon: float) -> tuple[float, dict[str, Any]]:
    """The swing-up's cost of a completed run (module docstring) and the indices behind it."""
    limit = (1.0 - TRACK_MARGIN) * t.track_limit
    over = np.flatnonzero(np.abs(run.state[:, 2] - t.reference.amplitude) > limit)
    if over.size:  # into the margin: as a run that left the track there
        end = float(run.time[over[0]])
        return INFEASIBLE + (horizon - end), {"status": "fell", "end_time": end,
                                              "reason": f"cart beyond the tuning track of +-{limit:g} m"}
    idx = evaluate(run, t, "swing-up")["indices"]
    itae = metrics.itae(run.time, swingup_energy_error(run), 0.0)
    j = _settling(idx["swingup_time"], horizon) + ITAE_WEIGHT * itae / ENERGY_SCALE
    return float(j), {"status": run.status, "swingup_time": idx["swingup_time"], "energy_error_itae": itae,
                      "peak_travel": idx["peak_travel"], "peak_force": idx["peak_force"]}


def _one(item) -> tuple[float, dict[str, Any]]:
    from ipmj.runs.scenario import run_scenario

    scenario, gains = item
    try:
        run = run_scenario(scenario, gains=gains)
    except ValueError as exc:  # a gain set the laws refuse (numpy's LinAlgError included): infeasible
        if not _refused_gains(scenario, exc):
            raise
        return _refused(scenario, exc)
    return run_cost(run, scenario.task_value, angle_settling=scenario.condition != "disturbance")


def _refused_gains(scenario, exc: BaseException) -> bool:
    """Whether ``exc`` (raised building or running the candidate's run) is its gain set refused,
    a cost, rather than a failure of the environment, raised: a ``ValueError`` but a plug-in's
    that cannot be loaded at all."""
    from ipmj.runs.failures import environment_failure

    return isinstance(exc, ValueError) and not environment_failure(exc, scenario.controller)


def _refused(scenario, exc: Exception) -> tuple[float, dict[str, Any]]:
    return INFEASIBLE + scenario.horizon, {"status": "error", "reason": str(exc)[:200]}


def evaluate_singly(batch: list) -> list[tuple[float, dict[str, Any]]]:
    """``evaluate_batch``'s results, each run alone (``run_scenario``): the reference the
    batched evaluation equals (``tests/test_batch.py``, ``benchmarks/bench_batch.py``)."""
    return [_one(item) for item in batch]


def evaluate_batch(batch: list) -> list[tuple[float, dict[str, Any]]]:
    """Run each ``(Scenario, gain data)`` of ``batch`` and return its ``(cost, indices)``: the
    one function the workers run (a module-level function, so that any backend can ship it).

    The runs of each configuration are stepped together in one model
    (``ipmj.loop.simulation.simulate_batch``: the same runs, faster, ``benchmarks/bench_batch.py``); a gain set
    whose law refuses it costs as a run that erred."""
    from ipmj.runs.scenario import run_scenarios

    runs = run_scenarios([scenario for scenario, _ in batch], gains=[gains for _, gains in batch],
                         return_exceptions=True)
    out = []
    for (scenario, _), run in zip(batch, runs):
        if _refused_gains(scenario, run):  # numpy's LinAlgError included
            out.append(_refused(scenario, run))
        elif isinstance(run, Exception):  # as _one: only a refused gain set is a cost
            raise run
        else:
            out.append(run_cost(run, scenario.task_value, angle_settling=scenario.condition != "disturbance"))
    return out


def candidate_cost(results: list[tuple[float, dict[str, Any]]], weights: list[float]) -> float:
    """The candidate's cost: the weighted sum (``tuning_runs``'s weights) of its run costs."""
    return float(math.fsum(w * c for (c, _), w in zip(results, weights)))


def describe() -> dict[str, Any]:
    """The cost's constants, as the gains file records them."""
    return {"terms": "T_s(y) + overshoot_weight OS(y) + itae_weight ITAE(y)/|r|; balance also "
                     "T_s(theta) (noise-free conditions) + itae_weight ITAE(theta)/angle_scale (ipmj.tuning.cost)",
            "swingup_terms": "T_up (the swing-up time, every condition) + itae_weight ITAE(E - E_up)/energy_scale "
                             "(the pendulum's energy error on the run's plant); infeasible from where the cart "
                             "comes within track_margin of the track's end; upright only (ipmj.tuning.cost)",
            "aggregate": "mean over the task's conditions (disturbance: mean over its seeds)",
            "overshoot_weight_s_per_pct": OVERSHOOT_WEIGHT, "itae_weight_per_s": ITAE_WEIGHT,
            "angle_scale_rad": ANGLE_SCALE, "energy_scale_J": ENERGY_SCALE, "track_margin": TRACK_MARGIN,
            "not_settled_penalty_s": NOT_SETTLED_PENALTY,
            "infeasible": INFEASIBLE, "horizon_s": dict(HORIZONS), "noise_seeds": list(NOISE_SEEDS),
            "conditions": {name: list(conditions_for(name)) for name in ("position", "velocity", "balance",
                                                                         SWINGUP.name)},
            "actuator_limit_N": ACTUATOR_LIMIT}
