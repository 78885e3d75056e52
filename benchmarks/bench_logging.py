"""Cost of logging a run to MCAP, per control tick, against the closed loop itself.

In one process: a 10 s LQR run (hanging, 0.3 m step, RK4 at 1 kHz) simulated without
logging, then the same run followed by writing its log (``ipmj.log.write``, after the run:
nothing is added to the loop). Repetitions are interleaved and medians reported, because the
machine is shared. The budget: logging may add at most 5 us per tick.

It also writes the log without its ``/scene`` channel and prints the size per simulated
second with and without it (goal: at most 1.10 times), and times reading the log back (``ipmj.log.read``, CRCs checked) against a pass of
``mcap``'s own ``StreamReader`` over the same file (CRCs checked, records only: what a reader
built on it would cost at least; why ``ipmj.log.scanner`` is hand-written), and, for
reference, what one JSON message per tick would cost in float formatting alone (the reason
the per-tick channels are protobuf): ``repr`` of the 9 floats of a tick.

    python benchmarks/bench_logging.py [--quick] [--repeats 5] [--duration 10] [--write-docs [DIR]]

``--quick`` (what the tests run): one repeat of a 1 s run, every step timed and checked.
``--write-docs`` also writes this run's results page (``benchmarks/results_page.py``).
"""

from __future__ import annotations

import argparse
import io
import statistics
import sys
import tempfile
import time
from pathlib import Path

from mcap.stream_reader import StreamReader

import ipmj  # noqa: F401  (MUJOCO_GL before mujoco)
from ipmj import log
from ipmj.paper import printed as paper
from ipmj.controllers.lqr import LQRController, lqr_design, reference_gain
from ipmj.plant.equations import linearise
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import CartPolePlant
from ipmj.problem.tasks import Step
from ipmj.loop.simulation import Run, simulate

sys.path.insert(0, str(Path(__file__).resolve().parent))  # results_page, beside this script
import results_page  # noqa: E402

BUDGET_US = 5.0
#: The log's size with its 3D scene against without, at most (issue: within 10%).
SCENE_SIZE_GOAL = 1.10


def _setup():
    lin = linearise(TABLE_I, "hanging")
    d = lqr_design(lin, paper.LQR_Q_DIAG, paper.LQR_R)
    return CartPolePlant(configuration="hanging"), LQRController(d.K, N=reference_gain(lin, d.K, 2))


def _json_formatting(run: Run) -> float:
    """Seconds to format every tick's 9 floats with repr (JSON's float text)."""
    cols = [run.time.tolist()] + [run.state[:, i].tolist() for i in range(4)] + [
        a.tolist() for a in (run.reference, run.force_commanded, run.force_applied, run.disturbance)]
    t0 = time.perf_counter()
    for c in cols:
        list(map(repr, c))
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one repeat of a 1 s run: a smoke test")
    ap.add_argument("--repeats", type=int, default=None, help="interleaved repeats (default 5; 1 with --quick)")
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds per run (default 10; 1 with "
                                                                 "--quick)")
    results_page.add_option(ap)
    args = ap.parse_args(argv)
    with results_page.recorded(__file__, __doc__, argv, args.write_docs, quick=args.quick):
        return measure(args)


def measure(args) -> dict:
    """Time the run with and without its log, write and read it back, and print the costs
    (``main``'s measurement)."""
    args.repeats = args.repeats or (1 if args.quick else 5)
    args.duration = args.duration or (1.0 if args.quick else 10.0)
    plant, controller = _setup()

    def run_once() -> Run:
        return simulate(plant, controller, reference=Step(0.3), duration=args.duration, seed=1)

    run_once()  # warm-up: imports, caches
    loop, loop_and_log, write_only, mjcf, read_back, mcap_pass, no_scene = [], [], [], [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        path, bare = Path(tmp) / "run.mcap", Path(tmp) / "no_scene.mcap"
        log.write(run_once(), path)  # warm-up of the writer
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            run = run_once()
            loop.append(time.perf_counter() - t0)

            t0 = time.perf_counter()
            run = run_once()
            t1 = time.perf_counter()
            run.model_xml  # built on first use (ipmj.loop.simulation): the attachment's share of the cost
            t_xml = time.perf_counter()
            log.write(run, path)
            t2 = time.perf_counter()
            loop_and_log.append(t2 - t0)
            write_only.append(t2 - t1)
            mjcf.append(t_xml - t1)

            t0 = time.perf_counter()
            log.write(run, bare, scene_rate=0)
            no_scene.append(time.perf_counter() - t0)

            t0 = time.perf_counter()
            log.read(path)
            read_back.append(time.perf_counter() - t0)
            data = path.read_bytes()
            t0 = time.perf_counter()
            for _ in StreamReader(io.BytesIO(data), validate_crcs=True).records:
                pass
            mcap_pass.append(time.perf_counter() - t0)
        size, bare_size = path.stat().st_size, bare.stat().st_size
        assert log.read(path).equals(run) and log.read(bare).equals(run)
    n = len(run)
    us = 1e6 / n
    base = statistics.median(loop) * us
    logged = statistics.median(loop_and_log) * us
    write = statistics.median(write_only) * us
    xml = statistics.median(mjcf) * us
    json_fmt = _json_formatting(run) * us
    read_us = statistics.median(read_back) * us
    bare_us = statistics.median(no_scene) * us
    seconds = n * 1e-3 if not len(run.time) > 1 else float(run.time[-1] - run.time[0] + run.time[1] - run.time[0])
    size_ratio = size / bare_size
    mcap_us = statistics.median(mcap_pass) * us
    print(f"run: LQR, hanging, 0.3 m step, {args.duration:g} s = {n} ticks; {args.repeats} repeats, medians")
    print(f"closed loop, no logging      {base:8.2f} us/tick")
    print(f"closed loop + writing its log {logged:8.2f} us/tick")
    print(f"logging overhead             {logged - base:8.2f} us/tick")
    print(f"write timed alone            {write:8.2f} us/tick, of which building the MJCF "
          f"for the attachment {xml:.2f}")
    print(f"ratio (with log / without)   {logged / base:8.3f}")
    print(f"log file                     {size / 1024:8.1f} KiB ({size / n:.1f} B/tick)")
    print(f"write without /scene         {bare_us:8.2f} us/tick (the scene's share: {write - bare_us:.2f})")
    print(f"size per simulated second    {size / seconds / 1024:8.1f} KiB/s with /scene, "
          f"{bare_size / seconds / 1024:.1f} KiB/s without")
    print(f"ratio size (with /scene / without) {size_ratio:.3f} (goal at most {SCENE_SIZE_GOAL:.2f})")
    print(f"read back (ipmj.log.read)     {read_us:8.2f} us/tick")
    print(f"[reference] mcap StreamReader records only {mcap_us:.2f} us/tick "
          f"({mcap_us / read_us:.2f}x ipmj.log.read)")
    print(f"[reference] JSON float text of one tick's 9 floats: {json_fmt:.2f} us/tick")
    ok = write <= BUDGET_US
    print(f"within the {BUDGET_US:g} us/tick budget: {'yes' if ok else 'NO'}")
    return {"ticks": n, "loop_us": base, "write_us": write, "ratio": logged / base, "read_us": read_us,
            "bytes": size, "bytes_without_scene": bare_size, "size_ratio": size_ratio, "within_budget": ok}


if __name__ == "__main__":
    main()
