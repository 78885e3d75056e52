"""``ipmj bound``: the time-optimal settling time under the actuator limit (``ipmj.bounds``).

``ipmj bound --task T --configuration C [--condition X] [--force-limit N ...] [--plant FILE]
[--hold S] [--track M] [--out DIR]`` prints ``time-optimal settling time: X s`` (with several limits one
such line each, after the limit), its lower bound, and the MuJoCo replay's check on stderr.
Bounds are kept in ``DIR/bounds.json`` and computed once. With several limits it draws the
floor against the limit (``DIR/bound_T_C.png``). ``--task swingup`` bounds the swing-up (upright,
the default configuration there) on its track (``--track``: another half-travel); where no
swing-up fits the track it says so in one line, with status 2.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from ipmj.cli.options import (FORCE_LIMIT, CliError, FloatRange, add_band_option, add_plant_options, one_line,
                               output_folder, plant_options_of)

__all__ = ["register", "cmd_bound"]
#: ``--hold``'s type: s after settling that the output stays in the band.
HOLD = FloatRange(0.05, 10.0, "s")
#: ``--track``'s type: the cart's half-travel, m.
TRACK = FloatRange(0.01, 100.0, "m")


def cmd_bound(args: argparse.Namespace) -> int:
    from ipmj.bounds import BoundError, BoundSpec
    from ipmj.bounds.cache import FILE_NAME, bound

    params = None
    if args.plant is not None:
        from ipmj.plant.files import load_plant

        try:
            params = load_plant(args.plant)
        except ValueError as exc:
            raise CliError(str(exc)) from None
        if args.condition != "nominal":
            params = _condition_params(args.condition, params)
    options = {k: v for k, v in plant_options_of(args).items() if v}
    if options:  # on the plant file's plant (its options where none is given here), or Table I
        from ipmj.plant.parameters import TABLE_I

        base = params if params is not None else _condition_params(args.condition, TABLE_I)
        try:
            params = base.replace(**options)
        except ValueError as exc:
            raise CliError(str(exc)) from None
    limits = list(dict.fromkeys(args.force_limit))
    if any(math.isinf(f) for f in limits):
        raise CliError("--force-limit none: a bound needs a limit, a number of N (without one any settling "
                       "time can be reached)")
    from ipmj.problem.tasks import task as get_task

    configuration = args.configuration or get_task(args.task).configuration
    if configuration is None:
        raise CliError(f"--configuration is required for the task {args.task!r} (upright or hanging)")
    try:
        hold = {} if args.hold is None else {"hold": args.hold}
        specs = [BoundSpec(args.task, configuration, force_limit=f, condition=args.condition, params=params,
                           track_limit=args.track, band=args.band, **hold) for f in limits]
    except ValueError as exc:
        raise CliError(str(exc)) from None
    out = output_folder(args.out)
    path = out / FILE_NAME
    rows: list[tuple[float, dict[str, Any]]] = []
    for spec in specs:
        print(f"bounding {spec.task} on the {spec.configuration} cart under {spec.force_limit:g} N ...",
              file=sys.stderr, flush=True)
        try:
            entry = bound(spec, path, progress=lambda line: print(line, file=sys.stderr, flush=True),
                          shipped=None if params is not None else _shipped())
        except BoundError as exc:
            raise CliError(f"{spec.force_limit:g} N: {exc}") from None
        rows.append((spec.force_limit, entry))
        prefix = f"{spec.force_limit:g} N: " if len(specs) > 1 else ""
        print(f"{prefix}time-optimal settling time: {entry['settling_time']:.3f} s", flush=True)
        lower = entry["lower"]
        print(f"  lower bound: " + (f"{lower:.4f} s ({entry['lower_argument']})" if lower is not None
                                    else f"none ({entry['lower_argument']})"), file=sys.stderr)
        print(f"  MuJoCo replay of the optimal forces: settles at {entry['replay_settling_time']:.3f} s, states "
              f"within {entry['replay_difference']:.1e} of the optimiser's ({entry['wall_s']:.1f} s to solve)",
              file=sys.stderr)
    if len(rows) > 1:
        figure = out / f"bound_{args.task}_{configuration}.png"
        draw_floor(rows, figure, title=f"{args.task}, {configuration} cart ({args.condition})")
        print(f"  figure: {one_line(str(figure))}", file=sys.stderr)
    return 0


def _shipped() -> Path:
    from ipmj.bounds.cache import SHIPPED

    return SHIPPED


def _condition_params(condition: str, params):
    from ipmj.problem.conditions import condition as get_condition

    try:
        return get_condition(condition).params(params)
    except ValueError as exc:
        raise CliError(str(exc)) from None


def draw_floor(rows: list[tuple[float, dict[str, Any]]], path: Path, *, title: str) -> None:
    """The upper and lower bounds against the force limit, log-log."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    limits = [f for f, _ in rows]
    upper = [e["settling_time"] for _, e in rows]
    lower = [e["lower"] if e["lower"] is not None else math.nan for _, e in rows]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.loglog(limits, upper, "o-", label="time-optimal trajectory (upper bound)")
    ax.loglog(limits, lower, "s--", label="momentum relaxation (lower bound)")
    ax.fill_between(limits, lower, upper, alpha=0.15)
    ax.set_xticks(limits, [f"{f:g}" for f in limits])
    ax.minorticks_off()
    ticks = sorted({round(v, 3) for v in upper + [v for v in lower if v == v]})
    ax.set_yticks(ticks, [f"{v:.3g}" for v in ticks], fontsize=7)
    ax.set_xlabel("force limit, N")
    ax.set_ylabel("least settling time, s")
    ax.set_title(f"The floor against the force limit:\n{title}", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def register(sub: Any) -> None:
    """Add ``ipmj bound`` to ``sub`` (what ``add_subparsers`` returned)."""
    from ipmj.problem.conditions import CONDITIONS
    from ipmj.plant.parameters import ACTUATOR_LIMIT, CONFIGURATIONS
    from ipmj.problem.tasks import ALL_TASKS

    p = sub.add_parser("bound", help="the time-optimal settling time under the force limit (CasADi + IPOPT)")
    p.add_argument("--task", choices=tuple(ALL_TASKS), required=True)
    p.add_argument("--configuration", choices=CONFIGURATIONS, default=None,
                   help="required but for a task that runs in one configuration (swingup: upright)")
    p.add_argument("--condition", choices=tuple(c for c in CONDITIONS if c != "disturbance"), default="nominal",
                   help="the plant's parameter variation (default nominal; a bound is on a noise-free plant)")
    p.add_argument("--force-limit", type=FORCE_LIMIT, nargs="+", default=[ACTUATOR_LIMIT], metavar="N",
                   help=f"force limits, N (default {ACTUATOR_LIMIT:g}); several draw the floor against the limit")
    p.add_argument("--plant", default=None, metavar="FILE",
                   help="a plant file (JSON of CartPoleParams fields: ipmj.plant.files) instead of Table I")
    add_plant_options(p)
    add_band_option(p)
    p.add_argument("--hold", type=HOLD, default=None, metavar="S",
                   help="s the output must stay in the band after settling (default 0.5)")
    p.add_argument("--track", type=TRACK, default=None, metavar="M",
                   help="the cart's half-travel, m, in place of the task's (the swing-up's: 0.4)")
    p.add_argument("--out", default="ipmj-bounds", metavar="DIR",
                   help="folder of the bound file and figure (default ./ipmj-bounds)")
    p.set_defaults(func=cmd_bound)
