"""``ipmj reproduce`` and the per-table scripts' command line (``experiments/table_NN.py``).

A bad option exits with status 2 and a one-line message; interruptions and system errors end
as ``ipmj.cli.faults`` says. A reproduction replaces ``--out``'s report and its files only once
it is finished: an interrupted one leaves them as they were (``ipmj.experiments.reproduce``).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import Any

from ipmj.cli import faults, gl
from ipmj.cli.sweep import add_backend_options, check_backend_options
from ipmj.cli.options import (
    JOBS, SEED_COUNT, TABLES, TUNED_GAINS, CliError, OneLineParser, output_folder, use_plant_file, use_tuned_gains, add_band_option,
)

__all__ = ["register", "cmd_reproduce", "table_main", "add_common_options"]


def add_common_options(p: argparse.ArgumentParser, default_out: str) -> None:
    """Options shared by ``ipmj reproduce`` and the table scripts."""
    from ipmj.experiments.tables import DEFAULT_SEEDS, LOG_CHOICES, LOG_RULES, QUICK_HORIZON, QUICK_SEEDS

    p.add_argument("--out", default=default_out, help=f"output folder (default {default_out})")
    p.add_argument("--quick", action="store_true",
                   help=f"short horizons ({QUICK_HORIZON:g} s) and {QUICK_SEEDS} noise seeds: a smoke test, not the protocol")
    p.add_argument("--jobs", type=JOBS, default=None,
                   help=f"worker processes, 1 to {JOBS.maximum} (default: the CPU count, {os.cpu_count()})")
    p.add_argument("--seeds", type=SEED_COUNT, default=None,
                   help=f"noise seeds K for the disturbance tables, 1 to {SEED_COUNT.maximum} "
                        f"(default {DEFAULT_SEEDS}; {QUICK_SEEDS} with --quick)")
    p.add_argument("--tuned-gains", type=TUNED_GAINS, default=None, metavar="FILE",
                   help="the tuned gain sets from FILE (as ipmj tune writes) instead of ipmj's own")
    p.add_argument("--logs", choices=LOG_CHOICES, default="default",
                   help="which runs keep their full-rate MCAP log in OUT/logs: "
                        + "; ".join(f"{k}: {v}" for k, v in LOG_RULES.items()) + " (default: default)")
    p.add_argument("--no-logs", dest="logs", action="store_const", const="none", help="the same as --logs none")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    p.add_argument("--plant", default=None, metavar="FILE",
                   help="every table on the plant of FILE (ipmj identify writes one: ipmj.plant.files) in place "
                        "of Table I, its name in the report")
    add_band_option(p)
    add_backend_options(p)


def _run(args: argparse.Namespace, prog: str, tables: Sequence[str] | None, argv: Sequence[str]) -> dict:
    from ipmj.runs.backends import BackendUnavailable
    from ipmj.experiments.reproduce import command_line, reproduce

    check_backend_options(args)
    output_folder(args.out)
    controller = getattr(args, "controller", None)
    if getattr(args, "gains", None) is not None and controller is None:
        raise CliError("--gains FILE is the gains of --controller SPEC; pass --controller too")
    with use_plant_file(getattr(args, "plant", None)):
        return _reproduce(args, prog, tables, argv)


def _reproduce(args: argparse.Namespace, prog: str, tables: Sequence[str] | None, argv: Sequence[str]) -> dict:
    from ipmj.runs.backends import BackendUnavailable
    from ipmj.experiments.reproduce import command_line, reproduce

    controller = getattr(args, "controller", None)
    with use_tuned_gains(args.tuned_gains):
        try:
            return reproduce(args.out, tables=tables, quick=args.quick, jobs=args.jobs, seeds=args.seeds,
                             videos=getattr(args, "videos", False), logs=args.logs, progress=args.progress,
                             command=command_line([*prog.split(), *argv]), backend=args.backend,
                             address=args.address, controller=controller,
                             plugin_gains=getattr(args, "gains", None))
        except (ValueError, BackendUnavailable) as exc:
            raise CliError(str(exc)) from None


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Run every table (or ``--tables``), write REPORT.md, results.json, tables/, figures/."""
    doc = _run(args, "ipmj reproduce", list(args.tables) if args.tables else None, _argv_of(args))
    claims = doc["claims"]
    for j in claims.get("tuned_primary", []):
        def verdict(baseline: str) -> str:
            return next((v["verdict"] for v in claims.get(f"{baseline}_primary", []) if v["id"] == j["id"]), "—")
        ot = j.get("over_tunes")
        tuned = f"{ot['verdict']} ({ot['holds']} of {ot['tunes']} tunes hold)" if ot else j["verdict"]
        print(f"  {j['id']:<24} tuned: {tuned:<14} LQR design: {verdict('design_lqr'):<14} "
              f"paper's gains: {verdict('paper')}")
    for plugin in (doc.get("mpc"), doc.get("plugin")):
        if plugin is None:
            continue
        counts: dict[str, int] = {}
        for c in plugin["comparisons"]:
            counts[c["verdict"]] = counts.get(c["verdict"], 0) + 1
        print(f"  {plugin['spec']} ({plugin['gains']} gains) against the tuned controllers and the design LQR: "
              + (", ".join(f"{n} {v}" for v, n in counts.items()) or "no comparison in these tables"))
    print(f"{doc['meta']['runs']} runs in {doc['meta']['wall_s']:.1f} s -> {os.path.join(args.out, 'REPORT.md')}")
    return 0


