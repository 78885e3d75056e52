"""``ipmj sweep``: robustness maps over plant parameters (``ipmj.sweep``), on this machine or a
Ray cluster; and the ``--backend``/``--address`` options that ``reproduce`` and ``tune`` share.

A bad option (an axis included) exits with status 2 and one line; a changed grid in an existing
``--out`` too, and an ``--out`` another sweep is writing into (it holds ``.sweep.lock``). A
failure of the environment in a run (a missing file, no memory: status 1; a plug-in that cannot
be used: status 2) ends the sweep with one line and writes no row for it. An interrupted sweep
keeps every row written so far: run the same command again to finish it (and to run again the
cells whose row is an ``error``).
"""

from __future__ import annotations

import argparse
import errno
import os
import shlex
from typing import Any

from ipmj.cli.options import (
    AXIS, DURATION, FORCE_LIMIT, JOBS, SEED_COUNT, TUNED_GAINS, CliError, output_folder, use_tuned_gains, add_band_option,
    add_reference_option,
)

__all__ = ["register", "cmd_sweep", "add_backend_options", "check_backend_options"]


def add_backend_options(p: argparse.ArgumentParser) -> None:
    """``--backend local|ray`` and ``--address`` (``ipmj.runs.backends``)."""
    from ipmj.runs.backends import BACKENDS

    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="where the runs go: local (a process pool here, default) or ray (the ipmj[ray] extra: "
                        "a local Ray instance, or the cluster at --address)")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="with --backend ray: join the Ray cluster at ADDR (auto: the one `ray start` made here; "
                        "or HOST:PORT) instead of starting a local instance")


def check_backend_options(args: argparse.Namespace) -> None:
    """``CliError`` for an ``--address`` without ``--backend ray``."""
    if getattr(args, "address", None) is not None and args.backend != "ray":
        raise CliError(f"--address ({args.address!r}) needs --backend ray")


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run the grid's missing cells into ``--out``; write the maps and SUMMARY.md."""
    from ipmj.runs.backends import BackendUnavailable
    from ipmj.problem.tasks import task
    from ipmj.gains.sets import FAMILIES
    from ipmj.runs.scenario import Scenario, check_plugins
    from ipmj.sweep import Grid, sweep

    check_backend_options(args)
    duration = args.duration if args.duration is not None else task(args.task).duration
    try:
        controllers = tuple(dict.fromkeys(args.controller))
        gains = args.gains
        if gains is None and all(c in FAMILIES for c in controllers):
            gains = "tuned"  # as before plug-ins: a sweep of the families resumes as it was
        plant = None
        if args.plant is not None:  # the grid's centre: the axes vary its parameters
            from ipmj.plant.files import BODY, load_plant

            params = load_plant(args.plant)
            from ipmj.plant.parameters import PLANT_OPTIONS

            plant = tuple((k, float(getattr(params, k))) for k in (*BODY, *(o.name for o in PLANT_OPTIONS)))
        grid = Grid(controllers, args.task, args.configuration, args.condition, gains,
                    args.seeds, float(duration), args.force_limit, tuple(args.axis), plant,
                    reference=args.reference, band=args.band)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    out = output_folder(args.out)
    jobs = args.jobs if args.jobs is not None else (None if args.address else os.cpu_count() or 1)
    command = shlex.join(["ipmj", *getattr(args, "argv", ["sweep"])])
    with use_tuned_gains(args.tuned_gains):
        try:
            check_plugins([Scenario(controller=c, task=args.task, configuration=args.configuration,
                                    gains=grid.gains_of(c)) for c in controllers])
            r = sweep(grid, out, jobs=jobs, backend=args.backend, address=args.address, progress=args.progress,
                      command=command)
        except (ValueError, BackendUnavailable) as exc:  # GridChanged, SweepBusy, no tuned gains, PluginError
            raise CliError(str(exc)) from None
        except MemoryError:  # the environment's, as an OSError is: one line, status 1
            raise OSError(errno.ENOMEM, "out of memory in a run of the sweep; the rows so far are kept: rerun "
                                        "(with fewer --jobs) to resume") from None
    print(f"{r['runs']} runs ({r['ran']} run now, {r['failed']} did not complete) in {r['wall_s']:.1f} s"
          + (f"; {r['dropped']} incomplete row(s) dropped and run again" if r["dropped"] else ""))
    print(f"  table: {out / 'results.csv'}\n  summary: {r['summary']}\n  maps: " + ", ".join(
        os.path.basename(p) for p in r["maps"]))
    return 0


