"""Environment steps per second: ipmj's single and vector environments against Gymnasium's.

One process, interleaved repeats, CPU time (``time.process_time``): the single environment
``ipmj/CartPoleBalance-v0`` (10 ms control: ten 1 ms RK4 steps per environment step), its
vector environment of N copies in one MuJoCo model (``gymnasium.make_vec``, N = 64 by default)
and Gymnasium's ``InvertedPendulum-v5`` in a ``SyncVectorEnv`` of the same N (its own physics:
``frame_skip`` 2 of a 20 ms step, printed). Every environment steps with seeded random actions
in its action space and autoresets as Gymnasium's vector API does. Printed: steps per second
of each (an environment step of one copy is one step), and ``ratio vector/gymnasium`` (goal at
least 1, while ipmj simulates 1 ms physics). Needs the ``envs`` extra (Gymnasium; its MuJoCo
environments run on the mujoco ipmj installs).

    python benchmarks/bench_envs.py [--quick] [--envs 64] [--steps 400] [--repeats 5] [--write-docs [DIR]]

``--quick`` (what the tests run): every environment to the end of a few steps, once.
``--write-docs`` also writes this run's results page (``benchmarks/results_page.py``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import ipmj  # noqa: E402,F401  (MUJOCO_GL before mujoco)
import gymnasium  # noqa: E402
import numpy as np  # noqa: E402

import ipmj.envs  # noqa: E402,F401  (registers the ids)

sys.path.insert(0, str(Path(__file__).resolve().parent))  # results_page, beside this script
import results_page  # noqa: E402

GOAL_RATIO = 1.0
ENV_ID = "ipmj/CartPoleBalance-v0"
GYMNASIUM_ID = "InvertedPendulum-v5"

clock = time.process_time


def steps_per_second(env, steps: int, copies: int, rng: np.random.Generator) -> float:
    """Environment steps (of one copy) per CPU second over ``steps`` calls of ``env.step``."""
    env.reset(seed=0)
    actions = [env.action_space.sample() for _ in range(min(steps, 64))]
    t0 = clock()
    for k in range(steps):
        result = env.step(actions[k % len(actions)])
        if copies == 1 and (result[2] or result[3]):
            env.reset()
    elapsed = clock() - t0
    return steps * copies / elapsed


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="every environment for a few steps, once")
    parser.add_argument("--envs", type=int, default=64, help="copies of the vector environments (default 64)")
    parser.add_argument("--steps", type=int, default=None, help="steps per measurement (default 400; 5 quick)")
    parser.add_argument("--repeats", type=int, default=None, help="interleaved repeats (default 5; 1 quick)")
    results_page.add_option(parser)
    args = parser.parse_args(argv)
    steps = args.steps or (5 if args.quick else 400)
    repeats = args.repeats or (1 if args.quick else 5)
    if args.envs < 1 or steps < 1 or repeats < 1:
        parser.error(f"--envs, --steps and --repeats must be at least 1, got {args.envs}, {steps}, {repeats}")
    with results_page.recorded(__file__, __doc__, argv, args.write_docs, quick=args.quick):
        return measure(args, steps, repeats)


def measure(args, steps: int, repeats: int) -> dict:
    """Steps per second of the three environments of ``args.envs`` copies, and the ratio,
    printed (``main``'s measurement)."""
    rng = np.random.default_rng(0)
    single = gymnasium.make(ENV_ID)
    vector = gymnasium.make_vec(ENV_ID, num_envs=args.envs)
    theirs = gymnasium.make_vec(GYMNASIUM_ID, num_envs=args.envs, vectorization_mode="sync")
    for env in (single, vector, theirs):
        env.action_space.seed(0)
    rates: dict[str, list[float]] = {"single": [], "vector": [], "gymnasium": []}
    for _ in range(repeats):
        rates["single"].append(steps_per_second(single, steps * 4, 1, rng))
        rates["vector"].append(steps_per_second(vector, steps, args.envs, rng))
        rates["gymnasium"].append(steps_per_second(theirs, steps, args.envs, rng))
    result = {name: statistics.median(v) for name, v in rates.items()}
    their_dt = theirs.unwrapped.envs[0].unwrapped.dt
    print(f"{repeats} interleaved repeats, CPU time, medians; {args.envs} copies in the vector environments")
    print(f"single {ENV_ID} (10 ms control, 1 ms RK4 physics): {result['single']:.0f} steps/s")
    print(f"vector {ENV_ID}, {args.envs} copies in one model: {result['vector']:.0f} steps/s")
    print(f"{GYMNASIUM_ID} in a SyncVectorEnv of {args.envs} ({their_dt * 1e3:g} ms a step): "
          f"{result['gymnasium']:.0f} steps/s")
    result["ratio"] = result["vector"] / result["gymnasium"]
    print(f"ratio vector/gymnasium: {result['ratio']:.2f} (goal >= {GOAL_RATIO:g})")
    for env in (single, vector, theirs):
        env.close()
    return result


if __name__ == "__main__":
    main()
