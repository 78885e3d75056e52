"""How sharp a search's optimum is: its cost on random lines through the best point.

The convergence rule (``ipmj.tuning.search``) asks a later restart, started near the best, to
stall within 1% of it. That presumes a basin: points near the best cost little more. The
cost's settling time is piecewise constant in the gains (``ipmj.tuning.cost``), so an optimum
can instead be a spike, a point where every run's last peak just fits its 2% band, with
every neighbour one step of that time higher. No restart re-finds such a point except by
landing on it, so its search cannot converge by that rule however long it runs.

``neighbourhood`` evaluates the tuning cost at the tuned gains and at ``best +- step * d`` for
``lines`` random unit directions ``d`` (box units, ``ipmj.tuning.problems``: a gain's four
decades span the box's 10 units, so a step of 0.002 changes no gain by more than 0.2%), from
one seeded ``numpy.random.Generator``. Per step it gives the neighbours' costs relative to the best and
how many lie within the rule's 1% agreement. ``python -m ipmj.tuning.neighbourhood FAMILY
CONFIGURATION TASK`` prints it for a search of the shipped gains.
"""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Sequence
from typing import Any

import numpy as np

from ipmj.tuning import cost as tc
from ipmj.tuning.driver import Evaluations, population_cost
from ipmj.tuning.problems import UNIT, problem
from ipmj.tuning.search import AGREEMENT

__all__ = ["STEPS", "LINES", "neighbourhood", "summary_lines", "main"]

#: Steps along each line, box units (the box is ``UNIT`` = 10 wide; a later restart starts
#: ``START_SPREAD`` = 0.05 per coordinate from the best).
STEPS = (0.002, 0.005, 0.02, 0.05)
#: Random lines through the best (two neighbours each per step).
LINES = 6


def neighbourhood(family: str, configuration: str, task: str, gains: dict[str, Any], *,
                  steps: Sequence[float] = STEPS, lines: int = LINES, seed: int = 0, jobs: int = 1,
                  horizon: float | None = None) -> dict[str, Any]:
    """The tuning cost at ``gains`` (gain data of ``family``'s search of ``configuration`` and
    ``task``) and at its neighbours (module docstring).

    Returns ``{"best", "steps": [{"step", "costs", "ratios", "within"}], "point"}``: the cost
    at ``gains``; per step its ``2 * lines`` neighbours' costs, their ratios to the best and
    how many are within ``AGREEMENT`` of it; the point of ``gains`` in the box (shape (n,)).
    """
    if lines < 1 or not steps or any(not 0 < s < UNIT for s in steps):
        raise ValueError(f"lines must be at least 1 (got {lines}) and every step in (0, {UNIT}) box units "
                         f"(got {list(steps)})")
    runs = tc.tuning_runs(family, configuration, task, horizon=horizon)
    prob = problem(family, configuration, task, horizon=runs[0][0].horizon)
    u0 = prob.point(gains)
    rng = np.random.default_rng(seed)
    directions = rng.standard_normal((lines, prob.dimension))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    points = [u0] + [np.clip(u0 + sign * s * d, 0.0, UNIT) for s in steps for d in directions for sign in (1, -1)]
    with Evaluations(jobs=jobs) as ev:
        costs = population_cost(prob, runs, ev, {})(points)
    best = costs[0]
    out = []
    for k, s in enumerate(steps):
        mine = costs[1 + 2 * lines * k:1 + 2 * lines * (k + 1)]
        ratios = [c / best for c in mine]
        out.append({"step": s, "costs": mine, "ratios": ratios,
                    "within": sum(1 for c in mine if abs(c - best) <= AGREEMENT * abs(best))})
    return {"best": best, "steps": out, "point": u0}


def summary_lines(result: dict[str, Any]) -> list[str]:
    """``neighbourhood``'s result as printed lines: per step the neighbours' cost ratios to
    the best (least, median, most) and how many agree with it within the rule's 1%."""
    lines = [f"cost at the tuned gains: {result['best']:.6g}"]
    for s in result["steps"]:
        r = s["ratios"]
        lines.append(f"step {s['step']:g} box units: neighbours cost x{min(r):.3f} to x{max(r):.3f} the best "
                     f"(median x{statistics.median(r):.3f}); {s['within']} of {len(r)} within "
                     f"{AGREEMENT:.0%}")
    return lines


def main(argv: list[str] | None = None) -> int:
    """``python -m ipmj.tuning.neighbourhood FAMILY CONFIGURATION TASK [--lines N] [--jobs N]``:
    the neighbourhood of that search's shipped tuned gains, printed."""
    from ipmj import gainsets

    ap = argparse.ArgumentParser(prog="python -m ipmj.tuning.neighbourhood", description=__doc__.splitlines()[0])
    ap.add_argument("family", choices=gainsets.FAMILIES)
    ap.add_argument("configuration", choices=("upright", "hanging"))
    ap.add_argument("task", choices=("position", "velocity", "balance"))
    ap.add_argument("--lines", type=int, default=LINES, help=f"random lines through the best (default {LINES})")
    ap.add_argument("--seed", type=int, default=0, help="seed of the lines' directions (default 0)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    args = ap.parse_args(argv)
    entry = gainsets.tuned_gains()["gains"].get(args.family, {}).get(args.configuration, {}).get(args.task)
    if entry is None:
        ap.error(f"the tuned gains have no {args.family} {args.configuration} {args.task} search")
    try:
        result = neighbourhood(args.family, args.configuration, args.task, entry, lines=args.lines, seed=args.seed,
                               jobs=args.jobs)
    except ValueError as exc:
        ap.error(str(exc))
    print(f"{args.family}/{args.configuration}/{args.task}, {args.lines} random lines (seed {args.seed}):")
    print("\n".join(summary_lines(result)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