def register(sub: Any) -> None:
    """Add ``ipmj reproduce`` to ``sub`` (what ``add_subparsers`` returned)."""
    p = sub.add_parser("reproduce", help="run every paper table and write the reproduction report",
                       description="Run Tables IV-XV (hybrid, LQR, PID; paper and tuned gains, and the "
                                   "design LQR; both configurations) in parallel and write REPORT.md, results.json, "
                                   "tables/, figures/ and logs/ into --out, replacing those of an "
                                   "earlier reproduction there once all is done.")
    add_common_options(p, "reproduction")
    p.add_argument("--tables", type=TABLES, default=None,
                   help="comma-separated subset, e.g. IV,X or 4,10 (default: all twelve)")
    p.add_argument("--videos", action="store_true",
                   help="also render videos of the primary runs (ipmj.output.render; needs OpenGL)")
    p.add_argument("--controller", default=None, metavar="SPEC",
                   help="your controller (module.path:NAME or a registered name, ipmj.gains.plugins): a row in every "
                        "table and figure, and a report section judging it against the tuned hybrid, LQR, PID "
                        "and the design LQR")
    p.add_argument("--gains", type=TUNED_GAINS, default=None, metavar="FILE",
                   help="--controller's gains from FILE (as ipmj tune --controller SPEC --out FILE writes; "
                        "default: its own defaults)")
    p.set_defaults(func=cmd_reproduce)


def _argv_of(args: argparse.Namespace) -> list[str]:
    """The options of ``args`` as a command line, for the report (argparse keeps no raw argv)."""
    out = ["--out", args.out]
    if args.quick:
        out.append("--quick")
    for name in ("jobs", "seeds"):
        if getattr(args, name, None) is not None:
            out += [f"--{name}", str(getattr(args, name))]
    if getattr(args, "tables", None):
        out += ["--tables", ",".join(args.tables)]
    if args.tuned_gains is not None:
        out += ["--tuned-gains", str(args.tuned_gains)]
    if getattr(args, "plant", None) is not None:
        out += ["--plant", str(args.plant)]
    if getattr(args, "controller", None) is not None:
        out += ["--controller", args.controller]
    if getattr(args, "gains", None) is not None:
        out += ["--gains", str(args.gains)]
    if args.logs != "default":
        out += ["--logs", args.logs]
    if getattr(args, "backend", "local") != "local":
        out += ["--backend", args.backend] + (["--address", args.address] if args.address else [])
    for flag, on in (("--no-progress", not args.progress),
                     ("--videos", getattr(args, "videos", False))):
        if on:
            out.append(flag)
    return out


def table_main(table_id: str, argv: Sequence[str] | None = None) -> int:
    """``experiments/table_NN.py``: run one table's scenarios and print paper beside ours."""
    argv = list(sys.argv[1:] if argv is None else argv)
    state: dict[str, argparse.Namespace] = {}
    with gl.gl_off():
        from ipmj.experiments.tables import table

        tdef = table(table_id)
        prog = f"table_{tdef.number:02d}.py"

        def run() -> int:
            from ipmj.experiments.report import console_table

            p = OneLineParser(prog=prog, description=f"Table {tdef.id} of the paper: {tdef.title} "
                              f"({tdef.section}); runs hybrid, LQR and PID with the tuned and paper gain sets (and the design LQR) on both "
                              "configurations and prints the paper's values beside ours.")
            add_common_options(p, f"reproduction/table_{tdef.number:02d}")
            args = state["args"] = p.parse_args(argv)
            doc = _run(args, f"python experiments/{prog}", [tdef.id], _argv_of(args))
            print(console_table(tdef, doc["tables"][tdef.id]))
            print(f"\n{doc['meta']['runs']} runs in {doc['meta']['wall_s']:.1f} s -> {args.out}")
            return 0

        return faults.run_command(prog, run, sweep=lambda: [state["args"].out] if "args" in state else [])
