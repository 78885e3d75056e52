"""Throughput and memory of ``ipmj sweep`` (issue 13), all from one run of this script.

1. Runs per second of one grid's batches with 1 and 2 local workers (``ipmj.runs.backends``, the
   pools started and warmed up before the clock starts): parallel efficiency = rate(2) /
   (2 x rate(1)), goal 0.85 or more. Then the same batches as Ray tasks on a local Ray
   instance of the same 2 workers: Ray's rate / the local pool's, goal 0.9 or more.
2. A sweep of 10,000 short runs as a user runs it (``ipmj sweep`` in a subprocess, 2 workers):
   the parent's resident memory (``/proc/PID/status`` VmRSS) sampled every 0.1 s, printed as
   start / peak / end and at 10% and 90% of the rows (flat: the rows go to the file, not to
   memory); killed with SIGKILL (its whole process group) part-way, then resumed to the end,
   and the table checked: every cell once.

The rates are the best of three turns (the machine is shared; the best is the least disturbed).

Usage: python benchmarks/bench_sweep.py [--quick] [--runs N] [--keep DIR] [--write-docs [DIR]]

``--write-docs`` also writes this run's results page (``benchmarks/results_page.py``).
"""

from __future__ import annotations

import argparse
import csv
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # results_page, beside this script
import results_page  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
GOAL_EFFICIENCY = 0.85
GOAL_RAY_RATIO = 0.9


def _grid(duration: float, m_count: int, l_count: int, seeds: int):
    from ipmj.sweep import Grid, parse_axis

    return Grid(("lqr", "hybrid"), "balance", "upright", "disturbance", "tuned", seeds, duration, 20.0,
                (parse_axis(f"M=0.6:2.4:{m_count}"), parse_axis(f"l=0.3:0.45:{l_count}")))


def _batches(grid, size: int) -> list:
    spec, cells = grid.spec(), [(c, grid.seed_of(c)) for c in grid.cells()]
    return [(spec, cells[i:i + size]) for i in range(0, len(cells), size)]


def _rate(pool, batches: list) -> float:
    """Runs per second of ``batches`` on ``pool``."""
    from ipmj.runs.backends import map_batches
    from ipmj.sweep.run import run_batch

    runs = sum(len(b[1]) for b in batches)
    t0 = time.perf_counter()
    got = sum(len(rows) for rows in map_batches(run_batch, batches, pool=pool))
    wall = time.perf_counter() - t0
    assert got == runs
    return runs / wall


def throughput(quick: bool, repeats: int) -> dict[str, float]:
    """Best of ``repeats`` rates per pool, the pools measured in turn (the machine is shared:
    the best is the least disturbed)."""
    from ipmj.runs.backends import map_batches, open_pool
    from ipmj.sweep.run import batch_size, run_batch

    grid = _grid(1.0, 4, 3, 2 if quick else 12)  # 48 or 288 runs of 1 s
    batches = _batches(grid, batch_size(grid, grid.n_runs, 2))
    rates: dict[str, list[float]] = {"local1": [], "local2": [], "ray2": []}
    with open_pool("local", jobs=1) as p1, open_pool("local", jobs=2) as p2, open_pool("ray", jobs=2) as pr:
        pools = {"local1": p1, "local2": p2, "ray2": pr}
        spec, cells = batches[0]
        for p in pools.values():  # imports, native engine, plant: every worker gets a few (the first ones are slow)
            list(map_batches(run_batch, [(spec, cells[:1])] * (8 * p.workers), pool=p))
        for _ in range(repeats):
            for name, p in pools.items():
                rates[name].append(_rate(p, batches))
    out = {name: max(r) for name, r in rates.items()}
    out["efficiency"] = out["local2"] / (2 * out["local1"])
    out["ray_ratio"] = out["ray2"] / out["local2"]
    print(f"grid: {grid.n_runs} runs of {grid.duration:g} s in batches of {len(batches[0][1])}; best of {repeats}")
    print(f"local, 1 worker: {out['local1']:.1f} runs/s; 2 workers: {out['local2']:.1f} runs/s; "
          f"parallel efficiency {out['efficiency']:.2f} (goal {GOAL_EFFICIENCY})")
    print(f"ray, 2 workers: {out['ray2']:.1f} runs/s; ray / local {out['ray_ratio']:.2f} (goal {GOAL_RAY_RATIO})")
    return out


def _rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _rows(table: Path) -> int:
    try:
        with open(table, "rb") as f:
            return max(0, sum(1 for _ in f) - 1)
    except OSError:
        return 0


def _watch(cmd: list[str], table: Path, total: int, kill_at: int | None) -> dict:
    """Run ``cmd``, sampling its RSS and the table's rows every 0.1 s; SIGKILL its process group
    once the table has ``kill_at`` rows."""
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    samples: list[tuple[float, int, int]] = []  # (t, rows, rss kB)
    t0 = time.monotonic()
    killed = False
    while proc.poll() is None:
        rss, rows = _rss_kb(proc.pid), _rows(table)
        if rss is not None:
            samples.append((time.monotonic() - t0, rows, rss))
        if kill_at is not None and rows >= kill_at:
            os.killpg(proc.pid, signal.SIGKILL)
            killed = True
            break
        time.sleep(0.1)
    proc.wait()
    err = proc.stderr.read().decode(errors="replace")
    if not killed and proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {err[-2000:]}")
    return {"samples": samples, "wall_s": time.monotonic() - t0, "rows": _rows(table), "killed": killed}


