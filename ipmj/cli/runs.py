"""``ipmj run`` (one closed-loop run: indices as JSON and an MCAP log) and ``ipmj tune``."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from ipmj.cli.options import CliError, nonnegative_int, output_folder, positive_float, write_json

__all__ = ["register", "cmd_run", "cmd_tune"]


def cmd_run(args: argparse.Namespace) -> int:
    """Run one scenario; write ``<out>/<stem>.json`` (indices) and ``<out>/<stem>.mcap`` (log).

    Exit status 0 if the run completed or fell (a result either way), 1 otherwise.
    """
    from ipmj import log
    from ipmj.evaluation import evaluate, measures_for
    from ipmj.references import task
    from ipmj.scenario import Scenario, run_scenario

    try:
        scenario = Scenario(controller=args.controller, task=args.task, condition=args.condition,
                            configuration=args.configuration, gains=args.gains, seed=args.seed,
                            duration=args.duration)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    out = output_folder(args.out)
    json_path, log_path = out / f"{scenario.stem}.json", out / f"{scenario.stem}.mcap"
    try:
        log.check_writable(log_path)
    except ValueError as exc:
        raise CliError(f"cannot write to {out}: {exc}") from None
    try:
        run = run_scenario(scenario, engine=args.engine)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    log.write(run, log_path)
    result = {"scenario": scenario.as_dict(), "status": run.status, "reason": run.reason,
              "end_time": run.end_time, "log": str(log_path), "measures": {}}
    for measure in measures_for(scenario.task):
        result["measures"][measure] = evaluate(run, task(scenario.task), measure)["indices"]
    write_json(json_path, result)
    print(f"{scenario.controller} ({scenario.gains} gains), task {scenario.task}, {scenario.condition}, "
          f"{scenario.configuration}: {run.status}" + (f" at t = {run.end_time:.3f} s: {run.reason}" if run.reason else ""))
    for measure, idx in result["measures"].items():
        if idx is None:
            continue
        ts = idx["settling_time"]
        print(f"  {measure}: settling time {'not settled' if ts is None else f'{ts:.3f} s'}, "
              f"overshoot {idx['overshoot_pct']:.3f} %"
              + (f", steady-state error {idx['steady_state_error']:.4g}" if "steady_state_error" in idx else ""))
    print(f"  indices: {json_path}\n  log: {log_path}")
    return 0 if run.status in ("completed", "fell") else 1


def cmd_tune(args: argparse.Namespace) -> int:
    """Regenerate the tuned gain sets into ``--out`` (default: the data file shipped with ipmj)."""
    import ipmj
    from ipmj import tuning
    from ipmj.gainsets import TUNED_GAINS_FILE

    out = Path(args.out) if args.out else Path(ipmj.__file__).with_name(TUNED_GAINS_FILE)
    budget = tuning.DEFAULT_BUDGET if args.budget is None else args.budget
    if budget < 2:
        raise CliError(f"--budget must be at least 2 runs, got {budget}")
    # Refuse an unwritable destination now, not after many minutes of tuning.
    if out.is_dir() or not out.parent.is_dir() or not os.access(out.parent, os.W_OK) or (
            out.exists() and not os.access(out, os.W_OK)):
        raise CliError(f"cannot write {out}: not a writable file in an existing, writable folder")
    data = tuning.tune_all(families=args.controllers, configurations=args.configurations, tasks=args.tasks,
                           budget=budget, jobs=max(1, args.jobs),
                           progress=lambda msg: print(msg, file=sys.stderr, flush=True))
    if args.merge and out.exists() and out.stat().st_size:
        old = json.loads(out.read_text())
        for f, per_conf in data["gains"].items():
            for c, per_task in per_conf.items():
                old.setdefault("gains", {}).setdefault(f, {}).setdefault(c, {}).update(per_task)
                old.setdefault("search", {}).setdefault(f, {}).setdefault(c, {}).update(data["search"][f][c])
        data = {**old, **{k: v for k, v in data.items() if k not in ("gains", "search")}}
    tuning.write(data, out)
    print(f"tuned gains written to {out}")
    return 0


def register(sub: Any) -> None:
    """Add ``ipmj run`` and ``ipmj tune`` to ``sub`` (what ``add_subparsers`` returned)."""
    from ipmj.conditions import CONDITIONS
    from ipmj.gainsets import FAMILIES, GAIN_SETS
    from ipmj.references import TASKS
    from ipmj.scenario import ENGINES

    p = sub.add_parser("run", help="one closed-loop run: indices as JSON and an MCAP log")
    p.add_argument("--controller", choices=FAMILIES, default="hybrid")
    p.add_argument("--task", choices=tuple(TASKS), default="position")
    p.add_argument("--condition", choices=tuple(CONDITIONS), default="nominal")
    p.add_argument("--configuration", choices=("upright", "hanging"), default="hanging")
    p.add_argument("--gains", choices=GAIN_SETS, default="tuned")
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--duration", type=positive_float, default=None, help="s (default: the task's)")
    p.add_argument("--engine", choices=ENGINES, default="native",
                   help="simulation loop (default native)")
    p.add_argument("--out", default="out/runs", help="folder for the JSON and the MCAP log")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("tune", help="regenerate the tuned gain sets (same cost and budget for all)")
    p.add_argument("--controllers", nargs="+", choices=FAMILIES, default=list(FAMILIES))
    p.add_argument("--configurations", nargs="+", choices=("upright", "hanging"), default=["upright", "hanging"])
    p.add_argument("--tasks", nargs="+", choices=tuple(TASKS), default=list(TASKS))
    p.add_argument("--budget", type=nonnegative_int, default=None, help="closed-loop runs per search")
    p.add_argument("--jobs", type=nonnegative_int, default=2)
    p.add_argument("--out", default=None, help="data file (default: ipmj/tuned_gains.json)")
    p.add_argument("--merge", action="store_true", help="update only the tuned combinations in --out")
    p.set_defaults(func=cmd_tune)
