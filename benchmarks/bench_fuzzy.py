"""Cost per call of skfuzzy's compute() against the compiled fuzzy evaluators, same process.

Run: ``python benchmarks/bench_fuzzy.py [--quick] [--write-docs [DIR]]``. Prints medians in
microseconds and the speed-ups of the Python evaluator (``CompiledFuzzyInference``) and of its
numba twin (``ipmj.loop.native.fuzzy``, what the native engine runs; goal 30,000x or more).
``--quick`` (what the tests run): every evaluator, a few calls each. ``--write-docs`` also
writes this run's results page (``benchmarks/results_page.py``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import warnings

import numpy as np

from ipmj.controllers.fuzzy import CompiledFuzzyInference, FuzzyPIDController, SkfuzzyEvaluator
from ipmj.loop.native.fuzzy import evaluate_grid
from ipmj.loop.native.lower import fuzzy_block

sys.path.insert(0, str(Path(__file__).resolve().parent))  # results_page, beside this script
import results_page  # noqa: E402

SKFUZZY_CALLS = 50
COMPILED_CALLS = 20_000
BATCH = 100  # compiled calls per timed batch: a few us each is close to the timer's resolution
NATIVE_REPEATS = 7
GOAL = 30_000


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a few calls of each evaluator: a smoke test")
    results_page.add_option(ap)
    args = ap.parse_args(argv)
    with results_page.recorded(__file__, __doc__, argv, args.write_docs, quick=args.quick):
        return measure(args)


def measure(args) -> dict:
    """Time every evaluator and print the medians and speed-ups (``main``'s measurement)."""
    sk_calls, compiled_calls, repeats = (3, 500, 2) if args.quick else (SKFUZZY_CALLS, COMPILED_CALLS, NATIVE_REPEATS)
    # numpy 2 deprecates skfuzzy's np.maximum(a, b, out) call; harmless here.
    warnings.filterwarnings("ignore", category=DeprecationWarning, module="skfuzzy")
    rng = np.random.default_rng(0)
    reference = SkfuzzyEvaluator()
    compiled = CompiledFuzzyInference()

    # Distinct inputs every call, in and beyond the universe, so skfuzzy's cache never hits.
    pts = rng.uniform(-1.5, 1.5, (sk_calls, 2)).tolist()
    reference(*pts[0])  # warm-up
    sim = reference.simulation
    names = (reference.rule_base.pi_error.name, reference.rule_base.error_change.name)
    sk = []
    for a, b in pts:
        sim.input[names[0]] = a
        sim.input[names[1]] = b
        t0 = time.perf_counter()
        sim.compute()  # only compute(): setting the inputs adds ~0.1 ms
        sk.append(time.perf_counter() - t0)
    sk_us = statistics.median(sk) * 1e6

    pts = rng.uniform(-1.5, 1.5, (compiled_calls, 2)).tolist()
    for a, b in pts[:BATCH]:
        compiled(a, b)  # warm-up
    per_call = []
    for k in range(0, compiled_calls, BATCH):
        chunk = pts[k:k + BATCH]
        t0 = time.perf_counter()
        for a, b in chunk:
            compiled(a, b)
        per_call.append((time.perf_counter() - t0) / len(chunk))
    comp_us = statistics.median(per_call) * 1e6

    # Controller on a noisy cart position: Δe mostly saturates, so it is a little cheaper.
    controller = FuzzyPIDController()
    state = np.zeros(4)
    xs = rng.normal(0.0, 0.05, compiled_calls).tolist()
    ctl = []
    for k in range(0, compiled_calls, BATCH):
        t0 = time.perf_counter()
        for x in xs[k:k + BATCH]:
            state[2] = x
            controller(0.0, state, 0.3)
        ctl.append((time.perf_counter() - t0) / BATCH)
    ctl_us = statistics.median(ctl) * 1e6

    # The numba twin, called in a compiled loop over the same kind of inputs (median of repeats).
    block = np.array(fuzzy_block(compiled), dtype=np.float64)
    n_out = len(compiled.rule_base.output.terms)
    a, b = rng.uniform(-1.5, 1.5, (2, compiled_calls))
    out, cuts = np.empty(compiled_calls), np.zeros(n_out)
    evaluate_grid(block, 0, a[:10], b[:10], out, cuts)  # loaded from the cache (or compiled) before timing
    nat = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        evaluate_grid(block, 0, a, b, out, cuts)
        nat.append((time.perf_counter() - t0) / compiled_calls)
    nat_us = statistics.median(nat) * 1e6

    print(f"skfuzzy ControlSystemSimulation.compute(): {sk_us:10.1f} us per call "
          f"(median of {sk_calls} calls)")
    print(f"CompiledFuzzyInference.__call__():         {comp_us:10.2f} us per call "
          f"(median over {compiled_calls} calls, batches of {BATCH})")
    print(f"FuzzyPIDController.__call__():             {ctl_us:10.2f} us per call")
    print(f"ipmj.loop.native.fuzzy.infer (numba):           {nat_us:10.3f} us per call "
          f"(median of {repeats} loops of {compiled_calls} calls)")
    print(f"speed-up of the Python evaluator: {sk_us / comp_us:,.0f}x")
    print(f"speed-up of the native evaluator: {sk_us / nat_us:,.0f}x (goal >= {GOAL:,}x)")
    return {"skfuzzy_us": sk_us, "python_us": comp_us, "native_us": nat_us, "speed_up": sk_us / nat_us}


if __name__ == "__main__":
    main()
