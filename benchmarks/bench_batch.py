"""Batched runs (``ipmj.loop.simulation``) against one run at a time, all from one run of this script.

1. In one process: the runs of a tuning generation (every candidate's runs over the task's
   conditions, ``ipmj.tuning.cost.tuning_runs``) one at a time (``run_scenario``, the native
   engine) and as one batch (``simulate_batch``); runs per second of each and their ratio,
   and a check that both gave the same runs (every array equal, bit for bit).
2. The tuner's throughput on 2 local workers: candidate evaluations per second of whole
   generations, each worker running its runs one at a time in batches of 4 (the tuner before
   ``ipmj.loop.simulation``) or batched (``ipmj.tuning.driver.split``, the tuner now); the ratio.

Every rate is the best of three turns, the two ways measured in turn (the machine is shared:
the best is the least disturbed).

Usage: python benchmarks/bench_batch.py [--quick] [--write-docs [DIR]]

``--quick`` (what the tests run): one turn of one generation, every run 1 s long: every path,
not the measurement. ``--write-docs`` also writes this run's results page
(``benchmarks/results_page.py``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # results_page, beside this script
import results_page  # noqa: E402

#: (family, configuration, task) of the generations measured: the slowest search of the full
#: tune (the hybrid's 15 parameters, 6 s runs) and LQR's balance.
PROBLEMS = (("hybrid", "upright", "velocity"), ("lqr", "upright", "balance"))


#: Horizon of every run with ``--quick``, s (short runs: every path, not the measurement).
QUICK_HORIZON = 1.0


def _generation(family: str, configuration: str, task: str, seed: int = 0, horizon: float | None = None):
    """A generation of candidates around the initial guess: ``(items, runs per candidate)``,
    the runs ``horizon`` s long (None: the tuner's own, ``ipmj.tuning.cost.horizon_for``)."""
    from ipmj.tuning import cost as tc
    from ipmj.tuning.problems import problem
    from ipmj.tuning.search import popsize

    runs = tc.tuning_runs(family, configuration, task, horizon=horizon)
    prob = problem(family, configuration, task, horizon=runs[0][0].horizon)
    rng = np.random.default_rng(seed)
    points = [np.clip(prob.initial() + 0.3 * rng.standard_normal(prob.dimension), 0.0, 10.0)
              for _ in range(popsize(prob.dimension))]
    return [(s, prob.gains(u)) for u in points for s, _ in runs], len(runs)


def in_process(repeats: int, horizon: float | None = None) -> dict[str, dict]:
    """Per problem: runs per second one at a time and batched, their ratio, and whether the
    runs were the same."""
    from ipmj.runs.scenario import run_scenario, run_scenarios

    out = {}
    for family, configuration, task in PROBLEMS:
        items, _ = _generation(family, configuration, task, horizon=horizon)
        scenarios, gains = [s for s, _ in items], [g for _, g in items]
        run_scenarios(scenarios[:2], gains=gains[:2])  # compile / load the engine, build the batch model
        run_scenarios(scenarios, gains=gains)
        single, batched = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            alone = [run_scenario(s, gains=g) for s, g in items]
            single.append(len(items) / (time.perf_counter() - t0))
            t0 = time.perf_counter()
            together = run_scenarios(scenarios, gains=gains)
            batched.append(len(items) / (time.perf_counter() - t0))
        same = all(np.array_equal(a.state, b.state) and np.array_equal(a.force_applied, b.force_applied, equal_nan=True)
                   and np.array_equal(a.internals, b.internals, equal_nan=True) and a.status == b.status
                   for a, b in zip(alone, together))
        ratio = max(batched) / max(single)
        print(f"{family}/{configuration}/{task}: {len(items)} runs of {items[0][0].horizon:g} s; one at a time "
              f"{max(single):.1f} runs/s, batched {max(batched):.1f} runs/s: ratio {ratio:.2f}; "
              f"the same runs bit for bit: {same}")
        out[f"{family}/{configuration}/{task}"] = {"single": max(single), "batched": max(batched), "ratio": ratio,
                                                   "same": same}
    return out


def on_workers(repeats: int, generations: int, horizon: float | None = None) -> dict[str, dict]:
    """Per problem: candidate evaluations per second on 2 workers each way, the ratio, and
    whether the costs were the same."""
    from ipmj.tuning import cost as tc
    from ipmj.tuning.driver import Evaluations, split

    summary = {}
    with Evaluations(jobs=2) as ev:
        for family, configuration, task in PROBLEMS:
            made = [_generation(family, configuration, task, seed=k, horizon=horizon) for k in range(generations)]
            gens = [items for items, _ in made]
            per = len(gens[0]) // made[0][1]  # candidates per generation
            ways = {"one at a time (batches of 4)": (tc.evaluate_singly, lambda items: [items[i:i + 4] for i in
                                                                                  range(0, len(items), 4)]),
                    "batched (split)": (tc.evaluate_batch, lambda items: split(items, 2))}
            for fn, cut in ways.values():  # warm both up: imports, engine, batch models in every worker
                for items in gens[:2]:
                    ev.map(fn, cut(items))
            rates: dict[str, list[float]] = {name: [] for name in ways}
            results = {}
            for _ in range(repeats):
                for name, (fn, cut) in ways.items():
                    t0 = time.perf_counter()
                    out = [r for items in gens for batch in ev.map(fn, cut(items)) for r in batch]
                    rates[name].append(generations * per / (time.perf_counter() - t0))
                    results[name] = [c for c, _ in out]
            a, b = (max(r) for r in rates.values())
            same = results["one at a time (batches of 4)"] == results["batched (split)"]
            print(f"{family}/{configuration}/{task} on 2 workers, {generations} generations of {per}: "
                  + ", ".join(f"{name} {max(r):.1f} evaluations/s" for name, r in rates.items())
                  + f": ratio {b / a:.2f}; the same costs: {same}")
            summary[f"{family}/{configuration}/{task}"] = {"single": a, "batched": b, "ratio": b / a, "same": same}
    return summary


def main(argv: list[str] | None = None) -> dict[str, dict]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help=f"one turn, fewer generations, runs of {QUICK_HORIZON:g} s")
    results_page.add_option(parser)
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else 3
    with results_page.recorded(__file__, __doc__, argv, args.write_docs, quick=args.quick):
        horizon = QUICK_HORIZON if args.quick else None
        return {"in_process": in_process(repeats, horizon),
                "workers": on_workers(repeats, 1 if args.quick else 6, horizon)}


if __name__ == "__main__":
    main()
