"""Run the searches: one or all combinations, their evaluations in parallel, and the gains file.

Every candidate's runs (``ipmj.tuning.cost.tuning_runs``) of a whole CMA-ES population go out
together through one function, :meth:`Evaluations.map` (batches of ``(Scenario, gains)`` to
``ipmj.tuning.cost.evaluate_batch``), on ``jobs`` local processes (spawned; they ignore SIGINT:
a Ctrl-C reaches the whole process group and only the parent acts on it) or, with
``backend="ray"``, through ``ipmj.runs.backends.map_batches``.
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import os
import time
import zlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ipmj import settings as job_settings
from ipmj.files import write_text
from ipmj.gains.sets import BEYOND_PAPER, FAMILIES, channels_for
from ipmj.problem.tasks import ALL_TASKS, TASKS
from ipmj.tuning import cost as tc
from ipmj.tuning.problems import UNIT, problem
from ipmj.tuning.search import MAX_RESTARTS, default_evaluations, search

__all__ = ["Evaluations", "BACKENDS", "PRIMARY", "TUNED_FAMILIES", "order", "population_cost", "search_generator",
           "tune_one", "tune_all",
           "merge", "write"]

#: Where the evaluations run.
BACKENDS = ("local", "ray")
#: The primary tables' families and (configuration, task): tuned first.
PRIMARY = {"families": ("hybrid", "lqr", "pid"),
           "problems": (("hanging", "position"), ("hanging", "velocity"), ("upright", "balance"))}
#: The families of the full tune (``ipmj tune`` without ``--controllers``), those the shipped
#: gains file holds: all five, the primary tables' first (``order``), and ipmj's own plug-ins
#: beyond the paper (``ipmj.gains.sets.BEYOND_PAPER``: the MPC and the trajectory tracker).
TUNED_FAMILIES = (*FAMILIES, *BEYOND_PAPER)
#: Most runs per batch sent to a worker (one model holds a batch's runs: ``ipmj.loop.simulation.simulate_batch``).
BATCH_RUNS = 64
#: Batches per worker of a generation's runs: two, so that workers share a population evenly
#: when some candidates fall early.
BATCHES_PER_WORKER = 2


def split(items: list, workers: int) -> list[list]:
    """``items`` in consecutive batches of nearly equal size: ``BATCHES_PER_WORKER`` per
    worker (one batch with one worker), none larger than ``BATCH_RUNS``."""
    if not items:
        return []
    parts = 1 if workers <= 1 else BATCHES_PER_WORKER * workers
    parts = max(parts, math.ceil(len(items) / BATCH_RUNS))
    parts = min(parts, len(items))
    size, extra = divmod(len(items), parts)
    out, start = [], 0
    for p in range(parts):
        end = start + size + (1 if p < extra else 0)
        out.append(items[start:end])
        start = end
    return out


def _cpu_seconds() -> float:
    import resource

    return sum(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                  resource.getrusage(resource.RUSAGE_CHILDREN)))


class Evaluations:
    """Where the runs go: in this process (``jobs == 1``), a local pool of ``jobs`` spawned
    processes, or the Ray backend. A context manager (the pool lives inside it)."""

    def __init__(self, *, jobs: int = 1, backend: str = "local", address: str | None = None) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(BACKENDS)}; got {backend!r}")
        if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
            raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
        self.jobs, self.backend, self.address = jobs, backend, address
        self._pool = None

    def __enter__(self) -> "Evaluations":
        if self.backend == "ray":
            from ipmj.runs import backends  # the sweeps' backends (Ray), imported only when asked for

            # One Ray pool for the whole tune: starting or joining an instance costs seconds.
            self._pool = backends.open_pool("ray", jobs=self.jobs, address=self.address)
        elif self.jobs > 1:
            from ipmj.runs.backends import spawn_pool

            self._pool = spawn_pool(self.jobs)  # as the sweeps' pools: one BLAS thread, SIGINT ignored
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.terminate()
            if self.backend == "local":
                self._pool.join()
            self._pool = None

    def map(self, fn: Callable[[list], list], batches: list[list]) -> list[list]:
        """``[fn(batch) for batch in batches]``, in order, wherever the runs go."""
        if self._pool is None:
            return [fn(b) for b in batches]
        if self.backend == "ray":
            # Ray hands results back as they finish: put them back in the batches' order.
            order = {self._pool.submit(fn, b): i for i, b in enumerate(batches)}
            out: list[Any] = [None] * len(batches)
            while self._pool.pending:
                ticket, result = self._pool.next_done()
                out[order[ticket]] = result
            return out
        return self._pool.map(fn, batches, chunksize=1)


def population_cost(prob, runs, evaluations: Evaluations, best: dict[str, Any]):
    """The cost function a search minimises: points of ``prob``'s box (a population, shapes
    (n,)) -> their candidate costs over ``runs`` (``ipmj.tuning.cost.tuning_runs``), run on
    ``evaluations``; ``best`` is updated in place with the lowest cost seen, its gains and indices."""
    weights = [w for _, w in runs]

    def cost(points: list[np.ndarray]) -> list[float]:
        gains = [prob.gains(u) for u in points]
        items = [(s, g) for g in gains for s, _ in runs]
        results = [r for batch in evaluations.map(tc.evaluate_batch, split(items, evaluations.jobs)) for r in batch]
        out = []
        for k, g in enumerate(gains):
            mine = results[k * len(runs):(k + 1) * len(runs)]
            j = tc.candidate_cost(mine, weights)
            if j < best.get("cost", np.inf):
                best.update(cost=j, gains=g, indices={s.condition + ("" if s.condition != "disturbance" else
                                                                      f"/seed {s.seed}"): info
                                                      for (s, _), (_, info) in zip(runs, mine)})
            out.append(j)
        return out

    return cost


def search_generator(seed: int, family: str, configuration: str, task: str) -> np.random.Generator:
    """The seeded Generator of one search of tune ``seed`` (``ipmj.tuning.check`` draws its
    box restart from another stream of it)."""
    # One Generator per search, from the tune's seed and the combination alone: a search's
    # result does not depend on which other combinations were tuned with it, nor in what order.
    # A plug-in spec: a number of its own from its text (crc32: the same in every process).
    which = FAMILIES.index(family) if family in FAMILIES else len(FAMILIES) + zlib.crc32(family.encode())
    # ALL_TASKS begins with the paper's TASKS: their searches' streams are those they always had.
    return np.random.default_rng([seed, which, ("upright", "hanging").index(configuration),
                                  tuple(ALL_TASKS).index(task)])


def tune_one(family: str, configuration: str, task: str, *, evaluations: int | None = None,
             restarts: int = MAX_RESTARTS, horizon: float | None = None, seed: int = 0, jobs: int = 1,
             backend: str = "local", address: str | None = None, pool: Evaluations | None = None,
             progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """One search (``ipmj.tuning``): the best gains, its cost and indices, and the search record.

    Args:
        evaluations: cap on candidate evaluations (each ``len(tuning_runs)`` runs); None:
            ``default_evaluations`` of the problem's dimension.
        restarts: most CMA-ES restarts. horizon: s, of every run (default ``horizon_for``).
        seed: of the search's Generator.
        jobs, backend, address: where the runs go (``Evaluations``), unless ``pool`` (an
            open ``Evaluations``) is given.
    """
    runs = tc.tuning_runs(family, configuration, task, horizon=horizon)
    prob = problem(family, configuration, task, horizon=runs[0][0].horizon)
    cap = default_evaluations(prob.dimension) if evaluations is None else int(evaluations)
    start = time.perf_counter()
    # A pool lent by tune_all stays open for the next search.
    with contextlib.nullcontext(pool) if pool is not None else Evaluations(jobs=jobs, backend=backend,
                                                                           address=address) as ev:
        best: dict[str, Any] = {}  # the initial guess first: the result if no generation fits the cap
        initial_cost = population_cost(prob, runs, ev, best)([prob.initial()])[0]
        rng = search_generator(seed, family, configuration, task)
        name = f"{family}/{configuration}/{task}"
        result = search(population_cost(prob, runs, ev, best), prob.initial(), rng, evaluations=cap,
                        restarts=restarts, progress=progress and (lambda msg: progress(f"{name} {msg.strip()}")))
        workers = ev.jobs
    wall = time.perf_counter() - start
    if progress:
        progress(f"{family}/{configuration}/{task}: cost {initial_cost:.4g} -> {best['cost']:.6g} in "
                 f"{result['evaluations']} evaluations, {len(result['restarts'])} restarts, "
                 f"{'converged' if result['converged'] else 'NOT converged'} ({wall:.0f} s)")
    return {"gains": best["gains"], "cost": best["cost"], "initial_cost": initial_cost,
            "converged": result["converged"],
            # How it ended (ipmj.gains.sets.ENDINGS); a spike is marked later, by ipmj.tuning.neighbourhood.
            "ended": "converged" if result["converged"] else "not converged",
            "evaluations": result["evaluations"],
            "runs": result["evaluations"] * len(runs), "budget_evaluations": cap, "max_restarts": restarts,
            "horizon_s": runs[0][0].horizon, "dimension": prob.dimension, "parameters": prob.names,
            # Parameters that ended within 1% of the box's edge: their optimum may lie beyond the bounds.
            "at_bounds": [p.name for p, u in zip(prob.parameters, prob.point(best["gains"]))
                          if min(u, UNIT - u) < 0.01 * UNIT],
            "indices": best["indices"],
            "restarts": result["restarts"], "history": result["history"],
            "wall_s": round(wall, 3), "workers": workers, "backend": backend}


def problem_key(family: str, configuration: str, task: str) -> tuple:
    """What makes two searches the same search: the family, the configuration, the loops (or
    LQR's output), the reference, the start, the limits, the conditions and the cost's terms."""
    t = ALL_TASKS[task]
    return (family, configuration, channels_for(task, configuration) if family != "lqr" else t.output, t.reference,
            t.start, t.angle_limit, t.track_limit, tc.conditions_for(task), task == "balance", t.bands)


def order(families: Sequence[str], configurations: Sequence[str], tasks: Sequence[str]) -> list[tuple[str, str, str]]:
    """The combinations in the order they are tuned: the primary tables' families on their
    primary configurations first (``PRIMARY``), then those families' other combinations, then
    the other families; within each group, the order asked for."""
    combos = list(dict.fromkeys((f, c, t) for f in families for c in configurations for t in tasks))

    def rank(combo):
        f, c, t = combo
        primary_family = f in PRIMARY["families"]
        return (0 if primary_family and (c, t) in PRIMARY["problems"] else 1 if primary_family else 2)

    return sorted(combos, key=rank)


def tune_all(*, families: Sequence[str] = TUNED_FAMILIES, configurations: Sequence[str] = ("upright", "hanging"),
             tasks: Sequence[str] = tuple(TASKS), evaluations: int | None = None, restarts: int = MAX_RESTARTS,
             horizon: float | None = None, seed: int = 0, jobs: int = 1, backend: str = "local",
             address: str | None = None, command: str = "ipmj tune",
             progress: Callable[[str], None] | None = print) -> dict[str, Any]:
    """Tune every combination (``order``) and return the gains file's contents."""
    combos, aliases, seen = [], {}, {}
    for f, c, t in order(families, configurations, tasks):
        key = problem_key(f, c, t)
        if key in seen:  # the same search: searched once, its result shared
            aliases[(f, c, t)] = seen[key]
        else:
            seen[key] = (f, c, t)
            combos.append((f, c, t))
    results: dict[tuple, dict] = {}
    start, cpu0 = time.perf_counter(), _cpu_seconds()
    with Evaluations(jobs=jobs, backend=backend, address=address) as pool:
        for i, (f, c, t) in enumerate(combos):
            results[(f, c, t)] = tune_one(f, c, t, evaluations=evaluations, restarts=restarts, horizon=horizon,
                                          seed=seed, pool=pool, backend=backend, progress=progress)
    wall, cpu = time.perf_counter() - start, _cpu_seconds() - cpu0  # the local workers have been reaped
    for alias, source in aliases.items():
        results[alias] = {**results[source], "same_problem_as": "/".join(source)}
    gains: dict[str, Any] = {}
    record: dict[str, Any] = {}
    for (f, c, t), res in sorted(results.items()):
        gains.setdefault(f, {}).setdefault(c, {})[t] = res["gains"]
        record.setdefault(f, {}).setdefault(c, {})[t] = {k: v for k, v in res.items() if k != "gains"}
    return {
        "description": "Tuned gain sets of ipmj, written by `ipmj tune` (ipmj/tuning): CMA-ES with restarts, the "
                       "same robust cost, actuator limit and convergence rule for every controller.",
        "command": command,
        "cost": {**tc.describe(), **({} if horizon is None else {"horizon_s": horizon}),
                 **job_settings.current().judging(),  # a band other than 2%, where the job judged in one
                 "optimizer": "CMA-ES (cma) on log parameters in a box, restarts; ipmj.tuning.search",
                 "convergence": "a restart stops when its best improved < 0.1% over its last 30% of evaluations; a "
                                "search has converged when its best and another restart agree within 1%",
                 "budget_evaluations": evaluations or "default_evaluations(dimension)", "max_restarts": restarts,
                 "seed": seed},
        # cpu_s: this process and its (local) workers: what an idle machine would need, spread over the workers.
        "wall_s": round(wall, 3), "cpu_s": round(cpu, 3), "workers": jobs, "backend": backend,
        "gains": gains,
        "search": record,
    }


def merge(old: dict[str, Any], new: dict[str, Any], *, command: str) -> dict[str, Any]:
    """``old`` (a tuned-gains file's contents) with the combinations ``new`` tuned replaced.

    Every other entry of ``old`` is kept as it was, its top-level records (description, cost,
    command) included; each new search record carries its own caps and convergence, and the
    merge is listed under ``merges`` (``command``, the combinations and, where ``new`` has them, its
    ``wall_s``, ``cpu_s`` and ``workers``). Returns a new dict."""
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
    # The merge's own time and workers, where ``new`` records them (tune_all does).
    out.setdefault("merges", []).append({"command": command, "combinations": tuned,
                                         **{k: new[k] for k in ("wall_s", "cpu_s", "workers") if k in new}})
    return out


def write(data: dict[str, Any], path: str | os.PathLike) -> Path:
    """Write tuned-gains ``data`` to ``path`` whole (``ipmj.files``: a temporary file renamed into
    place, so an interrupted write leaves the old file); returns the path."""
    return write_text(path, json.dumps(data, indent=1, sort_keys=False) + "\n")
