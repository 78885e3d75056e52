"""Closed-loop cost of every controller family against bare ``mj_step``, both engines.

One process, one plant (Table I, upright, RK4), the balance task under the paper's noise
with the tuned gains (``bench_gains``: MRAC and fuzzy, tuned only on asking, take the tuned
hybrid's adaptive part and the tuned PID's gains as a unit-slope fuzzy PI+D; each holds it). For each family the whole ``simulate`` call is
timed, on the native engine (compiled law in MuJoCo's native callback, stepped in C) and on
the Python engine, against the bare C loop ``mj_step(model, data, nstep=N)`` over the same
number of steps, measured just before and just after it: each ratio is that of one run to
the mean of its two neighbouring bare loops; the median of the repeats is printed, with the
quartiles of the repeats beside it (the spread of this machine's noise).
Times are the process's CPU time (``time.process_time``): on a shared machine, wall time
also counts the other processes. Then the per-run set-up of ``run_scenario``: the time of a
one-tick scenario minus one bare step, per family, median over the repeats and the four
conditions. The callback is compiled (or loaded from its cache) before anything is timed.

    python benchmarks/bench_closed_loop.py [--duration 20] [--repeats 11]
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import time

# One BLAS thread, as in the reproduction's workers: after a controller's design (a BLAS call)
# OpenBLAS's idle threads spin for a while, and CPU time counts them.
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import ipmj  # noqa: E402,F401  (MUJOCO_GL before mujoco)
import mujoco  # noqa: E402

from ipmj.conditions import CONDITIONS, condition
from ipmj.build import build_controller
from ipmj.gainsets import FAMILIES
from ipmj.params import TABLE_I
from ipmj.plant import CartPolePlant
from ipmj.references import task
from ipmj.gainsets import tuned_gain_sets
from ipmj.scenario import Scenario, run_scenario
from ipmj.sim import simulate

GOAL_RATIO = 1.15
GOAL_SETUP_MS = 1.0


clock = time.process_time


def bare(plant: CartPolePlant, steps: int) -> float:
    """Seconds per step of the bare C loop."""
    plant.reset()
    t0 = clock()
    mujoco.mj_step(plant.model, plant.data, nstep=steps)
    return (clock() - t0) / steps


#: Output scale of the fuzzy PI+D built from the tuned PID (N; inputs 1/that: unit slope, wide
#: enough not to saturate under the noise).
FUZZY_OUTPUT_SCALE = 300.0


def bench_gains(family: str) -> dict:
    """The gains of ``family`` for the upright balance task (module docstring), JSON form."""
    from ipmj.gainsets import FuzzyGains, GainSet, resolve

    if (family, "upright", "balance") in tuned_gain_sets():
        return resolve(family, "tuned", "balance", "upright").as_dict()
    if family == "mrac":
        hybrid = resolve("hybrid", "tuned", "balance", "upright")
        return GainSet("mrac", {r: c.adaptive for r, c in hybrid.channels.items()}).as_dict()
    pid = resolve("pid", "tuned", "balance", "upright")
    k = FUZZY_OUTPUT_SCALE
    return GainSet("fuzzy", {r: FuzzyGains(c.kp, c.ki, c.kd, 1.0 / k, 1.0 / k, k)
                             for r, c in pid.channels.items()}).as_dict()


def closed(plant: CartPolePlant, family: str, duration: float, engine: str) -> float:
    """Seconds per step of a whole closed-loop run of ``family`` on ``engine``."""
    s = Scenario(controller=family, task="balance", condition="disturbance", configuration="upright", gains="tuned")
    t, cond = task(s.task), condition(s.condition)
    controller = build_controller(family, bench_gains(family), task_name=s.task, configuration=s.configuration)
    gc.collect()
    gc.disable()  # as timeit does: a collection of the previous runs' garbage is not this run's cost
    try:
        t0 = clock()
        run = simulate(plant, controller, reference=t.reference, duration=duration, disturbance=cond.disturbance,
                       seed=0, angle_limit=t.angle_limit, track_limit=t.track_limit, engine=engine)
        elapsed = clock() - t0
    finally:
        gc.enable()
    assert run.status == "completed", (family, engine, run.reason)
    return elapsed / (len(run) * round(0.001 / plant.timestep))


def setup_cost(family: str, plant: CartPolePlant) -> float:
    """Seconds of ``run_scenario`` beyond its physics, for a one-tick run (median over conditions)."""
    costs = []
    for name in CONDITIONS:
        s = Scenario(controller=family, task="balance", condition=name, configuration="upright",
                     gains="tuned" if (family, "upright", "balance") in tuned_gain_sets() else "paper", duration=0.001)
        t0 = clock()
        run_scenario(s)
        costs.append(clock() - t0)
    return statistics.median(costs) - bare(plant, 1)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run")
    parser.add_argument("--repeats", type=int, default=11)
    args = parser.parse_args(argv)
    plant = CartPolePlant(TABLE_I, configuration="upright")
    steps = round(args.duration / plant.timestep)
    t0 = time.perf_counter()
    for family in FAMILIES:  # compile or load the callback, warm every path
        closed(plant, family, 0.01, "native")
        run_scenario(Scenario(controller=family, task="balance", configuration="upright", duration=0.001,
                              gains="tuned" if (family, "upright", "balance") in tuned_gain_sets() else "paper"))
    warm = time.perf_counter() - t0
    times: dict[tuple[str, str], list[float]] = {}
    ratios: dict[tuple[str, str], list[float]] = {}
    setups: dict[str, list[float]] = {f: [] for f in FAMILIES}
    bares = []
    for _ in range(args.repeats):
        for family in FAMILIES:
            for engine in ("native", "python"):
                before = bare(plant, steps)
                c = closed(plant, family, args.duration, engine)
                after = bare(plant, steps)
                bares += [before, after]
                times.setdefault((family, engine), []).append(c)
                ratios.setdefault((family, engine), []).append(2.0 * c / (before + after))
            setups[family].append(setup_cost(family, plant))
    b = statistics.median(bares)
    print(f"RK4, {steps} steps per run ({args.duration:g} s balance under noise, tuned gains), "
          f"{args.repeats} interleaved repeats, CPU time, medians; warm-up {warm:.2f} s")
    print(f"bare mj_step(nstep={steps}): {b * 1e6:.2f} us/step")
    result = {"bare_us": b * 1e6, "ratios": {}, "python_ratios": {}, "setup_ms": {}}
    for family in FAMILIES:
        n, p = statistics.median(times[(family, "native")]), statistics.median(times[(family, "python")])
        rn, rp = statistics.median(ratios[(family, "native")]), statistics.median(ratios[(family, "python")])
        result["ratios"][family] = rn
        result["python_ratios"][family] = rp
        q1, _, q3 = statistics.quantiles(ratios[(family, "native")], n=4) if args.repeats > 1 else (rn, rn, rn)
        print(f"ratio {family}: {rn:.3f}   (quartiles {q1:.3f}-{q3:.3f}; native {n * 1e6:.2f} us/step; "
              f"python engine: ratio {rp:.2f}, {p * 1e6:.2f} us/step)")
    worst = max(result["ratios"].values())
    print(f"worst native ratio {worst:.3f} (goal <= {GOAL_RATIO})")
    for family in FAMILIES:
        result["setup_ms"][family] = statistics.median(setups[family]) * 1e3
    print("run_scenario set-up per run: " + ", ".join(f"{f} {v:.3f} ms" for f, v in result["setup_ms"].items())
          + f" (goal <= {GOAL_SETUP_MS} ms)")
    return result


if __name__ == "__main__":
    main()
