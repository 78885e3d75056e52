"""The ``tuned`` gain sets: one tuning routine, the same cost and budget for every controller.

For each controller family, configuration and task, Nelder-Mead (scipy) searches the
logarithms of the family's free gains, starting from a documented initial guess, for at most
``budget`` closed-loop runs on the nominal MuJoCo plant. Cost of a run (the same for all):

    J = ITAE(tracked output) + OVERSHOOT_WEIGHT * overshoot(%) + NOT_SETTLED_PENALTY (if it never settles)
        + FORCE_PENALTY * max(0, peak |F| / FORCE_BUDGET - 1)

and a run that falls, diverges or errs is infeasible: ``INFEASIBLE + (horizon - end time)``,
so that lasting longer still ranks better. The force term keeps the search honest: the
simulated motor has no limit (the paper gives none), and without a budget every search ends
in bang-bang gains of thousands of newtons that reach the reference in milliseconds. Gains that are negative or zero cannot be reached
(log parameters), which keeps every loop's sign the one ``channels_for`` documents.

Free gains per family (per channel): PID and adaptive PID kp, ki, kd; fuzzy and hybrid kp, ki,
kd and the fuzzy output scale (the input scales follow as 1/output scale, keeping the fuzzy
map's unit slope); LQR the four diagonal weights of Q (R stays 1.5). Initial guesses come from
the LQR gain of the configuration's linearisation (angle kp, kd from K[0], K[1]; position kp,
kd from K[2], K[3]; velocity kp, ki from K[3], K[2]) with a small integral gain.

``ipmj tune`` writes ``tuned_gains.json`` in the working folder (the shipped
``ipmj/tuned_gains.json`` is only ever read; ``ipmj run --tuned-gains FILE`` uses another); the
file records the budget, the cost and the result of every search, so a reader can see how far
each got. ``merge`` puts a partial tune into an existing file, keeping every other entry.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
import signal
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ipmj import paper
from ipmj.files import write_text
from ipmj.controllers.lqr import lqr_design
from ipmj.dynamics import linearise
from ipmj.evaluation import evaluate
from ipmj.gainsets import (
    FAMILIES, AdaptiveGains, FuzzyGains, GainSet, HybridGains, LQRGains, PIDGains, channels_for,
)
from ipmj.params import TABLE_I
from ipmj.references import TASKS

__all__ = [
    "TuningProblem", "problem", "cost_of", "tune_one", "tune_all", "merge", "write", "OVERSHOOT_WEIGHT",
    "NOT_SETTLED_PENALTY", "INFEASIBLE", "TUNING_HORIZON", "DEFAULT_BUDGET",
]

#: Penalty per percent of overshoot (the ITAE of a good 0.3 m step is ~0.1-1 m s^2).
OVERSHOOT_WEIGHT = 0.02
#: Added when the tracked output has not settled in the 2% band by the end of the horizon.
NOT_SETTLED_PENALTY = 10.0
#: Peak force a tuned controller may use, N: about 1.5 (M+m) g for Table I, the edge of the
#: fuzzy universes, and over twice what a well-damped 0.3 m step needs.
FORCE_BUDGET = 20.0
#: Cost per unit of relative excess of the peak force over the budget.
FORCE_PENALTY = 10.0
#: Base cost of a run that fell, diverged or raised.
INFEASIBLE = 1000.0
#: Horizon of every tuning run, s (shorter than the tables' horizons, for speed).
TUNING_HORIZON = 15.0
#: Closed-loop runs per search.
DEFAULT_BUDGET = 120
#: Initial integral gain of every loop.
INITIAL_KI = 0.5
#: Initial simplex step, in log units (a factor of e^0.5 = 1.65 on each gain).
INITIAL_STEP = 0.5


def _lqr_k(configuration: str) -> np.ndarray:
    lin = linearise(TABLE_I, configuration)
    return np.abs(lqr_design(lin, paper.LQR_Q_DIAG, paper.LQR_R).K)


def _initial_pid(role: str, k: np.ndarray) -> PIDGains:
    if role == "angle":
        return PIDGains(kp=float(k[0]), ki=INITIAL_KI, kd=float(k[1]))
    if role == "position":
        return PIDGains(kp=float(k[2]), ki=INITIAL_KI, kd=float(k[3]))
    return PIDGains(kp=float(k[3]), ki=float(k[2]), kd=0.1)  # velocity: ki acts on position


@dataclasses.dataclass
class TuningProblem:
    """A search: the free parameters (paths into the gain data) and how to build gains.

    Attributes:
        family, configuration, task: what is tuned.
        template: gain data with the initial values (the JSON form of an
            ``ipmj.gainsets.GainSet``, what the data file holds).
        paths: one path (tuple of keys) per free parameter; all positive, searched in log.
    """

    family: str
    configuration: str
    task: str
    template: dict[str, Any]
    paths: list[tuple]

    def initial(self) -> np.ndarray:
        return np.log([_get(self.template, p) for p in self.paths])

    def gains(self, z: Sequence[float]) -> dict[str, Any]:
        g = copy.deepcopy(self.template)
        for path, value in zip(self.paths, z):
            _set(g, path, float(math.exp(value)))
        if self.family in ("fuzzy", "hybrid"):
            for ch in g["channels"].values():
                fz = ch["fuzzy"] if self.family == "hybrid" else ch
                fz["pi_scale"] = fz["de_scale"] = 1.0 / fz["output_scale"]
        return g


def _get(d, path):
    for key in path:
        d = d[key]
    return d


def _set(d, path, value):
    for key in path[:-1]:
        d = d[key]
    d[path[-1]] = value


def problem(family: str, configuration: str, task: str) -> TuningProblem:
    """The tuning problem of one family, configuration and task (see the module docstring)."""
    k = _lqr_k(configuration)
    if family == "lqr":
        template = GainSet("lqr", lqr=LQRGains(Q_diag=paper.LQR_Q_DIAG, R=paper.LQR_R)).as_dict()
        return TuningProblem(family, configuration, task, template, [("Q_diag", i) for i in range(4)])
    roles = channels_for(task, configuration)
    channels: dict[str, Any] = {}
    paths: list[tuple] = []
    for role in roles:
        pid = _initial_pid(role, k)
        if family == "pid":
            channels[role] = pid
        elif family == "mrac":
            channels[role] = AdaptiveGains.from_pid(pid)
        elif family == "fuzzy":
            channels[role] = FuzzyGains.from_pid(pid)
        else:
            channels[role] = HybridGains(FuzzyGains.from_pid(pid), AdaptiveGains.from_pid(pid))
        prefix = ("channels", role, "fuzzy") if family == "hybrid" else ("channels", role)
        paths += [prefix + (name,) for name in ("kp", "ki", "kd")]
        if family in ("fuzzy", "hybrid"):
            paths.append(prefix + ("output_scale",))
    template = GainSet(family, channels).as_dict()
    prob = TuningProblem(family, configuration, task, template, paths)
    if family == "hybrid":
        # The adaptive PID of eq. (20) shares the fuzzy part's kp, ki, kd (one set of gains).
        base_gains = prob.gains

        def gains(z, _base=base_gains):
            g = _base(z)
            for ch in g["channels"].values():
                for name in ("kp", "ki", "kd"):
                    ch["adaptive"][name] = ch["fuzzy"][name]
            return g

        prob.gains = gains  # type: ignore[method-assign]
    return prob


def cost_of(run, task_name: str) -> tuple[float, dict[str, Any]]:
    """The tuning cost of a run (module docstring) and the indices behind it."""
    t = TASKS[task_name]
    if run.status != "completed":
        return INFEASIBLE + (TUNING_HORIZON - run.end_time), {"status": run.status}
    measure = "cart velocity" if t.output == "velocity" else "cart position"
    idx = evaluate(run, t, measure)["indices"]
    j = idx["itae"] + OVERSHOOT_WEIGHT * idx["overshoot_pct"]
    if idx["settling_time"] is None:
        j += NOT_SETTLED_PENALTY
    j += FORCE_PENALTY * max(0.0, idx["peak_force"] / FORCE_BUDGET - 1.0)
    return float(j), {"status": run.status, **idx}


def tune_one(family: str, configuration: str, task: str, *, budget: int = DEFAULT_BUDGET,
             progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run one search; returns the best gains with its cost, indices and the search record."""
    from scipy.optimize import minimize

    from ipmj.plant import CartPolePlant
    from ipmj.scenario import Scenario, run_scenario

    prob = problem(family, configuration, task)
    scenario = Scenario(controller=family, task=task, condition="nominal", configuration=configuration,
                        gains="paper", seed=0, duration=TUNING_HORIZON)
    plant = CartPolePlant(TABLE_I, configuration=configuration)
    best: dict[str, Any] = {"cost": math.inf}
    evaluations = 0
    start = time.perf_counter()

    def objective(z: np.ndarray) -> float:
        nonlocal evaluations
        evaluations += 1
        gains = prob.gains(z)
        run = run_scenario(scenario, gains=gains, plant=plant)
        j, info = cost_of(run, task)
        if j < best["cost"]:
            best.update(cost=j, gains=gains, indices=info, evaluation=evaluations)
        return j

    z0 = prob.initial()
    initial_cost = objective(z0)
    simplex = np.vstack([z0] + [z0 + INITIAL_STEP * np.eye(len(z0))[i] for i in range(len(z0))])
    minimize(objective, z0, method="Nelder-Mead",
             options={"maxfev": budget - 1, "initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-6})
    if progress:
        progress(f"{family}/{configuration}/{task}: cost {initial_cost:.4g} -> {best['cost']:.4g} "
                 f"in {evaluations} runs ({time.perf_counter() - start:.0f} s)")
    return {"gains": best["gains"], "cost": best["cost"], "initial_cost": initial_cost,
            "indices": best["indices"], "evaluations": evaluations, "best_at_evaluation": best["evaluation"]}


def _tune_job(args):
    family, configuration, task, budget = args
    return (family, configuration, task), tune_one(family, configuration, task, budget=budget)


def tune_all(*, families: Sequence[str] = FAMILIES, configurations: Sequence[str] = ("upright", "hanging"),
             tasks: Sequence[str] = tuple(TASKS), budget: int = DEFAULT_BUDGET, jobs: int = 1,
             progress: Callable[[str], None] | None = print) -> dict[str, Any]:
    """Tune every combination (in ``jobs`` processes) and return the data-file contents."""
    # Tasks whose tuning problems are identical (upright position and balance: the same
    # loops, reference and limits) are searched once and share the result.
    def problem_key(f, c, t):
        task = TASKS[t]
        return (f, c, channels_for(t, c) if f != "lqr" else task.output, task.reference,
                task.angle_limit, task.track_limit)

    combos, aliases, seen = [], {}, {}
    for f in families:
        for c in configurations:
            for t in tasks:
                key = problem_key(f, c, t)
                if key in seen:
                    aliases[(f, c, t)] = seen[key]
                else:
                    seen[key] = (f, c, t)
                    combos.append((f, c, t, budget))
    results: dict[tuple, dict] = {}
    if jobs > 1:
        import multiprocessing as mp

        # The workers ignore SIGINT: a Ctrl-C reaches the whole process group, and only the
        # parent should act on it (it ends the pool; a worker would print a traceback).
        with mp.get_context("spawn").Pool(jobs, initializer=signal.signal,
                                          initargs=(signal.SIGINT, signal.SIG_IGN)) as pool:
            for key, res in pool.imap_unordered(_tune_job, combos):
                results[key] = res
                if progress:
                    progress(f"[{len(results)}/{len(combos)}] {'/'.join(key)}: cost "
                             f"{res['initial_cost']:.4g} -> {res['cost']:.4g}")
    else:
        for i, combo in enumerate(combos):
            key, res = _tune_job(combo)
            results[key] = res
            if progress:
                progress(f"[{i + 1}/{len(combos)}] {'/'.join(key)}: cost {res['initial_cost']:.4g} -> {res['cost']:.4g}")
    for alias, source in aliases.items():
        results[alias] = {**results[source], "same_problem_as": "/".join(source)}
    gains: dict[str, Any] = {}
    record: dict[str, Any] = {}
    for (f, c, t), res in sorted(results.items()):
        gains.setdefault(f, {}).setdefault(c, {})[t] = res["gains"]
        record.setdefault(f, {}).setdefault(c, {})[t] = {**{k: v for k, v in res.items() if k != "gains"},
                                                         "budget_runs": budget}
    return {
        "description": "Tuned gain sets of ipmj, written by `ipmj tune` (ipmj/tuning.py). "
                       "Same cost and budget for every controller; see the module docstring.",
        "command": f"ipmj tune --budget {budget}",
        "cost": {"itae": "tracked output", "overshoot_weight_per_pct": OVERSHOOT_WEIGHT,
                 "not_settled_penalty": NOT_SETTLED_PENALTY, "force_budget_N": FORCE_BUDGET,
                 "force_penalty": FORCE_PENALTY, "infeasible": INFEASIBLE,
                 "horizon_s": TUNING_HORIZON, "condition": "nominal", "optimizer": "Nelder-Mead on log gains",
                 "budget_runs": budget},
        "gains": gains,
        "search": record,
    }


def merge(old: dict[str, Any], new: dict[str, Any], *, command: str) -> dict[str, Any]:
    """``old`` (a tuned-gains file's contents) with the combinations ``new`` tuned replaced.

    Every other entry of ``old`` is kept as it was, its top-level records (description, cost,
    command) included; each new search record carries its own ``budget_runs``, and the merge is
    listed under ``merges`` (``command`` and the combinations). Returns a new dict."""
    out = copy.deepcopy(old)
    tuned = []
    for f, per_conf in new.get("gains", {}).items():
        for c, per_task in per_conf.items():
            for t, gains in per_task.items():
                out.setdefault("gains", {}).setdefault(f, {}).setdefault(c, {})[t] = copy.deepcopy(gains)
                record = new.get("search", {}).get(f, {}).get(c, {}).get(t)
                if record is not None:
                    out.setdefault("search", {}).setdefault(f, {}).setdefault(c, {})[t] = copy.deepcopy(record)
                tuned.append(f"{f}/{c}/{t}")
    for key in ("description", "cost", "command"):
        out.setdefault(key, copy.deepcopy(new.get(key)))
    out.setdefault("merges", []).append({"command": command, "combinations": tuned})
    return out


def write(data: dict[str, Any], path: str | os.PathLike) -> Path:
    """Write tuned-gains ``data`` to ``path`` whole (``ipmj.files``: a temporary file renamed into
    place, so an interrupted write leaves the old file); returns the path."""
    return write_text(path, json.dumps(data, indent=1, sort_keys=False) + "\n")
