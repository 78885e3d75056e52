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

The spike rule (issue 32's decision): a search that did not converge is done all the same when
its best is an isolated spike, no neighbour at ``SPIKE_STEP`` (0.002 box units) within 1% of
it along ``LINES`` (6) random lines (``is_spike``). ``--mark FILE`` writes that finding into
the search's record of a gains file (``ended: "spike"`` and the neighbourhood's figures,
``mark_spike``), which ships it as the best found and says so (``ipmj.gains.sets.ending_note``).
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

__all__ = ["STEPS", "LINES", "SPIKE_STEP", "neighbourhood", "is_spike", "spike_record", "mark_spike", "summary_lines",
           "main"]

#: Steps along each line, box units (the box is ``UNIT`` = 10 wide; a later restart starts
#: ``START_SPREAD`` = 0.05 per coordinate from the best).
STEPS = (0.002, 0.005, 0.02, 0.05)
#: Random lines through the best (two neighbours each per step).
LINES = 6
#: The step of the spike rule, box units (no gain moves by more than 0.2%).
SPIKE_STEP = 0.002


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


def _at_spike_step(result: dict[str, Any]) -> dict[str, Any]:
    for entry in result["steps"]:
        if entry["step"] == SPIKE_STEP:
            return entry
    raise ValueError(f"the neighbourhood has no step of {SPIKE_STEP} box units (steps "
                     f"{[e['step'] for e in result['steps']]}): the spike rule needs it")


def is_spike(result: dict[str, Any], *, lines: int = LINES) -> bool:
    """Whether ``neighbourhood``'s ``result`` shows an isolated spike: at least ``lines`` lines,
    and none of the neighbours at ``SPIKE_STEP`` within the rule's agreement of the best."""
    entry = _at_spike_step(result)
    return len(entry["ratios"]) >= 2 * lines and entry["within"] == 0


def spike_record(result: dict[str, Any], *, lines: int, seed: int, command: str) -> dict[str, Any]:
    """What a search record keeps of a spike finding: the step, lines and seed of the
    directions, the best's cost, the neighbours' cost ratios to it and how many agree (0)."""
    entry = _at_spike_step(result)
    return {"step": SPIKE_STEP, "lines": lines, "seed": seed, "best": result["best"],
            "ratios": [round(r, 6) for r in entry["ratios"]], "within": entry["within"],
            "median_ratio": round(statistics.median(entry["ratios"]), 6), "command": command}


def mark_spike(data: dict[str, Any], family: str, configuration: str, task: str, spike: dict[str, Any]) -> dict[str, Any]:
    """``data`` (a gains file's contents) with that search's record marked ``ended: "spike"``
    and ``spike`` (``spike_record``); ``ValueError`` where the file has no record of it, or the
    search converged (it needs no spike). Returns a new dict."""
    import copy

    out = copy.deepcopy(data)
    record = out.get("search", {}).get(family, {}).get(configuration, {}).get(task)
    if not isinstance(record, dict):
        raise ValueError(f"the gains file has no search record of {family}/{configuration}/{task}")
    if record.get("converged"):
        raise ValueError(f"the {family}/{configuration}/{task} search converged: it needs no spike finding")
    record["ended"] = "spike"
    record["spike"] = spike
    return out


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
    """``python -m ipmj.tuning.neighbourhood FAMILY CONFIGURATION TASK [--lines N] [--jobs N]
    [--gains-file FILE] [--mark]``: the neighbourhood of that search's tuned gains, printed;
    with ``--mark``, a spike is written into the file's record of the search."""
    import json
    import shlex
    import sys
    from pathlib import Path

    from ipmj.gains import sets as gainsets
    from ipmj.tuning.driver import write

    ap = argparse.ArgumentParser(prog="python -m ipmj.tuning.neighbourhood", description=__doc__.splitlines()[0])
    ap.add_argument("family", choices=(*gainsets.FAMILIES, *gainsets.BEYOND_PAPER))
    ap.add_argument("configuration", choices=("upright", "hanging"))
    ap.add_argument("task", choices=("position", "velocity", "balance"))
    ap.add_argument("--lines", type=int, default=LINES, help=f"random lines through the best (default {LINES})")
    ap.add_argument("--seed", type=int, default=0, help="seed of the lines' directions (default 0)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    ap.add_argument("--gains-file", metavar="FILE", default=None,
                    help="a gains file of ipmj tune (default: the tuned gains in use)")
    ap.add_argument("--mark", action="store_true",
                    help="if the best is an isolated spike, record it in the gains file's search record")
    args = ap.parse_args(argv)
    if args.gains_file is not None:
        try:
            data = json.loads(Path(args.gains_file).read_text())
        except (OSError, ValueError) as exc:
            ap.error(f"cannot read --gains-file {args.gains_file}: {exc}")
    else:
        data = gainsets.tuned_gains()
    entry = data.get("gains", {}).get(args.family, {}).get(args.configuration, {}).get(args.task)
    if entry is None:
        ap.error(f"the tuned gains have no {args.family} {args.configuration} {args.task} search")
    if args.mark and args.gains_file is None:
        ap.error("--mark needs --gains-file (the file to write the finding into)")
    try:
        result = neighbourhood(args.family, args.configuration, args.task, entry, lines=args.lines, seed=args.seed,
                               jobs=args.jobs)
    except ValueError as exc:
        ap.error(str(exc))
    print(f"{args.family}/{args.configuration}/{args.task}, {args.lines} random lines (seed {args.seed}):")
    print("\n".join(summary_lines(result)))
    spike = is_spike(result, lines=args.lines)
    print(f"spike rule: {'an isolated spike' if spike else 'not a spike'} ("
          f"{'no' if spike else 'a'} neighbour at {SPIKE_STEP} box units agrees with the best to {AGREEMENT:.0%})")
    if args.mark:
        if not spike:
            print(f"{ap.prog}: not marked: the best is not an isolated spike", file=sys.stderr)
            return 1
        command = "python -m ipmj.tuning.neighbourhood " + shlex.join(argv if argv is not None else sys.argv[1:])
        try:
            data = mark_spike(data, args.family, args.configuration, args.task,
                              spike_record(result, lines=args.lines, seed=args.seed, command=command))
        except ValueError as exc:
            ap.error(str(exc))
        write(data, args.gains_file)
        print(f"marked in {args.gains_file}: ended = spike")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