def _profile(label: str, watch: dict, total: int) -> dict:
    """Print the parent's RSS over the phase: at its first new row, at 10% and 90% of the rows
    it added, the peak while rows were coming, and at its end (the maps: matplotlib)."""
    s = watch["samples"]
    base = s[0][1]
    added = watch["rows"] - base
    running = [x for x in s if base < x[1] < watch["rows"]] or [x for x in s if x[1] > base] or s

    def at(fraction: float) -> float:
        goal = base + fraction * added
        return next((rss for _, rows, rss in running if rows >= goal), running[-1][2]) / 1024

    out = {"first_row_mb": running[0][2] / 1024, "at10_mb": at(0.1), "at90_mb": at(0.9),
           "peak_running_mb": max(x[2] for x in running) / 1024, "end_mb": s[-1][2] / 1024}
    print(f"{label}: {added} rows added ({watch['rows']} of {total}) in {watch['wall_s']:.1f} s; parent RSS "
          f"at its first row {out['first_row_mb']:.1f} MB, at 10% / 90% of its rows {out['at10_mb']:.1f} / "
          f"{out['at90_mb']:.1f} MB, peak while running {out['peak_running_mb']:.1f} MB, "
          f"last sample {out['end_mb']:.1f} MB" + ("" if watch["killed"] else " (drawing the maps)"))
    return out


#: Tries of the killed sweep, each twice the runs of the one before: a sweep that ended before
#: the watcher saw 40% of its rows (a fast machine, or this process held up by the load)
#: is run again, longer, rather than reported as killed.
KILL_TRIES = 4


def memory_and_kill(runs: int, folder: Path) -> dict:
    """The sweep of ``runs`` short runs (more if it ended before it could be killed), killed at
    40% of its rows and resumed."""
    for attempt in range(KILL_TRIES):
        seeds = max(1, runs // 200)  # 2 controllers x 10 x 10 cells x seeds
        grid = _grid(0.2, 10, 10, seeds)
        out = folder / f"sweep{attempt}"
        table = out / "results.csv"
        cmd = [sys.executable, "-m", "ipmj.cli", "sweep", "--controller", "lqr", "hybrid", "--task", "balance",
               "--configuration", "upright", "--condition", "disturbance", "--axis", "M=0.6:2.4:10",
               "--axis", "l=0.3:0.45:10", "--seeds", str(seeds), "--duration", "0.2", "--jobs", "2",
               "--no-progress", "--out", str(out)]
        killed = _watch(cmd, table, grid.n_runs, kill_at=int(0.4 * grid.n_runs))
        if killed["killed"]:
            break
        print(f"the sweep of {grid.n_runs} runs ended before 40% of its rows were seen; again with twice the runs")
        runs *= 2
    else:
        raise RuntimeError(f"no sweep could be killed part-way in {KILL_TRIES} tries (the last of {grid.n_runs} runs)")
    first = _profile("killed sweep", killed, grid.n_runs)
    resumed = _watch(cmd, table, grid.n_runs, kill_at=None)
    second = _profile("resumed sweep", resumed, grid.n_runs)
    with open(table, newline="") as f:
        cells = [(r["controller"], r["M"], r["l"], r["seed_index"]) for r in csv.DictReader(f)]
    complete = len(cells) == len(set(cells)) == grid.n_runs
    print(f"SIGKILL at {killed['rows']} of {grid.n_runs} rows (the process group); resumed: {len(cells)} rows, "
          f"{len(set(cells))} distinct cells: {'complete' if complete else 'INCOMPLETE'}")
    return {"runs": grid.n_runs, "killed_at": killed["rows"], "complete": complete, "killed": first,
            "resumed": second}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small grids: a smoke test, not the measurement")
    ap.add_argument("--runs", type=int, default=None, help="runs of the memory sweep (default 10000; 1000 quick)")
    ap.add_argument("--keep", default=None, help="keep the memory sweep's folder here")
    results_page.add_option(ap)
    args = ap.parse_args(argv)
    with results_page.recorded(__file__, __doc__, argv, args.write_docs, quick=args.quick):
        return measure(args)


def measure(args) -> dict:
    """The throughput and the killed and resumed sweep, printed (``main``'s measurement)."""
    result = {"throughput": throughput(args.quick, 1 if args.quick else 3)}
    runs = args.runs or (1000 if args.quick else 10_000)
    if args.keep:
        Path(args.keep).mkdir(parents=True, exist_ok=True)
        result["memory"] = memory_and_kill(runs, Path(args.keep))
    else:
        with tempfile.TemporaryDirectory() as tmp:
            result["memory"] = memory_and_kill(runs, Path(tmp))
    return result


if __name__ == "__main__":
    main()