def register(sub: Any) -> None:
    """Add ``ipmj sweep`` to ``sub`` (what ``add_subparsers`` returned)."""
    from ipmj.problem.conditions import CONDITIONS
    from ipmj.gains.sets import FAMILIES, GAIN_SETS
    from ipmj.plant.parameters import ACTUATOR_LIMIT
    from ipmj.problem.tasks import ALL_TASKS
    from ipmj.sweep.grid import AXES

    p = sub.add_parser("sweep", help="robustness maps: controllers x plant-parameter axes x seeds",
                       description="Run every controller on a grid of plants (--axis, repeatable) with --seeds "
                                   "seeds per cell, the controllers designed on the nominal model; write "
                                   "OUT/results.csv (a row per run, as runs finish), heatmaps OUT/*.png and "
                                   "OUT/SUMMARY.md. Run it again into the same OUT to finish an interrupted sweep.")
    p.add_argument("--controller", nargs="+", required=True, metavar="CONTROLLER",
                   help=f"families ({', '.join(FAMILIES)}) or plug-in specs (module.path:NAME or a registered "
                        "name: ipmj.gains.plugins)")
    p.add_argument("--task", choices=tuple(ALL_TASKS), default="balance",
                   help="the paper's position, velocity, balance, or swingup (from hanging to upright, beyond it: "
                        "upright only, e.g. --controller energy; a run holds when it swung up)")
    p.add_argument("--configuration", choices=("upright", "hanging"), default="upright")
    p.add_argument("--condition", choices=tuple(CONDITIONS), default="nominal")
    p.add_argument("--gains", choices=GAIN_SETS + ("default",), default=None,
                   help="gain set of every controller (default: tuned, and a plug-in's own defaults)")
    p.add_argument("--axis", type=AXIS, action="append", required=True, metavar="NAME=START:STOP:COUNT",
                   help="COUNT evenly spaced values from START to STOP (both included) of one plant parameter: "
                        + ", ".join(AXES) + " (repeatable; the grid is their product)")
    p.add_argument("--seeds", type=SEED_COUNT, default=1, help=f"seeds per cell, 1 to {SEED_COUNT.maximum} (default 1)")
    p.add_argument("--duration", type=DURATION, default=None,
                   help=f"s, {DURATION.minimum:g} to {DURATION.maximum:g} (default: the task's)")
    p.add_argument("--force-limit", type=FORCE_LIMIT, default=ACTUATOR_LIMIT, metavar="N",
                   help=f"largest force the motor applies, N, or none (default {ACTUATOR_LIMIT:g}: the "
                        "reproduction's and the tuning's)")
    add_reference_option(p)
    add_band_option(p)
    p.add_argument("--plant", default=None, metavar="FILE",
                   help="a plant file (ipmj identify's plant.json: ipmj.plant.files) as the grid's centre: the axes "
                        "vary its parameters, its friction holds where no axis varies it (default Table I)")
    p.add_argument("--out", required=True, help="output folder (resumed if it holds this sweep)")
    p.add_argument("--jobs", type=JOBS, default=None,
                   help=f"workers, 1 to {JOBS.maximum} (default: the CPU count, {os.cpu_count()}; with --address "
                        "every CPU of the cluster)")
    add_backend_options(p)
    p.add_argument("--tuned-gains", type=TUNED_GAINS, default=None, metavar="FILE",
                   help="the tuned gain sets from FILE (as ipmj tune writes) instead of ipmj's own")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    p.set_defaults(func=cmd_sweep)
