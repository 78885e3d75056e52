"""Wall time of ``ipmj reproduce --quick`` and of the full ``ipmj reproduce``, against their goals.

Each runs as a subprocess (as a user would run it) into a temporary folder that is removed
afterwards. Goals on the 2-core reference machine: quick 30 s, full 180 s.

Usage: python benchmarks/bench_reproduce.py [--quick-only] [--jobs N] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GOALS_S = {"quick": 30.0, "full": 180.0}


def _run(name: str, out: Path, jobs: int | None) -> dict:
    cmd = [sys.executable, "-m", "ipmj.cli", "reproduce", "--out", str(out), "--no-progress"]
    if name == "quick":
        cmd.append("--quick")
    if jobs:
        cmd += ["--jobs", str(jobs)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{name}: exit {proc.returncode}: {proc.stderr.strip().splitlines()[-1:]}")
    meta = json.loads((out / "results.json").read_text())["meta"]
    return {"wall_s": wall, "runs": meta["runs"], "seeds": meta["seeds"], "phases_s": meta.get("phases_s", {})}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick-only", action="store_true", help="only time the quick reproduction")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: the CPU count)")
    p.add_argument("--keep", default=None, help="keep the outputs under this folder instead of a temp one")
    args = p.parse_args()
    names = ["quick"] if args.quick_only else ["quick", "full"]
    print(f"cpus {os.cpu_count()}, load average {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for name in names:
        if args.keep:
            out = Path(args.keep) / name
            shutil.rmtree(out, ignore_errors=True)
            r = _run(name, out, args.jobs)
        else:
            with tempfile.TemporaryDirectory(prefix=f"ipmj_bench_{name}_") as tmp:
                r = _run(name, Path(tmp), args.jobs)
        goal = GOALS_S[name]
        phases = ", ".join(f"{k} {v:.1f} s" for k, v in r["phases_s"].items())
        print(f"{name:5s}: {r['wall_s']:6.1f} s wall ({r['runs']} runs, K = {r['seeds']}; {phases}); "
              f"goal {goal:.0f} s, ratio {r['wall_s'] / goal:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
