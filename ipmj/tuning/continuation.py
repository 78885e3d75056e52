"""Continue a search that its check beat: the check's box restart becomes one of its restarts.

A check (``ipmj.tuning.check``) is a box restart of the search's own cost from another stream of
its seed. Where it beat the search's best (or confirmed the best of a search that ran out of
restarts before it converged), the search as the rule runs it would have gone on from there: local restarts around the new best until two agree (``ipmj.tuning.search``).
A search that ran out of its budget after one of its own box restarts confirmed its best
(``search.confirmed``) but before its history stalled needs no check: it goes on from its own
best, as it would have with a larger budget, its record's restarts as they are. So
``continue_search`` rebuilds the search's state from its record (its restarts, its best-so-far
history per evaluation from the decimated one, its best point from its gains), appends the check
as a box restart, and runs ``search`` on from that state, with a Generator from a stream of its
own (``CONTINUE_STREAM``) and a fresh budget of the search's cap. The result is the record
``ipmj tune`` writes, with ``continued``: what it continued from.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ipmj.tuning import cost as tc
from ipmj.tuning.driver import Evaluations, population_cost, search_generator
from ipmj.tuning.problems import UNIT, problem
from ipmj.tuning.search import MAX_RESTARTS, agreeing, confirmed, popsize, search, undecimate

__all__ = ["CONTINUE_STREAM", "continue_search", "own_box_confirms"]

#: The last entry of a continuation's Generator seed (a check's is ``CHECK_STREAM``).
CONTINUE_STREAM = 33


def own_box_confirms(record: dict[str, Any], dimension: int) -> bool:
    """Whether ``record`` ended ``not converged`` with its restarts agreeing and one of its own
    box restarts confirming its best (``search.agreeing``, ``search.confirmed``): only its
    history had not stalled when its budget ran out (module docstring)."""
    restarts = record.get("restarts", [])
    return (record.get("ended") == "not converged" and agreeing(restarts)
            and confirmed(restarts, dimension=dimension))


def continue_search(family: str, configuration: str, task: str, record: dict[str, Any], gains: dict[str, Any], *,
                    seed: int, jobs: int = 1, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The search of ``record`` (with ``gains``, its best) continued from its ``check``, which
    must hold the check's point ``x`` (module docstring). Returns the new record, its ``gains``
    included (``ipmj.tuning.driver.tune_one``'s shape)."""
    check = record.get("check") or {}
    beaten = check.get("verdict") == "beaten" and "x" in check
    unfinished = check.get("verdict") == "confirmed" and record.get("ended") == "not converged"
    runs = tc.tuning_runs(family, configuration, task, horizon=record.get("horizon_s"))
    prob = problem(family, configuration, task, horizon=runs[0][0].horizon)
    n = prob.dimension
    own = not check and own_box_confirms(record, n)
    if not (beaten or unfinished or own):
        raise ValueError(f"{family}/{configuration}/{task}: only a search whose check beat it (the check's point "
                         "recorded), one that did not converge and whose check confirmed it, or one that ran out of "
                         "budget after its own box restart confirmed its best, can be continued")
    used = int(record["evaluations"])
    history = undecimate(record["history"], used)
    box = {k: v for k, v in check.items() if k not in ("verdict", "recorded_best", "wall_s", "command", "x")}
    if box:
        history += [min(history[-1], float(b)) for b in undecimate(box.pop("history", []) or [[1, box["best"]]],
                                                                   int(box["evaluations"]))]
    lam = popsize(n)
    # From the check's point where it beat the search, else from the search's own best.
    x0, best0 = (check["x"], check["best"]) if beaten else (prob.point(gains), record["cost"])
    prior = {"restarts": [*record["restarts"], *([box] if box else [])], "history": history,
             "x": np.asarray(x0, dtype=float),
             "best": float(best0), "first_cap": max(lam, int(record["budget_evaluations"]) // 2)}
    depth, earlier = 0, record.get("continued")
    while earlier:  # a continuation continued: a stream of its own again
        depth, earlier = depth + 1, earlier.get("previous")
    own = search_generator(seed, family, configuration, task).bit_generator.seed_seq.entropy
    rng = np.random.default_rng([*own, CONTINUE_STREAM] + ([depth] if depth else []))
    start = time.perf_counter()
    name = f"{family}/{configuration}/{task}"
    with Evaluations(jobs=jobs) as ev:
        best: dict[str, Any] = {}
        cost = population_cost(prob, runs, ev, best)
        cost([prob.point(gains), prior["x"]])  # the two bests so far: their gains and indices
        result = search(cost, prob.initial(), rng, evaluations=len(history) + int(record["budget_evaluations"]),
                        restarts=max(MAX_RESTARTS, len(prior["restarts"]) + 4), prior=prior,
                        progress=progress and (lambda msg: progress(f"{name} {msg.strip()}")))
        workers = ev.jobs
    wall = time.perf_counter() - start
    if progress:
        by = f"check {check['best']:.6g}" if check else "its own box restart"
        progress(f"{name}: continued from {record['cost']:.6g} ({by}) to {best['cost']:.6g}, "
                 f"{'converged' if result['converged'] else 'NOT converged'} ({wall:.0f} s)")
    return {**{k: v for k, v in record.items() if k not in ("check",)},
            "gains": best["gains"], "cost": best["cost"], "converged": result["converged"],
            "ended": "converged" if result["converged"] else "not converged",
            "evaluations": result["evaluations"], "runs": result["evaluations"] * len(runs),
            "at_bounds": [p.name for p, u in zip(prob.parameters, prob.point(best["gains"]))
                          if min(u, UNIT - u) < 0.01 * UNIT],
            "indices": best["indices"], "restarts": result["restarts"], "history": result["history"],
            "wall_s": round(float(record.get("wall_s", 0.0)) + float(check.get("wall_s", 0.0)) + wall, 3),
            "workers": workers,
            "continued": {"from_cost": record["cost"], "check_best": check.get("best"), "wall_s": round(wall, 3),
                          **({} if check else {"budget_only": True}),
                          "earlier_checks": record.get("earlier_checks", []),
                          **({"previous": record["continued"]} if "continued" in record else {})}}
