"""The ``ipmj`` command.

Sub-commands each live in a small function that parses nothing itself: ``main`` builds the
argparse tree, and a bad option exits with status 2 and a one-line message.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import numpy as np

__all__ = ["main"]


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


def _int_at_least(minimum: int, what: str):
    """An argparse type: an integer >= ``minimum``, refused with a one-line message."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = minimum - 1
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be a {what} integer, got {text!r}")
        return value

    return parse


_nonnegative_int = _int_at_least(0, "non-negative")
_positive_int = _int_at_least(1, "positive")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def _fmt_matrix(a: Sequence[Sequence[float]], indent: str = "    ") -> str:
    return "\n".join(indent + " ".join(f"{v:11.5g}" for v in row) for row in a)


def _fmt_eig(ev: Sequence[Sequence[float]]) -> str:
    return ", ".join(f"{re:.6g}{im:+.6g}j" if abs(im) > 0 else f"{re:.6g}" for re, im in ev)


def cmd_assess(args: argparse.Namespace) -> int:
    from ipmj.assessment import assess, errata
    from ipmj.params import TABLE_I

    configs = ("upright", "hanging") if args.configuration == "both" else (args.configuration,)
    result = {"assessment": {c: assess(TABLE_I, c) for c in configs}, "errata": errata(TABLE_I)}
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        print()
        return 0
    p = TABLE_I
    print("Table I (SI units)")
    print(f"  g = {p.g} m/s^2, m = {p.m} kg, M = {p.M} kg, l = {p.l} m, bob inertia = {p.bob_inertia:g} kg m^2")
    for c, a in result["assessment"].items():
        print(f"\nLinearisation at the {c} equilibrium, state [theta, theta_dot, x, x_dot]")
        for name in "ABCD":
            print(f"  {name} =")
            print(_fmt_matrix(a[name]))
        print(f"  controllability rank {a['controllability_rank']}, observability rank {a['observability_rank']}")
        print(f"  eigenvalues (1/s): {_fmt_eig(a['eigenvalues'])}")
        print(f"  verdict: {a['verdict']}")
    e = result["errata"]
    print("\nErrata of the paper's equations (computed)")
    lag = e["lagrangian_equilibrium"]
    print(f"  1. {lag['finding']}\n     A[1,0] of (1) = {lag['A10']:.6g} (hanging model: "
          f"{lag['A10_expected_hanging']:.6g}); eigenvalues {_fmt_eig(lag['eigenvalues'])}")
    pa = e["printed_A"]
    print(f"  2. {pa['finding']}\n     printed {pa['A10_printed']:.6g}, derived {pa['A10_derived']:.6g}, "
          f"ratio {pa['ratio_derived_over_printed']:.6g}")
    e6 = e["equation_6"]
    print(f"  3. {e6['finding']}\n     max |(6) - (1)| = {e6['max_abs_eq6_minus_eq1']:.4g}, after removing "
          f"the extra terms {e6['max_abs_difference_minus_extra_terms']:.2g}; "
          + "; ".join(e6["extra_terms"]))
    k = e["reported_K"]
    print(f"  4. {k['finding']}")
    print(f"     reported   K = {np.round(k['K_reported'], 4).tolist()}")
    print(f"     LQR printed K = {np.round(k['K_lqr_printed_A_B'], 4).tolist()}")
    print(f"     LQR hanging K = {np.round(k['K_lqr_hanging'], 4).tolist()}")
    print(f"     LQR upright K = {np.round(k['K_lqr_upright'], 4).tolist()}")
    for name, ev in k["closed_loop_eigenvalues"].items():
        print(f"     A - B K_reported, {name}: {k['closed_loop_verdicts'][name]} ({_fmt_eig(ev)})")
    ap = e["angle_pid_gain"]
    print(f"  5. {ap['finding']}\n     Kp = {ap['kp_angle']} < (M+m) g = {ap['required_minimum_(M+m)g']:.4g}")
    px = e["position_pid_alone"]
    print(f"  6. {px['finding']}")
    for c, v in px["closed_loop"].items():
        print(f"     {c}: Table II gains {v['verdict']}; stable in sweep: {v['stable_in_random_sweep']}/2000")
    return 0


