"""Cost per step of a bare mj_step loop against a closed-loop LQR run through the callback.

Same model, same integrator (RK4), same number of steps, in one process; medians of several
repeats. Prints both costs in microseconds per step and their ratio (goal: <= 2).

    python benchmarks/bench_closed_loop.py [--steps 20000] [--repeats 7]
"""

from __future__ import annotations

import argparse
import statistics
import time

import ipmj  # noqa: F401  (MUJOCO_GL before mujoco)
import mujoco

from ipmj import paper
from ipmj.controllers.lqr import LQRController, lqr_design, reference_gain
from ipmj.dynamics import linearise
from ipmj.params import TABLE_I
from ipmj.plant import CartPolePlant
from ipmj.references import Step
from ipmj.sim import simulate


def bare_loop(plant: CartPolePlant, steps: int) -> float:
    plant.reset()
    m, d = plant.model, plant.data
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for _ in range(steps):
        step(m, d)
    return (time.perf_counter() - t0) / steps


def closed_loop(plant: CartPolePlant, steps: int) -> float:
    lin = linearise(TABLE_I, plant.configuration)
    design = lqr_design(lin, paper.LQR_Q_DIAG, paper.LQR_R)
    controller = LQRController(design.K, N=reference_gain(lin, design.K, 2))
    t0 = time.perf_counter()
    run = simulate(plant, controller, reference=Step(0.3), duration=steps * plant.timestep)
    elapsed = time.perf_counter() - t0
    assert run.status == "completed", run.reason
    return elapsed / steps


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)
    plant = CartPolePlant(configuration="upright")
    bare, loop = [], []
    for _ in range(args.repeats):  # interleaved, so that machine noise hits both alike
        bare.append(bare_loop(plant, args.steps))
        loop.append(closed_loop(plant, args.steps))
    b, c = statistics.median(bare) * 1e6, statistics.median(loop) * 1e6
    print(f"integrator RK4, {args.steps} steps x {args.repeats} repeats (medians)")
    print(f"bare mj_step loop:            {b:7.2f} us/step")
    print(f"closed-loop LQR via callback: {c:7.2f} us/step")
    print(f"ratio closed/bare:            {c / b:7.2f}  (goal <= 2)")
    return {"bare_us": b, "closed_us": c, "ratio": c / b}


if __name__ == "__main__":
    main()
