"""Wall time and efficiency of the full ``ipmj reproduce --no-logs`` (and of ``--quick``).

Each runs as a subprocess (as a user would run it) into a temporary folder that is removed
afterwards. Efficiency = simulated control ticks per second of the whole job, divided by
(workers x bare ``mj_step`` steps per second), the bare rate measured in this process just
before and just after the job (``mj_step(model, data, nstep=N)``, medians): 1.0 would be
every worker doing nothing but bare physics for the whole wall time, pool start-up, figures,
evaluation and the report included. Goals on the 2-core reference machine: an efficiency of
0.6 or more (the full job's goal is its efficiency: its first goal of 20 s wall was set for a
job of a quarter of today's runs), quick in 30 s.

Usage: python benchmarks/bench_reproduce.py [--quick | --full-only] [--jobs N] [--tables T]
                                            [--keep DIR] [--write-docs [DIR]]

``--quick`` times the quick reproduction alone: the same command, every table, family and
worker path, fewer seeds and shorter runs. ``--tables`` (as ``ipmj reproduce --tables``) times
a part of the job, against no goal: the tests run ``--quick --tables VI,XII``, every path of
the job (a table of each kind, the independent tunes, the figures, the report) in less time.
``--write-docs`` also writes this run's results page (``benchmarks/results_page.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # results_page, beside this script
import results_page  # noqa: E402

GOALS_S = {"quick": 30.0}
GOAL_EFFICIENCY = 0.6
CONTROL_PERIOD = 0.001  # s, every run of the reproduction


def bare_steps_per_second(repeats: int = 5, steps: int = 20_000) -> float:
    import ipmj  # noqa: F401  (MUJOCO_GL before mujoco)
    import mujoco

    from ipmj.plant.mjcf import CartPolePlant

    plant = CartPolePlant()
    rates = []
    for _ in range(repeats):
        plant.reset()
        t0 = time.perf_counter()
        mujoco.mj_step(plant.model, plant.data, nstep=steps)
        rates.append(steps / (time.perf_counter() - t0))
    return statistics.median(rates)


def ticks(run: dict) -> int:
    """Control ticks a run of results.json simulated (a run that stopped did its last tick)."""
    if run["status"] == "error" and run.get("end_time", 0.0) == 0.0:
        return 0
    return round(run["end_time"] / CONTROL_PERIOD) + (run["status"] != "completed")


def _run(name: str, out: Path, jobs: int, tables: str | None = None) -> dict:
    cmd = [sys.executable, "-m", "ipmj.cli", "reproduce", "--out", str(out), "--no-progress", "--no-logs",
           "--jobs", str(jobs), *(["--tables", tables] if tables else [])]
    if name == "quick":
        cmd.append("--quick")
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{name}: exit {proc.returncode}: {proc.stderr.strip().splitlines()[-1:]}")
    doc = json.loads((out / "results.json").read_text())
    meta, runs = doc["meta"], doc["runs"]
    return {"wall_s": wall, "runs": meta["runs"], "seeds": meta["seeds"], "phases_s": meta.get("phases_s", {}),
            "ticks": sum(ticks(r) for r in runs), "run_s": sum(r.get("wall_s", 0.0) for r in runs),
            "job_s": meta["wall_s"]}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    which = p.add_mutually_exclusive_group()
    which.add_argument("--quick", "--quick-only", dest="quick_only", action="store_true",
                       help="only time the quick reproduction (a smoke test of the whole job)")
    which.add_argument("--full-only", action="store_true", help="only time the full reproduction")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: the CPU count)")
    p.add_argument("--tables", default=None, help="only these tables, e.g. IV,VI (as ipmj reproduce "
                                                  "--tables): a part of the job, no goal")
    p.add_argument("--keep", default=None, help="keep the outputs under this folder instead of a temp one")
    results_page.add_option(p)
    args = p.parse_args(argv)
    with results_page.recorded(__file__, __doc__, argv, args.write_docs, quick=args.quick_only):
        return measure(args)


def measure(args) -> dict:
    """Time the reproductions ``args`` names and print their efficiency (``main``'s measurement)."""
    jobs = args.jobs or os.cpu_count() or 1
    names = ["quick"] if args.quick_only else (["full"] if args.full_only else ["quick", "full"])
    print(f"cpus {os.cpu_count()}, workers {jobs}, load average {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    results = {}
    for name in names:
        before = bare_steps_per_second()
        if args.keep:
            out = Path(args.keep) / name
            shutil.rmtree(out, ignore_errors=True)
            r = _run(name, out, jobs, args.tables)
        else:
            with tempfile.TemporaryDirectory(prefix=f"ipmj_bench_{name}_") as tmp:
                r = _run(name, Path(tmp), jobs, args.tables)
        bare = statistics.mean([before, bare_steps_per_second()])
        efficiency = r["ticks"] / r["wall_s"] / (jobs * bare)
        phases = ", ".join(f"{k} {v:.1f} s" for k, v in r["phases_s"].items())
        if args.tables:
            goal = f"; tables {args.tables} only, no goal"
        else:
            goal = f"; goal {GOALS_S[name]:.0f} s" if name in GOALS_S else ""
        print(f"{name:5s}: {r['wall_s']:6.1f} s wall ({r['runs']} runs, K = {r['seeds']}; inside the job "
              f"{r['job_s']:.1f} s: {phases}){goal}")
        print(f"       {r['ticks']:,} ticks, {r['ticks'] / r['wall_s']:,.0f} ticks/s; bare mj_step "
              f"{bare:,.0f} steps/s per worker; efficiency {efficiency:.2f} (goal >= {GOAL_EFFICIENCY}); "
              f"the runs took {r['run_s']:.1f} s of worker time ({r['ticks'] / r['run_s']:,.0f} ticks/s each)")
        results[name] = {**r, "bare_steps_per_s": bare, "efficiency": efficiency}
    return results


if __name__ == "__main__":
    main()
