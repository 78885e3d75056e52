"""How fast the MPC can settle a table when settling is all that counts: the goal's question.

Issue 34's goal asks the tuned MPC to settle Tables IV and X within 1.15 times the time-optimal
bound. The shipped tune does not reach it, but that tune's cost (shared by every controller)
also prices overshoot, the ITAE, input noise and a heavier cart. This tool asks the narrower
question: with the nominal settling time of the table's own run as the only cost, searched by
CMA-ES over a box wider than the tune's (weights over more decades, horizons to 150 steps,
periods from 1 ms), how close to the bound does the MPC's formulation get? A run that fails or
never settles costs its duration plus 1 s. Nothing here is shipped as gains.

Prints, per table, the shipped tuned MPC's settling time and the best found, each over the
bound (``ipmj.bounds``: the upper bound, and the lower bound it certifies), with the best gains.
``--json ipmj/mpc/settling_floor.json`` writes what the report's "Beyond the paper: MPC" section
cites (``ipmj.mpc.settling_floor``): the shipped file is this command's at ``--evaluations 3000
--seed 0``.

Usage: python tools/mpc_settling_floor.py [--tables IV X] [--evaluations 1200] [--seed 0]
       [--quick] [--json FILE]

``--quick``: 2 generations per table (what the test runs).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

#: The search box: (name, low, high, log scale).
BOX = (("q_theta", 1e-4, 1e8, True), ("q_theta_dot", 1e-4, 1e7, True), ("q_x", 1e0, 1e14, True),
       ("q_x_dot", 1e-2, 1e12, True), ("q_integral", 1e-4, 1e10, True), ("horizon", 5, 150, False),
       ("period_ticks", 1, 20, False))
#: What a run that fails or never settles costs: its duration plus this, s.
PENALTY = 1.0


def gains_at(x) -> dict[str, float]:
    """The gains at ``x`` (the unit box, shape (7,)), horizon and period rounded to whole numbers."""
    out: dict[str, float] = {}
    for (name, lo, hi, log), u in zip(BOX, x):
        u = min(max(float(u), 0.0), 1.0)
        v = math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo))) if log else lo + u * (hi - lo)
        out[name] = int(round(v)) if not log else v
    return out


def settling(table_id: str, gains: dict[str, float] | None) -> float:
    """The nominal settling time (s) of the table's measure in its primary configuration, the
    MPC run with ``gains`` (None: its shipped tuned gains); inf where it fails or never settles."""
    from ipmj.indices.evaluation import evaluate
    from ipmj.experiments.tables import TABLES
    from ipmj.problem.tasks import task
    from ipmj.runs.scenario import Scenario, run_scenario

    t = TABLES[table_id]
    s = Scenario(controller="mpc", task=t.task, configuration=t.primary_configuration, condition="nominal",
                 gains="tuned")
    try:
        run = run_scenario(s, gains=gains)
    except (ValueError, RuntimeError):  # weights the Riccati equation refuses
        return math.inf
    result = evaluate(run, task(t.task), t.measure)
    ts = (result["indices"] or {}).get("settling_time")
    return float(ts) if ts is not None else math.inf


def search_table(table_id: str, *, evaluations: int, seed: int, generations: int | None = None) -> dict:
    """CMA-ES on the nominal settling time alone (module docstring) from the box's centre."""
    import cma
    import numpy as np

    from ipmj.bounds import BoundSpec
    from ipmj.bounds.cache import bound
    from ipmj.experiments.tables import FORCE_LIMIT, TABLES
    from ipmj.problem.tasks import task

    t = TABLES[table_id]
    duration = task(t.task).duration
    spec = BoundSpec(t.task, t.primary_configuration, force_limit=FORCE_LIMIT, condition="nominal")
    b = bound(spec)
    rng = np.random.default_rng(seed)
    es = cma.CMAEvolutionStrategy([0.5] * len(BOX), 0.3, {
        "seed": int(rng.integers(1, 2**31 - 1)), "bounds": [0.0, 1.0], "verbose": -9,
        "maxfevals": evaluations, "tolfun": 0.0, "tolflatfitness": 20})
    best, best_gains, used, gen = math.inf, None, 0, 0
    while not es.stop() and (generations is None or gen < generations):
        xs = es.ask()
        costs = []
        for x in xs:
            g = gains_at(x)
            ts = settling(table_id, g)
            costs.append(ts if math.isfinite(ts) else duration + PENALTY)
            if ts < best:
                best, best_gains = ts, g
        es.tell(xs, costs)
        used += len(xs)
        gen += 1
    shipped = settling(table_id, None)
    upper, lower = b["settling_time"], b.get("lower")
    return {"table": table_id, "configuration": t.primary_configuration, "task": t.task,
            "bound_s": upper, "lower_bound_s": lower, "shipped_tuned_s": shipped,
            "shipped_ratio": shipped / upper if math.isfinite(shipped) else None,
            "best_s": best if math.isfinite(best) else None,
            "best_ratio": best / upper if math.isfinite(best) else None,
            "best_gains": best_gains, "evaluations": used, "generations": gen, "seed": seed}


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tables", nargs="+", default=["IV", "X"], choices=["IV", "X"],
                        help="the goal's tables (default: both)")
    parser.add_argument("--evaluations", type=int, default=1200, help="CMA-ES evaluations per table")
    parser.add_argument("--seed", type=int, default=0, help="seed of the search's generator")
    parser.add_argument("--quick", action="store_true", help="2 generations per table")
    parser.add_argument("--json", type=Path, help="also write the results here")
    args = parser.parse_args(argv)
    if args.evaluations < 1:
        parser.error(f"--evaluations must be at least 1, got {args.evaluations}")
    out = []
    for tid in args.tables:
        r = search_table(tid, evaluations=args.evaluations, seed=args.seed, generations=2 if args.quick else None)
        out.append(r)
        best = "never settled" if r["best_s"] is None else f"{r['best_s']:.3f} s = {r['best_ratio']:.2f}x"
        shipped = "never settled" if r["shipped_ratio"] is None else \
            f"{r['shipped_tuned_s']:.3f} s = {r['shipped_ratio']:.2f}x"
        print(f"Table {tid} ({r['configuration']} {r['task']}): time-optimal bound {r['bound_s']:.3f} s "
              f"(lower bound {r['lower_bound_s']:.3f} s); shipped tuned MPC {shipped}; settling alone, "
              f"{r['evaluations']} evaluations: {best}")
        if r["best_gains"] is not None:
            print("  best gains: " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                               for k, v in r["best_gains"].items()))
    if args.json is not None:
        import datetime
        import shlex
        import sys

        command = "python tools/mpc_settling_floor.py " + " ".join(shlex.quote(a) for a in
                                                                  (sys.argv[1:] if argv is None else argv))
        doc = {"command": command.strip(), "date": datetime.date.today().isoformat(), "results": out}
        args.json.write_text(json.dumps(doc, indent=1) + "\n")
    return out


if __name__ == "__main__":
    main()
