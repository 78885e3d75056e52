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

Then the resets (issue 45): the cost of one copy's reset, ``reset()`` of the vector environment
over its copies, at each of ``--sizes`` copies (``ratio reset per copy``: the largest size's
over the smallest's, goal at most 2: a reset costs a copy, not the model), and the vector
environment's throughput with short (3-step) and long (20 s) episodes, whose autoresets are
most of the short ones' cost. At equal physics (one 1 ms physics step per environment step,
``control_period=0.001``) the vector environment's steps per second are printed beside
EnvPool's dm_control ``CartpoleBalance-v1`` (one 10 ms RK4 step per step) where EnvPool is
installed (``import envpool``; not a dependency), with ``--threads`` threads.

    python benchmarks/bench_envs.py [--quick] [--envs 64] [--steps 400] [--repeats 5] [--sizes 64,256,1024]
                                    [--threads 2] [--write-docs [DIR]]

``--quick`` (what the tests run): every environment to the end of a few steps, once; the
resets at 64 and 256 copies.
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
GOAL_RESET_RATIO = 2.0
ENVPOOL_ID = "CartpoleBalance-v1"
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
    parser.add_argument("--sizes", default=None,
                        help="copies at which a reset is timed, comma-separated (default 64,256,1024; 64,256 quick)")
    parser.add_argument("--threads", type=int, default=2, help="EnvPool's threads, where installed (default 2)")
    results_page.add_option(parser)
    args = parser.parse_args(argv)
    steps = args.steps or (5 if args.quick else 400)
    repeats = args.repeats or (1 if args.quick else 5)
    if args.envs < 1 or steps < 1 or repeats < 1 or args.threads < 1:
        parser.error(f"--envs, --steps, --repeats and --threads must be at least 1, got {args.envs}, {steps}, "
                     f"{repeats}, {args.threads}")
    try:
        sizes = sorted({int(v) for v in (args.sizes or ("64,256" if args.quick else "64,256,1024")).split(",")})
    except ValueError:
        sizes = []
    if len(sizes) < 2 or sizes[0] < 1:
        parser.error(f"--sizes must be two or more positive numbers of copies, comma-separated, got {args.sizes!r}")
    with results_page.recorded(__file__, __doc__, argv, args.write_docs, quick=args.quick):
        result = measure(args, steps, repeats)
        result.update(measure_resets(args, sizes, steps, repeats))
        return result


def reset_cost(copies: int, repeats: int) -> float:
    """CPU seconds of one copy's reset: ``reset()`` of a vector environment of ``copies`` over
    the copies (its first ``reset(seed=0)``, which writes every copy's parameters, not timed)."""
    vector = gymnasium.make_vec(ENV_ID, num_envs=copies)
    vector.reset(seed=0)
    times = []
    for _ in range(repeats):
        t0 = clock()
        vector.reset()
        times.append((clock() - t0) / copies)
    vector.close()
    return statistics.median(times)


def envpool_rate(copies: int, steps: int, threads: int) -> float | str:
    """Steps per second of EnvPool's dm_control cart-pole, ``copies`` of it on ``threads``
    threads, or why there is none (EnvPool not installed, or its error)."""
    try:
        import envpool
    except ImportError:
        return "not installed (pip install envpool to compare)"
    try:
        env = envpool.make(ENVPOOL_ID, env_type="gymnasium", num_envs=copies, num_threads=threads, seed=0)
        env.reset()
        actions = np.random.default_rng(0).uniform(-1.0, 1.0, size=(copies, 1))
        t0 = time.perf_counter()  # its threads work outside this process's main thread: wall time
        for _ in range(steps):
            env.step(actions)
        rate = steps * copies / (time.perf_counter() - t0)
        env.close()
        return rate
    except Exception as exc:  # noqa: BLE001 - a comparison, not the measurement: say why, go on
        return f"failed: {type(exc).__name__}: {exc}"


def measure_resets(args, sizes: list[int], steps: int, repeats: int) -> dict:
    """A copy's reset cost at each of ``sizes`` copies and the ratio, the throughput with short
    and long episodes, and the equal-physics comparison with EnvPool, printed."""
    rng = np.random.default_rng(0)
    per_copy = {n: reset_cost(n, max(repeats, 3)) for n in sizes}
    for n, cost in per_copy.items():
        print(f"reset cost per copy, {n} copies: {cost * 1e6:.1f} us")
    ratio = per_copy[sizes[-1]] / per_copy[sizes[0]]
    print(f"ratio reset per copy {sizes[-1]}/{sizes[0]} copies: {ratio:.2f} (goal <= {GOAL_RESET_RATIO:g})")
    rates: dict[str, list[float]] = {"short": [], "long": [], "equal_physics": []}
    envs = {"short": gymnasium.make_vec(ENV_ID, num_envs=args.envs, horizon=0.03),
            "long": gymnasium.make_vec(ENV_ID, num_envs=args.envs),
            "equal_physics": gymnasium.make_vec(ENV_ID, num_envs=args.envs, control_period=0.001)}
    for env in envs.values():
        env.action_space.seed(0)
    for _ in range(repeats):
        for name, env in envs.items():
            rates[name].append(steps_per_second(env, steps * (4 if name == "short" else 1), args.envs, rng))
    result = {name: statistics.median(v) for name, v in rates.items()}
    print(f"vector {ENV_ID}, {args.envs} copies, 3-step episodes (30 ms): {result['short']:.0f} steps/s")
    print(f"vector {ENV_ID}, {args.envs} copies, 20 s episodes: {result['long']:.0f} steps/s")
    print(f"ratio short/long episodes: {result['short'] / result['long']:.2f}")
    print(f"equal physics (one physics step per environment step), {args.envs} copies:")
    print(f"  vector {ENV_ID}, control_period 1 ms (1 ms RK4): {result['equal_physics']:.0f} steps/s")
    theirs = envpool_rate(args.envs, steps * 4, args.threads)
    if isinstance(theirs, str):
        print(f"  EnvPool {ENVPOOL_ID}: {theirs}")
    else:
        print(f"  EnvPool {ENVPOOL_ID}, {args.threads} threads (10 ms RK4, wall time): {theirs:.0f} steps/s")
        print(f"  ratio ipmj/envpool: {result['equal_physics'] / theirs:.2f} (goal >= 1)")
    for env in envs.values():
        env.close()
    return {"reset_per_copy": per_copy, "reset_ratio": ratio, **result,
            "envpool": theirs if not isinstance(theirs, str) else None}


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