def _measures_for(task_name: str) -> tuple[str, ...]:
    from ipmj.references import task

    t = task(task_name)
    if task_name == "balance":
        return ("cart position", "pendulum angle")
    return ("cart velocity",) if t.output == "velocity" else ("cart position",)


def _write_json(path, data) -> None:
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2) + "\n")


def cmd_run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ipmj.evaluation import evaluate
    from ipmj.references import task
    from ipmj.scenario import Scenario, run_scenario

    try:
        scenario = Scenario(controller=args.controller, task=args.task, condition=args.condition,
                            configuration=args.configuration, gains=args.gains, seed=args.seed,
                            duration=args.duration)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    out = Path(args.out)
    stem = f"{scenario.controller}_{scenario.task}_{scenario.condition}_{scenario.configuration}_{scenario.gains}_s{scenario.seed}"
    json_path, log_path = out / f"{stem}.json", out / f"{stem}.mcap"
    try:
        out.mkdir(parents=True, exist_ok=True)
        from ipmj import log

        log.check_writable(log_path)
    except (OSError, ValueError) as exc:
        raise CliError(f"cannot write to {out}: {exc}") from None
    try:
        run = run_scenario(scenario)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    log.write(run, log_path)
    result = {"scenario": scenario.as_dict(), "status": run.status, "reason": run.reason,
              "end_time": run.end_time, "log": str(log_path), "measures": {}}
    for measure in _measures_for(scenario.task):
        result["measures"][measure] = evaluate(run, task(scenario.task), measure)["indices"]
    _write_json(json_path, result)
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
    from pathlib import Path

    from ipmj import tuning

    out = Path(args.out) if args.out else Path(__file__).with_name("tuned_gains.json")
    budget = tuning.DEFAULT_BUDGET if args.budget is None else args.budget
    if budget < 2:
        raise CliError(f"--budget must be at least 2 runs, got {budget}")
    # Refuse an unwritable destination now, not after many minutes of tuning.
    import os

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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ipmj", description="MuJoCo cart-pole testbed")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("assess", help="Section III assessment and the paper's errata")
    p.add_argument("--configuration", choices=("upright", "hanging", "both"), default="both")
    p.add_argument("--json", action="store_true", help="print the same as JSON")
    p.set_defaults(func=cmd_assess)

    from ipmj.conditions import CONDITIONS
    from ipmj.gainsets import FAMILIES, GAIN_SETS
    from ipmj.references import TASKS

    p = sub.add_parser("run", help="one closed-loop run: indices as JSON and an MCAP log")
    p.add_argument("--controller", choices=FAMILIES, default="hybrid")
    p.add_argument("--task", choices=tuple(TASKS), default="position")
    p.add_argument("--condition", choices=tuple(CONDITIONS), default="nominal")
    p.add_argument("--configuration", choices=("upright", "hanging"), default="hanging")
    p.add_argument("--gains", choices=GAIN_SETS, default="tuned")
    p.add_argument("--seed", type=_nonnegative_int, default=0)
    p.add_argument("--duration", type=_positive_float, default=None, help="s (default: the task's)")
    p.add_argument("--out", default="out/runs", help="folder for the JSON and the MCAP log")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("tune", help="regenerate the tuned gain sets (same cost and budget for all)")
    p.add_argument("--controllers", nargs="+", choices=FAMILIES, default=list(FAMILIES))
    p.add_argument("--configurations", nargs="+", choices=("upright", "hanging"), default=["upright", "hanging"])
    p.add_argument("--tasks", nargs="+", choices=tuple(TASKS), default=list(TASKS))
    p.add_argument("--budget", type=_nonnegative_int, default=None, help="closed-loop runs per search")
    p.add_argument("--jobs", type=_nonnegative_int, default=2)
    p.add_argument("--out", default=None, help="data file (default: ipmj/tuned_gains.json)")
    p.add_argument("--merge", action="store_true", help="update only the tuned combinations in --out")
    p.set_defaults(func=cmd_tune)

    import importlib

    for module in _COMMAND_MODULES:
        importlib.import_module(module).register(sub)
    return parser


#: Modules with a ``register(subparsers)`` function adding their sub-commands.
_COMMAND_MODULES: list[str] = ["ipmj.cli_logs", "ipmj.experiments.cli"]


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"ipmj {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
