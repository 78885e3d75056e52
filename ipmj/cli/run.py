"""``ipmj run``: one closed-loop run, its indices as JSON and its MCAP log (``--live``: served to
Foxglove)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ipmj import settings as job_settings
from ipmj.cli.options import (
    PORT, TUNE, SCENE_RATE, SPEED, WAIT, DELAY, DURATION, FORCE_LIMIT, QUANTIZATION, SENSOR_NOISE, SEED, TUNED_GAINS, CliError, one_line, output_folder, use_tuned_gains, add_plant_options, plant_options_of,
    add_band_option, add_reference_option,
)
from ipmj.files import atomic_path, write_text

__all__ = ["register", "cmd_run"]


def cmd_run(args: argparse.Namespace) -> int:
    """Run one scenario; write ``<out>/<stem>.json`` (indices) and ``<out>/<stem>.mcap`` (log).

    Both files are written whole (a temporary name, renamed into place at the end): an
    interrupted or failed run leaves neither, and concurrent runs never share a file unless
    they are the same run. Exit status 0 if the run completed or fell (a result either way),
    1 otherwise.
    """
    with use_tuned_gains(args.tuned_gains):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from ipmj import log
    from ipmj.gains.sets import FAMILIES, SHIPPED_PLUGINS
    from ipmj.output.live import DEFAULT_WAIT
    from ipmj.runs.scenario import Scenario

    plant = _plant_file(args)
    options = plant_options_of(args)
    if plant is not None:  # the file's options, where the command line gives none
        options = {k: v or getattr(plant["params"], k) for k, v in options.items()}
    controller, configuration = _swingup_choices(args)
    try:
        scenario = Scenario(controller=controller, task=args.task, condition=args.condition,
                            configuration=configuration, gains=args.gains, seed=args.seed,
                            duration=args.duration, **options,
                            force_limit=args.force_limit, sensor_noise=args.sensor_noise,
                            quantization=args.quantization, delay=args.delay, reading=args.reading,
                            tune=args.tune, reference=args.reference)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    args.plant_data = plant
    if scenario.gains == "tuned" and (scenario.controller in FAMILIES or scenario.controller in SHIPPED_PLUGINS):
        from ipmj.gains.sets import ending_note

        note = ending_note(scenario.tune, scenario.controller, scenario.configuration, scenario.task)
        if note is not None:
            print(f"ipmj run: note: {note}", file=sys.stderr)
    elif scenario.controller in SHIPPED_PLUGINS and args.gains is None:  # its tuned gains lack this problem
        print(f"ipmj run: note: the tuned gains have no {scenario.controller} / {scenario.configuration} / "
              f"{scenario.task}: it runs its default gains", file=sys.stderr)
    live_options = [f"--{n}" for n in ("port", "speed", "wait") if getattr(args, n) is not None]
    if live_options and not args.live:
        raise CliError(f"{', '.join(live_options)} {'needs' if len(live_options) == 1 else 'need'} --live")
    out = output_folder(args.out)
    stem = scenario.stem + ("" if plant is None else f"_plant-{plant['slug']}")
    json_path, log_path = out / f"{stem}.json", out / f"{stem}.mcap"
    try:
        log.check_writable(log_path)
    except ValueError as exc:
        raise CliError(f"cannot write to {one_line(str(out))}: {exc}") from None
    server = _live_server(args) if args.live else None  # a port in use is said before the run
    try:
        status = _simulate_and_write(args, scenario, json_path, log_path)
        if server is not None:
            server.serve(log_path, speed=args.speed or 1.0, wait=DEFAULT_WAIT if args.wait is None else args.wait)
        return status
    finally:
        if server is not None:
            server.close()


def _swingup_choices(args: argparse.Namespace) -> tuple[str, str]:
    """The controller spec and configuration of ``ipmj run``: ``--catch FAMILY`` names the
    energy controller catching with it (``ipmj.swingup.spec_with_catch``: ``energy-FAMILY``);
    without ``--configuration`` the task's own (the swing-up's upright), else hanging (the
    paper's VI.A). ``CliError`` (one line) for a ``--catch`` without ``--controller energy``."""
    controller = args.controller
    catch = getattr(args, "catch", None)
    if catch is not None:
        if controller != "energy":
            raise CliError(f"--catch {catch} needs --controller energy (the swing-up's controller), "
                           f"got --controller {controller}")
        from ipmj.swingup import spec_with_catch

        controller = spec_with_catch(catch)
    configuration = getattr(args, "configuration", None)
    if configuration is None:
        from ipmj.problem.tasks import task

        configuration = task(args.task).configuration or "hanging"
    return controller, configuration


def _live_server(args: argparse.Namespace):
    from ipmj.output.live import DEFAULT_PORT, LiveError, LiveServer

    try:
        return LiveServer(port=DEFAULT_PORT if args.port is None else args.port,
                          say=lambda line: print(line, file=sys.stderr, flush=True))
    except LiveError as exc:
        raise CliError(f"--live: {exc}") from None


def _simulate_and_write(args: argparse.Namespace, scenario, json_path: Path, log_path: Path) -> int:
    from ipmj import log
    from ipmj.indices.evaluation import evaluate, measures_for
    from ipmj.paper.readings import DEFAULT_READING
    from ipmj.runs.scenario import run_scenario

    out = json_path.parent
    plant = getattr(args, "plant_data", None)
    body = None if plant is None else {k: getattr(plant["params"], k) for k in ("M", "m", "l", "g", "bob_inertia")}
    try:
        run = run_scenario(scenario, engine=args.engine, params=body)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    result = {"scenario": scenario.as_dict(), "status": run.status, "reason": run.reason,
              "end_time": run.end_time, "log": str(log_path), "measures": {},
              **job_settings.current().judging()}  # the band the indices are judged in, where not 2%
    if plant is not None:  # the run's log records the plant file's contents
        run.metadata["plant_file"] = result["plant_file"] = {"name": plant["name"], "path": plant["path"],
                                                             "contents": plant["contents"]}
    for measure in measures_for(scenario.task):
        result["measures"][measure] = evaluate(run, scenario.task_value, measure)["indices"]
    # Both renamed into place only once both are whole (the JSON first, the log last).
    try:
        with atomic_path(log_path) as log_tmp, atomic_path(json_path) as json_tmp:
            log.write(run, log_tmp, **({} if args.scene_rate is None else {"scene_rate": args.scene_rate}))
            write_text(json_tmp, json.dumps(result, indent=2) + "\n")
    except (OSError, ValueError) as exc:
        # The folder stopped taking files mid-run (full, read-only...): ipmj.log says so with a
        # ValueError caused by the OSError. Named by the folder (a write() names no file).
        cause = exc if isinstance(exc, OSError) else exc.__cause__
        if not isinstance(cause, OSError):
            raise
        raise OSError(cause.errno, cause.strerror, str(out)) from None
    if plant is not None:
        print(f"plant: {plant['name']} (from {plant['path']})")
    shown_reading = "" if scenario.reading == DEFAULT_READING else f", reading {scenario.reading}"
    print(f"{scenario.controller} ({scenario.gains} gains{shown_reading}), task {scenario.task}, {scenario.condition}, "
          f"{scenario.configuration}: {run.status}" + (f" at t = {run.end_time:.3f} s: {run.reason}" if run.reason else ""))
    for measure, idx in result["measures"].items():
        if idx is None:
            continue
        if "swingup_time" in idx:
            shown = "not swung up" if idx["swingup_time"] is None else f"swing-up time {idx['swingup_time']:.3f} s"
            print(f"  {measure}: {shown}, peak cart travel {idx['peak_travel']:.4g} m, peak force "
                  f"{idx['peak_force']:.4g} N, energy error {idx['energy_error_iae']:.4g} J s (integral of its size)")
            continue
        ts = idx["settling_time"]
        if ts is None:  # the indices of a response that never settled are no numbers to print
            print(f"  {measure}: not settled (settling time, overshoot and steady-state error undefined)")
            continue
        print(f"  {measure}: settling time {ts:.3f} s, overshoot {idx['overshoot_pct']:.3f} %"
              + (f", steady-state error {idx['steady_state_error']:.4g}" if "steady_state_error" in idx else "")
              + (f", peak force {idx['peak_force']:.4g} N" if "peak_force" in idx else ""))
    print(f"  indices: {json_path}\n  log: {log_path}")
    return 0 if run.status in ("completed", "fell") else 1


def _plant_file(args: argparse.Namespace) -> dict[str, Any] | None:
    """``--plant FILE``: its parameters, name, a file-name-safe form of it and its contents."""
    path = getattr(args, "plant", None)
    if path is None:
        return None
    import re

    from ipmj.plant.files import load_plant, plant_name

    try:
        params = load_plant(path)
        name = plant_name(path)
        contents = json.loads(Path(path).read_text())
    except ValueError as exc:
        raise CliError(str(exc)) from None
    return {"params": params, "name": name, "path": str(path), "contents": contents,
            "slug": re.sub(r"[^A-Za-z0-9_.-]+", "-", name)[:40] or "plant"}


def register(sub: Any) -> None:
    """Add ``ipmj run`` to ``sub`` (what ``add_subparsers`` returned)."""
    from ipmj.problem.conditions import CONDITIONS
    from ipmj.gains.sets import BEYOND_PAPER, FAMILIES, GAIN_SETS
    from ipmj.paper.readings import DEFAULT_READING, READINGS
    from ipmj.plant.parameters import ACTUATOR_LIMIT
    from ipmj.problem.tasks import ALL_TASKS
    from ipmj.runs.scenario import ENGINES
    from ipmj.swingup import CATCHES

    p = sub.add_parser("run", help="one closed-loop run: indices as JSON and an MCAP log")
    p.add_argument("--controller", default="hybrid", metavar="CONTROLLER",
                   help=f"a family ({', '.join(FAMILIES)}; default hybrid), ipmj's MPC ({', '.join(BEYOND_PAPER)}) "
                        "or a plug-in spec (module.path:NAME or a registered name: ipmj.gains.plugins)")
    p.add_argument("--task", choices=tuple(ALL_TASKS), default="position",
                   help="the paper's position, velocity, balance, or swingup (from hanging to upright, beyond it)")
    p.add_argument("--condition", choices=tuple(CONDITIONS), default="nominal")
    p.add_argument("--configuration", choices=("upright", "hanging"), default=None,
                   help="default: the task's own (swingup: upright), else hanging")
    p.add_argument("--catch", choices=CATCHES, default=None, metavar="FAMILY",
                   help=f"--controller energy: the controller that catches the pendulum at the top, one of "
                        f"{', '.join(CATCHES)} (default lqr: the tuned upright-balance LQR)")
    p.add_argument("--gains", choices=GAIN_SETS + ("default",), default=None,
                   help="gain set: paper, design (lqr), tuned (default for a family); a plug-in's: default "
                        "(its own, its default) or tuned (its entry in --tuned-gains FILE)")
    p.add_argument("--seed", type=SEED, default=0, help=f"0 to {SEED.maximum}")
    p.add_argument("--duration", type=DURATION, default=None,
                   help=f"s, {DURATION.minimum:g} to {DURATION.maximum:g} (default: the task's)")
    add_plant_options(p)
    add_reference_option(p)
    add_band_option(p)
    p.add_argument("--plant", default=None, metavar="FILE",
                   help="a plant file (ipmj identify writes one: ipmj.plant.files) in place of Table I; its "
                        "plant options (friction, rod) unless the command line gives one")
    p.add_argument("--force-limit", type=FORCE_LIMIT, default=ACTUATOR_LIMIT, metavar="N",
                   help=f"largest force the motor applies, N, {FORCE_LIMIT.minimum:g} to {FORCE_LIMIT.maximum:g} "
                        f"or none (default {ACTUATOR_LIMIT:g}: the limit the tuned gains were tuned under and the "
                        "reproduction runs with)")
    p.add_argument("--sensor-noise", type=SENSOR_NOISE, default=(0.0,) * 4, metavar="S",
                   help="standard deviation of the measurement noise: one number or four "
                        "(theta rad, theta_dot rad/s, x m, x_dot m/s), comma-separated (default 0)")
    p.add_argument("--quantization", type=QUANTIZATION, default=(0.0,) * 4, metavar="Q",
                   help="measurement resolution: one number or four, same channels and units (default 0: none)")
    p.add_argument("--delay", type=DELAY, default=0.0, metavar="T",
                   help=f"measurement delay, s, 0 to {DELAY.maximum:g}, whole ticks of 1 ms (default 0)")
    p.add_argument("--reading", choices=tuple(READINGS), default=DEFAULT_READING,
                   help=f"a reading of the paper where it is ambiguous (default {DEFAULT_READING}; "
                        "ipmj.paper.readings and docs/design.md say what each changes)")
    p.add_argument("--tune", type=TUNE, default=0, metavar="S",
                   help="the tuned gains of independent tune S (ipmj/tunes/tune_S.json; default 0: "
                        "ipmj's tuned-gains file)")
    p.add_argument("--engine", choices=ENGINES, default="native",
                   help="simulation loop (default native)")
    p.add_argument("--out", default="out/runs", help="folder for the JSON and the MCAP log")
    p.add_argument("--scene-rate", type=SCENE_RATE, default=None, metavar="HZ",
                   help="frames per simulated second of the log's 3D scene, /scene (default 50; 0: none)")
    p.add_argument("--live", action="store_true",
                   help="also serve the run to Foxglove (Open connection, ws://127.0.0.1:PORT), paced in real time")
    p.add_argument("--port", type=PORT, default=None, help="--live: the localhost port (default 8765; 0: any free one)")
    p.add_argument("--speed", type=SPEED, default=None, metavar="X", help="--live: X times real time (default 1)")
    p.add_argument("--wait", type=WAIT, default=None, metavar="S",
                   help="--live: seconds to wait for a client (default 120)")
    p.add_argument("--tuned-gains", type=TUNED_GAINS, default=None, metavar="FILE",
                   help="the tuned gain sets from FILE (as ipmj tune writes) instead of ipmj's own")
    p.set_defaults(func=cmd_run)
