"""``ipmj tune``: the tuned gain sets regenerated (``ipmj.tuning``: CMA-ES, one cost and rule for all)."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any

from ipmj.cli.options import (
    BUDGET, DURATION, JOBS, JSON_PATH, RESTARTS, SEED, CliError, one_line, use_plant_file, add_band_option, writable_file,
)

__all__ = ["register", "cmd_tune", "DEFAULT_TUNE_OUT"]

#: Where ``ipmj tune`` writes by default: a file of the working folder (never the installed package).
DEFAULT_TUNE_OUT = "tuned_gains.json"


def _read_tuned_file(path: Path) -> dict[str, Any]:
    from ipmj.gains.sets import parse_tuned_gains

    try:
        data = json.loads(path.read_text())
        parse_tuned_gains(data, str(path))
    except (OSError, ValueError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise CliError(f"cannot merge into {one_line(str(path))}: {one_line(why)[:200]}") from None
    return data


def _backend_of(args: argparse.Namespace) -> dict[str, Any]:
    """``backend``/``address`` for ``tuning.tune_all``, only where not the default (local)."""
    from ipmj.cli.sweep import check_backend_options

    check_backend_options(args)
    if args.backend == "local":
        return {}
    return {"backend": args.backend, "address": args.address}


def _check_tunable(controllers: list[str], configurations: list[str], tasks: list[str]) -> None:
    """``CliError`` (one line) for a controller that is neither a family nor a plug-in spec with
    a well-formed, non-empty tunable space and a factory that builds with its defaults, and for a
    task its configuration or controller cannot run (the swing-up: upright, a plug-in): refused
    before any run starts."""
    from ipmj.gains.sets import FAMILIES
    from ipmj.problem.tasks import task as get_task
    from ipmj.runs.scenario import Scenario, check_plugins
    from ipmj.tuning.problems import problem

    for t in dict.fromkeys(tasks):
        own = get_task(t).configuration
        wrong = [c for c in dict.fromkeys(configurations) if own is not None and c != own]
        if wrong:
            raise CliError(f"--configurations {wrong[0]}: the task {t} is tuned {own} only (it ends {own}: its "
                           f"angle is the {own} one); use --configurations {own} with --tasks {t}")
        families = [c for c in dict.fromkeys(controllers) if c in FAMILIES]
        if own is not None and families:
            raise CliError(f"--controllers {families[0]}: the task {t} is beyond the paper, whose families do not "
                           f"run it; name its own controller (--controllers energy, or energy-FAMILY)")
    specs = [c for c in dict.fromkeys(controllers) if c not in FAMILIES]
    try:
        for c in specs:
            for configuration in configurations:
                for t in tasks:
                    problem(c, configuration, t)
        check_plugins([Scenario(controller=c, task=t, configuration=conf, gains="default")
                       for c in specs for conf in configurations for t in tasks])
    except ValueError as exc:
        raise CliError(one_line(str(exc))) from None


def cmd_tune(args: argparse.Namespace) -> int:
    """Tune the chosen combinations and write the gain sets to ``--out`` (default
    ``./tuned_gains.json``): a new file, or with ``--force`` a replaced one, or with
    ``--merge`` the existing file with only the tuned combinations replaced."""
    from ipmj import tuning

    out = Path(args.out)
    # Refuse now, not after many minutes of tuning: an unwritable destination, an existing
    # file not asked to be replaced, a file to merge into that is not tuned-gains data.
    writable_file(out)
    backend = _backend_of(args)
    if out.exists() and not (args.force or args.merge):
        raise CliError(f"{one_line(str(out))} exists; pass --force to replace it or --merge to update "
                       "only the tuned combinations in it")
    if args.merge and out.exists():
        _read_tuned_file(out)
    _check_tunable(args.controllers, args.configurations, args.tasks)
    command = shlex.join(["ipmj", *getattr(args, "argv", ["tune"])])
    from ipmj.plant.files import active_plant

    with use_plant_file(getattr(args, "plant", None)):
        plant = active_plant()
        if plant is not None:
            print(f"tuning on the plant {plant[1]} (from {plant[2]})", file=sys.stderr)
        data = tuning.tune_all(families=args.controllers, configurations=args.configurations, tasks=args.tasks,
                               evaluations=args.budget, restarts=args.restarts, horizon=args.horizon,
                               seed=args.seed, jobs=args.jobs, command=command,
                               progress=lambda msg: print(msg, file=sys.stderr, flush=True), **backend)
        if plant is not None:
            data["plant"] = {"name": plant[1], "path": plant[2], "params": plant[0].key_values()}
    if args.merge and out.exists():  # read again: the file as it is now, not as it was
        data = tuning.merge(_read_tuned_file(out), data, command=command)
    tuning.write(data, out)
    print(f"tuned gains written to {out}")
    return 0


def register(sub: Any) -> None:
    """Add ``ipmj tune`` to ``sub`` (what ``add_subparsers`` returned)."""
    from ipmj.problem.tasks import ALL_TASKS, TASKS
    from ipmj.cli.sweep import add_backend_options

    from ipmj.tuning import HORIZONS, MAX_RESTARTS, TUNED_FAMILIES

    p = sub.add_parser("tune", help="regenerate the tuned gain sets (CMA-ES, the same cost and rule for all)")
    p.add_argument("--controllers", "--controller", nargs="+", default=list(TUNED_FAMILIES), metavar="CONTROLLER",
                   help=f"families to tune (default {' '.join(TUNED_FAMILIES)}: the full tune, what ipmj ships), "
                        "or plug-in specs (module.path:NAME or a registered name, with tunable_parameters: "
                        "ipmj.gains.plugins)")
    p.add_argument("--configurations", nargs="+", choices=("upright", "hanging"), default=["upright", "hanging"])
    p.add_argument("--tasks", nargs="+", choices=tuple(ALL_TASKS), default=list(TASKS),
                   help="the paper's position, velocity, balance (default: all three), or swingup (beyond it: "
                        "upright only, for its own controllers: --controllers energy --configurations upright)")
    add_band_option(p)
    p.add_argument("--plant", default=None, metavar="FILE",
                   help="tune on the plant of FILE (ipmj identify writes one: ipmj.plant.files) in place of "
                        "Table I; the gains file records it")
    p.add_argument("--budget", type=BUDGET, default=None,
                   help=f"most cost evaluations per search, {BUDGET.minimum} to {BUDGET.maximum} "
                        "(default: scaled to the search's dimension, ipmj.tuning.default_evaluations)")
    p.add_argument("--restarts", type=RESTARTS, default=MAX_RESTARTS,
                   help=f"most CMA-ES restarts per search, {RESTARTS.minimum} to {RESTARTS.maximum} "
                        f"(default {MAX_RESTARTS})")
    p.add_argument("--horizon", type=DURATION, default=None,
                   help=f"s, of every tuning run (default {HORIZONS['cart']:g} for VI.A's loops on the hanging "
                        f"cart, {HORIZONS['swingup']:g} for the swing-up, {HORIZONS['pendulum']:g} otherwise)")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the searches' generators (default 0)")
    p.add_argument("--jobs", type=JOBS, default=min(2, JOBS.maximum), help=f"worker processes, 1 to {JOBS.maximum}")
    p.add_argument("--out", type=JSON_PATH, default=Path(DEFAULT_TUNE_OUT),
                   help=f"data file to write (default ./{DEFAULT_TUNE_OUT}; ipmj's own is never written)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--force", action="store_true", help="replace --out if it exists")
    g.add_argument("--merge", action="store_true",
                   help="update only the tuned combinations in --out, keeping every other entry")
    add_backend_options(p)
    p.set_defaults(func=cmd_tune)
