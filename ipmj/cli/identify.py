"""``ipmj identify`` and ``ipmj excite``: your rig (``ipmj.identification``).

``ipmj identify DATA --configuration C --out plant.json [--columns t=time,...] [--degrees]
[--fix NAME=VALUE ...]`` identifies the plant from a recording (a CSV or an ipmj log) and writes
the plant file, with a figure of the fit beside it (``plant.png``). ``ipmj excite
--configuration hanging --duration 30 --out excite.csv`` writes a designed input for a rig to
play; ``--simulate LOG.mcap`` also plays it on the MuJoCo plant (``--plant FILE``, the sensor
options) and logs the run, which ``ipmj identify`` reads.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from ipmj.cli.options import DELAY, DURATION, QUANTIZATION, SEED, SENSOR_NOISE, CliError, FloatRange, one_line

__all__ = ["register", "cmd_identify", "cmd_excite"]

AMPLITUDE = FloatRange(0.1, 1000.0, "N")
#: The shortest excitation, s: a second's fade in and out around the multisine.
MIN_EXCITE_S = 5.0


def _fixed(items: list[str] | None) -> dict[str, float]:
    from ipmj.identification.model import PARAMETERS

    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep or name not in PARAMETERS:
            raise CliError(f"--fix takes NAME=VALUE with NAME one of {', '.join(PARAMETERS)}; got {item!r}")
        try:
            v = float(value)
        except ValueError:
            raise CliError(f"--fix {name}: {value!r} is not a number") from None
        if not (v >= 0 and v < float("inf")) or (name in ("M", "m", "l") and v <= 0):
            raise CliError(f"--fix {name}: must be a finite number {'> 0' if name in ('M', 'm', 'l') else '>= 0'}, "
                           f"got {value!r}")
        out[name] = v
    return out


def cmd_identify(args: argparse.Namespace) -> int:
    from ipmj.identification import IdentificationError, identify, read_recording
    from ipmj.identification.estimate import fit_problems
    from ipmj.identification.document import draw_fit, plant_document
    from ipmj.identification.recording import parse_columns

    fixed = _fixed(args.fix)
    out = Path(args.out)
    if out.suffix != ".json":
        raise CliError(f"--out must name a .json file, got {one_line(str(out))!r}")
    if not out.parent.is_dir():
        raise CliError(f"cannot write {one_line(str(out))}: folder {one_line(str(out.parent))} does not exist")
    try:
        rec = read_recording(args.data, configuration=args.configuration, columns=parse_columns(args.columns),
                             degrees=args.degrees)
        t0 = time.perf_counter()
        print(f"identifying from {len(rec.t)} samples at {1e3 * rec.period:.3g} ms ...", file=sys.stderr, flush=True)
        found = identify(rec, fixed=fixed)
    except (IdentificationError, ValueError) as exc:
        raise CliError(str(exc)) from None
    problems = fit_problems(found)
    if problems and not args.write_anyway:
        raise CliError("; ".join(problems) + f": no plant file written (--write-anyway writes {one_line(str(out))})")
    for line in problems + ([found.fit["interval_note"]] if "interval_note" in found.fit else []):
        print(f"ipmj identify: note: {line}", file=sys.stderr)
    wall = time.perf_counter() - t0
    command = "ipmj identify " + shlex.join(args.argv[1:] if args.argv and args.argv[0] == "identify" else args.argv)
    doc = plant_document(found, rec, name=args.name or out.stem, command=command)
    doc["wall_s"] = round(wall, 3)
    out.write_text(json.dumps(doc, indent=1) + "\n")
    figure = out.with_suffix(".png")
    draw_fit(rec, found, figure)
    units = {"M": "kg", "m": "kg", "l": "m", "cart_damping": "N s/m", "pivot_damping": "N m s/rad",
             "cart_coulomb": "N"}
    for name, v in found.values.items():
        lo, hi = found.intervals[name]
        held = " (fixed)" if name in found.fixed else f"  95% [{lo:.5g}, {hi:.5g}]" + (
            " (one-sided: none of it is within the data)" if lo == 0.0 and name not in ("M", "m", "l") else "")
        print(f"{name} = {v:.5g} {units[name]}{held}")
    e = found.fit["nrmse_held_back"]
    print(f"delay {found.delay} samples; held-back NRMSE: x {e['x']:.3g}, theta {e['theta']:.3g} ({wall:.1f} s)")
    print(f"plant file: {out}\nfigure: {figure}")
    return 0


def cmd_excite(args: argparse.Namespace) -> int:
    from ipmj.identification.excitation import multisine, simulate, write_csv

    if args.configuration != "hanging":
        raise CliError("--configuration must be hanging: an open-loop excitation is safe only for the hanging "
                       "pendulum (the upright one falls)")
    out = Path(args.out)
    if not out.parent.is_dir():
        raise CliError(f"cannot write {one_line(str(out))}: folder {one_line(str(out.parent))} does not exist")
    if args.duration < MIN_EXCITE_S:
        raise CliError(f"--duration must be at least {MIN_EXCITE_S:g} s (a second's fade in and out around the "
                       f"multisine), got {args.duration:g}")
    forces = multisine(args.duration, amplitude=args.amplitude, seed=args.seed)
    write_csv(out, forces)
    print(f"excitation: {len(forces)} samples at 1 ms, peak {abs(forces).max():.3g} N -> {out}")
    if args.simulate:
        from ipmj import log
        from ipmj.plant.parameters import TABLE_I
        from ipmj.plant.sensors import SensorModel

        params = TABLE_I
        if args.plant:
            from ipmj.plant.files import load_plant

            try:
                params = load_plant(args.plant)
            except ValueError as exc:
                raise CliError(str(exc)) from None
        sensors = SensorModel(args.sensor_noise, args.quantization, int(round(args.delay / 1e-3)))
        run = simulate(forces, params=params, configuration=args.configuration, sensors=sensors, seed=args.seed)
        run.metadata["configuration"] = args.configuration
        log.write(run, args.simulate)
        print(f"simulated on the MuJoCo plant ({run.status}) -> {args.simulate}")
    return 0


def register(sub: Any) -> None:
    """Add ``ipmj identify`` and ``ipmj excite`` to ``sub``."""
    from ipmj.identification.model import PARAMETERS
    from ipmj.plant.parameters import CONFIGURATIONS

    p = sub.add_parser("identify", help="identify a cart-pole from a recording (CSV or ipmj log)")
    p.add_argument("data", metavar="DATA", help="a CSV (t, x, theta, force) or an ipmj run log (.mcap)")
    p.add_argument("--configuration", choices=CONFIGURATIONS, required=True)
    p.add_argument("--out", required=True, metavar="plant.json", help="the plant file to write (and its .png)")
    p.add_argument("--columns", default=None, metavar="t=time,x=cart,...",
                   help="the CSV's columns for t, x, theta and force, where they are named otherwise")
    p.add_argument("--degrees", action="store_true", help="the CSV's angle is in degrees")
    p.add_argument("--fix", nargs="+", metavar="NAME=VALUE",
                   help=f"hold parameters at known values ({', '.join(PARAMETERS)})")
    p.add_argument("--name", default=None, help="the plant's name (default: the file's stem)")
    p.add_argument("--write-anyway", action="store_true",
                   help="write the plant file even where the fit did not converge or predicts the held-back "
                        "part poorly (normalised RMS error above 0.1)")
    p.set_defaults(func=cmd_identify)

    e = sub.add_parser("excite", help="a designed excitation (multisine) for a rig to play, as CSV")
    e.add_argument("--configuration", choices=CONFIGURATIONS, default="hanging")
    e.add_argument("--duration", type=DURATION, default=30.0, metavar="S",
                   help=f"s, at least {MIN_EXCITE_S:g} (the fades in and out; default 30)")
    e.add_argument("--amplitude", type=AMPLITUDE, default=6.0, metavar="N", help="peak force, N (default 6)")
    e.add_argument("--seed", type=SEED, default=0, help="of the multisine's phases (default 0)")
    e.add_argument("--out", required=True, metavar="excite.csv")
    e.add_argument("--simulate", default=None, metavar="LOG.mcap",
                   help="also play it on the MuJoCo plant and log the run (for ipmj identify)")
    e.add_argument("--plant", default=None, metavar="FILE", help="with --simulate: the plant (default Table I)")
    e.add_argument("--sensor-noise", type=SENSOR_NOISE, default=(0.0,) * 4, metavar="STD",
                   help="with --simulate: sensor noise per channel (theta, theta_dot, x, x_dot)")
    e.add_argument("--quantization", type=QUANTIZATION, default=(0.0,) * 4, metavar="Q",
                   help="with --simulate: sensor resolution per channel")
    e.add_argument("--delay", type=DELAY, default=0.0, metavar="S", help="with --simulate: sensor delay, s")
    e.set_defaults(func=cmd_excite)
