"""How long a time-optimal bound takes (``ipmj.bounds``), against issue 33's 20 s on 2 cores.

Each bound of issue 33's Done-when (hanging position and velocity, upright balance, 20 N) is
computed from scratch (no cache): the wall time of each, and ``ratio bound/goal``, the slowest
over the goal's 20 s (at most 1 meets it). Then each again with twice the hold after settling
(1 s): the same settling tick says the record after settling is long enough (on the upright
cart the record ends at rest, so the hold cannot matter there; a few ticks apart are IPOPT's
local optima).

Usage: python benchmarks/bench_bound.py [--quick] [--write-docs [DIR]]

``--quick`` (what the tests run): the hanging velocity bound alone, its time and its ratio.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # results_page, beside this script
import results_page  # noqa: E402

#: Issue 33's goal for one bound on 2 cores, s.
GOAL_S = 20.0
#: The bounds measured: (task, configuration).
BOUNDS = (("position", "hanging"), ("velocity", "hanging"), ("balance", "upright"))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the hanging velocity bound alone")
    results_page.add_option(parser)
    args = parser.parse_args(argv)
    with results_page.recorded(__file__, __doc__, argv, args.write_docs, quick=args.quick):
        return measure(quick=args.quick)


def measure(*, quick: bool) -> dict:
    from ipmj.bounds import BoundSpec, time_optimal

    result: dict = {"wall_s": {}, "ticks": {}, "hold_ticks": {}}
    for task, configuration in BOUNDS if not quick else (("velocity", "hanging"),):
        t0 = time.perf_counter()
        found = time_optimal(BoundSpec(task, configuration))
        wall = time.perf_counter() - t0
        result["wall_s"][task] = wall
        result["ticks"][task] = found.ticks
        print(f"{task}, {configuration}, 20 N: time-optimal settling time {found.settling_time:.3f} s "
              f"(lower bound {found.lower:.4f} s), {len(found.solves)} programs solved in {wall:.1f} s")
        if not quick:
            longer = time_optimal(BoundSpec(task, configuration, hold=1.0))
            result["hold_ticks"][task] = longer.ticks
            diff = longer.ticks - found.ticks
            print(f"  held 1 s after settling instead of 0.5 s: {longer.settling_time:.3f} s "
                  + ("(the same)" if diff == 0 else f"({diff:+d} ticks: another local optimum of IPOPT's; "
                                                     "the bound is an upper one)"))
    result["ratio"] = max(result["wall_s"].values()) / GOAL_S
    print(f"ratio bound/goal: {result['ratio']:.2f} (the slowest bound over {GOAL_S:g} s; goal <= 1)")
    return result


if __name__ == "__main__":
    main()
