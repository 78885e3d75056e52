"""How long identification takes (``ipmj identify``), against issue 35's minute for 30 s of data.

A 30 s excitation (``ipmj excite``'s multisine) played on a plant unlike Table I, seen through
sensor noise, quantisation and a 1-tick delay, identified from its measured signals: the wall
time, the estimates' largest relative error, and ``ratio identify/goal``, the time over the
goal's 60 s (at most 1 meets it).

Usage: python benchmarks/bench_identify.py [--quick] [--write-docs [DIR]]

``--quick`` (what the tests run): 8 s of data, every step, not the measurement.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # results_page, beside this script
import results_page  # noqa: E402

#: Issue 35's goal for 30 s of data on 2 cores, s.
GOAL_S = 60.0
#: The plant identified.
TRUTH = {"M": 1.5, "m": 0.25, "l": 0.42, "cart_damping": 0.8, "pivot_damping": 0.004, "cart_coulomb": 0.6}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="8 s of data")
    results_page.add_option(parser)
    args = parser.parse_args(argv)
    with results_page.recorded(__file__, __doc__, argv, args.write_docs, quick=args.quick):
        return measure(8.0 if args.quick else 30.0)


def measure(duration: float) -> dict:
    from ipmj.identification import Recording, identify
    from ipmj.identification.excitation import multisine, simulate
    from ipmj.plant.parameters import TABLE_I
    from ipmj.plant.sensors import SensorModel

    run = simulate(multisine(duration), params=TABLE_I.replace(**TRUTH),
                   sensors=SensorModel((1e-3, 0, 1e-4, 0), (0.0015, 0, 1e-5, 0), 1), seed=0)
    s = run.measured_state
    rec = Recording(run.time, s[:, 2], s[:, 0], run.force_applied, "hanging", "simulated", "")
    t0 = time.perf_counter()
    found = identify(rec)
    wall = time.perf_counter() - t0
    errors = {k: abs(found.values[k] / v - 1) for k, v in TRUTH.items()}
    print(f"{duration:g} s of data ({len(rec.t)} samples): identified in {wall:.1f} s; largest relative error "
          f"{max(errors.values()):.2e} ({max(errors, key=errors.get)})")
    ratio = wall / GOAL_S
    print(f"ratio identify/goal: {ratio:.2f} (the time over {GOAL_S:g} s; the goal, <= 1, is for 30 s of data)")
    return {"wall_s": wall, "errors": errors, "ratio": ratio}


if __name__ == "__main__":
    main()
