"""Closed-loop cost of every controller family against bare ``mj_step``, both engines.

One process, one plant (Table I, upright, RK4), the balance task under the paper's noise
with each family's own shipped tuned gains (``ipmj/tuned_gains.json``), and each plug-in of
``--controller`` (default: the sliding-mode example, whose compiled step the native engine
calls, with its own defaults, and ipmj's MPC with its shipped tuned gains: its horizon and
period, and so the cost of its QPs, are the tuned ones). For each controller the whole ``simulate`` call is
timed, on the native engine (compiled law in MuJoCo's native callback, stepped in C) and on
the Python engine, against the bare C loop ``mj_step(model, data, nstep=N)`` over the same
number of steps, measured just before and just after it: each ratio is that of one run to
the mean of its two neighbouring bare loops; the median of the repeats is printed, with the
quartiles of the repeats beside it (the spread of this machine's noise).
Times are the process's CPU time (``time.process_time``): on a shared machine, wall time
also counts the other processes. Then the per-run set-up of ``run_scenario``: the time of a
one-tick scenario minus one bare step, per family, median over the repeats and the four
conditions, printed in bare steps (a ratio, as the closed loop's: goal 100 or fewer) and in
ms. The callback is compiled (or loaded from its cache) before anything is timed.

    python benchmarks/bench_closed_loop.py [--quick] [--duration 20] [--repeats 11] [--controller SPEC ...]
                                           [--write-docs [DIR]]

``--quick`` (what the tests run): the same 20 s runs of every family on both engines, to the
end, once each, and the set-up once per condition: every path measured, no statistics.
``--write-docs`` also writes this run's results page (``benchmarks/results_page.py``).
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import sys
import time
from pathlib import Path

# One BLAS thread, as in the reproduction's workers: after a controller's design (a BLAS call)
# OpenBLAS's idle threads spin for a while, and CPU time counts them.
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import ipmj  # noqa: E402,F401  (MUJOCO_GL before mujoco)
import mujoco  # noqa: E402

from ipmj.problem.conditions import CONDITIONS, condition
from ipmj.gains.build import build_controller
from ipmj.gains.sets import BEYOND_PAPER, FAMILIES, default_gain_set, resolve
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import CartPolePlant
from ipmj.problem.tasks import task
from ipmj.runs.scenario import Scenario, run_scenario, scenario_run
from ipmj.loop.simulation import simulate

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # examples/ from any working folder
sys.path.insert(0, str(Path(__file__).resolve().parent))  # results_page, beside this script
import results_page  # noqa: E402

GOAL_RATIO = 1.15
#: The MPC's goal (issue 34), at its tuned horizon and period: it solves a QP each period.
GOAL_MPC_RATIO = 1.3
#: The plug-ins measured by default, each a compiled step through MuJoCo's callback: an example's,
#: and ipmj's MPC (``mpc``: ``ipmj.mpc.plugin``, with its shipped tuned gains, its QP solved each
#: period by the compiled solver), and ipmj's trajectory tracker (``trajectory``: ``ipmj.trajectory``,
#: a table look-up, one matrix-vector product and a saturation per tick).
PLUGINS = ("examples.sliding_mode:SlidingMode", "mpc", "trajectory")
#: The trajectory tracker's goal (issue 46), native engine.
GOAL_TRAJECTORY_RATIO = 1.1
GOAL_SETUP_STEPS = 100.0


clock = time.process_time


def bare(plant: CartPolePlant, steps: int) -> float:
    """Seconds per step of the bare C loop."""
    plant.reset()
    t0 = clock()
    mujoco.mj_step(plant.model, plant.data, nstep=steps)
    return (clock() - t0) / steps


def closed(plant: CartPolePlant, family: str, duration: float, engine: str) -> float:
    """Seconds per step of a whole closed-loop run of ``family`` on ``engine``."""
    s = Scenario(controller=family, task="balance", condition="disturbance", configuration="upright",
                 gains=default_gain_set(family))
    t, cond = task(s.task), condition(s.condition)
    if family in FAMILIES:
        gains = resolve(family, "tuned", s.task, s.configuration).as_dict()
        controller = build_controller(family, gains, task_name=s.task, configuration=s.configuration)
    else:  # a plug-in: built as every run builds it (its compiled step checked once)
        controller = scenario_run(s).controller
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


def one_tick_scenario(family: str) -> float:
    """Seconds of a one-tick ``run_scenario`` (median over the conditions): its set-up and one step."""
    costs = []
    for name in CONDITIONS:
        s = Scenario(controller=family, task="balance", condition=name, configuration="upright",
                     gains=default_gain_set(family), duration=0.001)
        t0 = clock()
        run_scenario(s)
        costs.append(clock() - t0)
    return statistics.median(costs)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="every family and engine once (a smoke test, not "
                                                                 "the measurement)")
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run")
    parser.add_argument("--repeats", type=int, default=None, help="interleaved repeats (default 11; 1 with --quick)")
    parser.add_argument("--controller", action="append", default=None, metavar="SPEC",
                        help=f"a plug-in to measure beside the families (repeatable; default {', '.join(PLUGINS)})")
    results_page.add_option(parser)
    args = parser.parse_args(argv)
    controllers = (*FAMILIES, *(PLUGINS if args.controller is None else args.controller))
    if args.repeats is None:
        args.repeats = 1 if args.quick else 11
    if args.repeats < 1 or not args.duration > 0:
        parser.error(f"--repeats must be at least 1 and --duration positive, got {args.repeats} and {args.duration}")
    with results_page.recorded(__file__, __doc__, argv, args.write_docs, quick=args.quick):
        return measure(args, controllers)


def measure(args, controllers: tuple[str, ...]) -> dict:
    """Time every controller's closed loop on both engines against the bare loop, and the
    set-up of ``run_scenario``, and print the ratios (``main``'s measurement)."""
    plant = CartPolePlant(TABLE_I, configuration="upright")
    steps = round(args.duration / plant.timestep)
    t0 = time.perf_counter()
    for family in controllers:  # compile or load the callback, warm every path
        closed(plant, family, 0.01, "native")
        run_scenario(Scenario(controller=family, task="balance", configuration="upright", duration=0.001,
                              gains=default_gain_set(family)))
    warm = time.perf_counter() - t0
    times: dict[tuple[str, str], list[float]] = {}
    ratios: dict[tuple[str, str], list[float]] = {}
    setups: dict[str, list[float]] = {f: [] for f in controllers}
    bares = []
    for _ in range(args.repeats):
        for family in controllers:
            for engine in ("native", "python"):
                before = bare(plant, steps)
                c = closed(plant, family, args.duration, engine)
                after = bare(plant, steps)
                bares += [before, after]
                times.setdefault((family, engine), []).append(c)
                ratios.setdefault((family, engine), []).append(2.0 * c / (before + after))
            setups[family].append(one_tick_scenario(family))
    b = statistics.median(bares)
    print(f"RK4, {steps} steps per run ({args.duration:g} s balance under noise, tuned gains), "
          f"{args.repeats} interleaved repeats, CPU time, medians; warm-up {warm:.2f} s")
    print(f"bare mj_step(nstep={steps}): {b * 1e6:.2f} us/step")
    result = {"bare_us": b * 1e6, "ratios": {}, "python_ratios": {}, "setup_ms": {}}
    for family in controllers:
        n, p = statistics.median(times[(family, "native")]), statistics.median(times[(family, "python")])
        rn, rp = statistics.median(ratios[(family, "native")]), statistics.median(ratios[(family, "python")])
        result["ratios"][family] = rn
        result["python_ratios"][family] = rp
        q1, _, q3 = statistics.quantiles(ratios[(family, "native")], n=4) if args.repeats > 1 else (rn, rn, rn)
        print(f"ratio {family}: {rn:.3f}   (quartiles {q1:.3f}-{q3:.3f}; native {n * 1e6:.2f} us/step; "
              f"python engine: ratio {rp:.2f}, {p * 1e6:.2f} us/step)")
    worst = max(v for f, v in result["ratios"].items() if f not in BEYOND_PAPER)
    print(f"worst native ratio but the MPC's {worst:.3f} (goal <= {GOAL_RATIO})")
    if "trajectory" in result["ratios"]:
        print(f"ratio trajectory at its gains (the plan's table, a gain per tick): "
              f"{result['ratios']['trajectory']:.3f} (goal <= {GOAL_TRAJECTORY_RATIO})")
    for spec in (f for f in controllers if f == "mpc"):
        g = scenario_run(Scenario(controller=spec, task="balance", condition="disturbance",
                                  configuration="upright")).controller.design
        print(f"ratio {spec} at its tuned horizon {g.horizon} steps and period {g.period_ticks} ms: "
              f"{result['ratios'][spec]:.3f} (goal <= {GOAL_MPC_RATIO})")
    # The swing-up's energy controller (issue 47: ipmj.swingup) on its own task, from hanging to
    # upright under the paper's noise, natively: its step against the bare loop, as above.
    swing = scenario_run(Scenario(controller="energy", task="swingup", condition="disturbance"))
    energy_ratios = []
    for k in range(args.repeats + 1):  # the first warms the compiled step
        plant.set_params(swing.params)
        before = bare(plant, steps)
        t0 = clock()
        run = simulate(plant, swing.controller, reference=swing.reference, duration=args.duration,
                       disturbance=swing.disturbance, seed=0, initial_state=swing.initial_state,
                       angle_limit=swing.angle_limit, track_limit=swing.track_limit)
        c = (clock() - t0) / (len(run) * round(0.001 / plant.timestep))
        after = bare(plant, steps)
        energy_ratios += [2.0 * c / (before + after)] if k else []
    plant.set_params(TABLE_I)
    assert run.status == "completed", ("energy", run.reason)
    result["ratios"]["energy"] = statistics.median(energy_ratios)
    print(f"ratio energy: {result['ratios']['energy']:.3f}   (the swing-up, hanging to upright under noise, "
          "native; goal <= 1.1)")
    result["setup_steps"] = {}
    for family in controllers:  # beyond its physics: the one step, at the bare loop's median
        setup = statistics.median(setups[family]) - b
        result["setup_ms"][family] = setup * 1e3
        result["setup_steps"][family] = setup / b
    print("run_scenario set-up per run, in bare steps: "
          + ", ".join(f"{f} {result['setup_steps'][f]:.0f}" for f in controllers)
          + f" (goal <= {GOAL_SETUP_STEPS:.0f}); in ms: "
          + ", ".join(f"{f} {v:.3f}" for f, v in result["setup_ms"].items()))
    return result


if __name__ == "__main__":
    main()
