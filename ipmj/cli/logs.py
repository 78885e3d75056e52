"""Sub-commands for run logs: ``ipmj log``, ``ipmj video``, ``ipmj replay``.

Heavy modules are imported inside the commands so that building the parser stays cheap.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from ipmj.cli.options import FPS, LAYOUT_PATH, MP4_PATH, PIXELS, CliError

__all__ = ["register", "cmd_log", "cmd_video", "cmd_replay"]


def _fmt_bytes(n: int) -> str:
    return f"{n} B" if n < 1024 else f"{n / 1024:.1f} KiB" if n < 1024**2 else f"{n / 1024**2:.2f} MiB"


def _short(text: str, width: int = 100) -> str:
    text = text.replace("\n", " ")
    return text if len(text) <= width else text[: width - 3] + "..."


def cmd_log(args: argparse.Namespace) -> int:
    """Print a summary of a run log; exit status 1 if the log is incomplete."""
    from ipmj.log import LogError, info

    try:
        i = info(args.file, check_crcs=not args.no_crc)
    except (LogError, OSError) as exc:
        raise CliError(str(exc)) from exc
    state = "complete" if i.complete else f"INCOMPLETE: {i.detail}"
    print(f"{i.path}: {_fmt_bytes(i.size_bytes)}, {i.chunks} chunks, {state}")
    if i.status is not None:
        at = f" at t = {i.end_time:.6g} s" if i.end_time is not None else ""
        print(f"status:   {i.status}{at}" + (f": {i.reason}" if i.reason else ""))
    else:
        print("status:   unknown (the end of the run is not in the log)")
    span = (f", t = {i.first_time:.6g} .. {i.last_time:.6g} s (duration {i.last_time - i.first_time:.6g} s)"
            if i.first_time is not None else "")
    print(f"samples:  {i.samples} ticks{span}")
    print("channels:")
    for c in i.channels:
        print(f"  {c.topic:<24} {c.schema:<30} {c.encoding:<5} {c.messages:>8} messages")
    print("metadata:")
    for name, record in i.metadata.items():
        print(f"  {name}:")
        for key, value in record.items():
            print(f"    {key} = {value if args.full else _short(value)}")
    print("attachments:" + ("" if i.attachments else " none"))
    for name, media, size in i.attachments:
        print(f"  {name} ({media}, {_fmt_bytes(size)})")
    if args.layout is not None:
        from ipmj.log.layout import write_layout

        try:
            lay = write_layout(args.file, args.layout)
        except (LogError, OSError) as exc:
            raise CliError(f"cannot write the layout {args.layout}: {exc}") from exc
        print(f"layout:   {args.layout} ({len(lay['configById'])} panels; in Foxglove: Layouts, Import from file)")
    return 0 if i.complete else 1


def cmd_video(args: argparse.Namespace) -> int:
    """Render a logged run to an mp4 (written whole: nothing is left if it fails); ``main``
    has checked that the ``MUJOCO_GL`` in force renders here."""
    from ipmj.log import IncompleteLogError, LogError, check_writable, read
    from ipmj.output.render import RenderError, render_video

    try:
        out = check_writable(args.output)
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    try:
        run = read(args.file, allow_incomplete=args.allow_incomplete)
    except IncompleteLogError as exc:
        raise CliError(f"{exc} (pass --allow-incomplete to render them)") from exc
    except (LogError, OSError) as exc:
        raise CliError(str(exc)) from exc
    if run.status == "incomplete":
        print(f"ipmj video: warning: {run.reason}; rendering its {len(run)} complete ticks", file=sys.stderr)
    try:
        v = render_video(run, out, fps=args.fps, width=args.width, height=args.height,
                         camera=args.camera, overlay=not args.no_overlay, antialias=not args.no_antialias)
    except (RenderError, ValueError, OSError) as exc:
        raise CliError(str(exc)) from exc
    if args.json:
        json.dump({"path": str(v.path), "frames": v.frames, "fps": v.fps, "width": v.width,
                   "height": v.height, "duration_s": v.duration}, sys.stdout)
        print()
    else:
        print(f"wrote {v.path}: {v.frames} frames, {v.width}x{v.height}, {v.fps:g} fps, {v.duration:.3f} s")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """Re-simulate a logged run; exit status 1 unless it matches the log exactly (every value,
    the length, status and reason: ``ipmj.loop.record.compare_runs``). A plug-in module the log names is imported
    only when ``--controller`` names it too (``ipmj.runs.scenario.replay_controller``)."""
    from ipmj import log
    from ipmj.loop.record import compare_runs
    from ipmj.runs.scenario import replay, replay_controller

    try:
        logged = log.read(args.file, check_crcs=True)
        spec = replay_controller(logged, args.controller)
        if args.controller is not None:
            print(f"controller {spec} (named by --controller, as the log names it)")
        rerun = replay(logged, controller=args.controller)
    except (OSError, ValueError) as exc:
        raise CliError(str(exc)) from None
    c = compare_runs(logged, rerun)
    print(f"replayed {args.file}: {len(rerun)} samples (logged {len(logged)}), status {rerun.status} "
          f"(logged {logged.status})")
    for name, value in c.largest.items():
        nans = c.one_sided_nans[name]
        print(f"  largest difference in {name}: {value:.3g}" + (f" ({nans} NaN on one side only)" if nans else ""))
    for line in c.mismatches:
        print(f"  differs: {line}")
    print(f"largest difference from the logged trajectory: {c.worst:.3g}")
    return 0 if c.equal else 1


def register(sub: Any) -> None:
    """Add ``ipmj log``, ``video`` and ``replay`` to ``sub`` (what ``add_subparsers`` returned)."""
    p = sub.add_parser("log", help="summarise a run log (MCAP)",
                       description="Channels with message counts, duration, status, metadata and "
                                   "attachments of a run log. Exit status 1 if it is incomplete.")
    p.add_argument("file", help="the .mcap run log")
    p.add_argument("--full", action="store_true", help="print metadata values in full")
    p.add_argument("--no-crc", action="store_true", help="do not verify CRCs")
    p.add_argument("--layout", metavar="OUT.json", type=LAYOUT_PATH, default=None,
                   help="also write a Foxglove layout for this log: the 3D scene, plots of its signals, its log lines")
    p.set_defaults(func=cmd_log)

    p = sub.add_parser("video", help="render a logged run to an mp4 (offscreen MuJoCo)",
                       description="Replays the logged positions in the logged model and renders "
                                   "them from the camera that follows the cart (MUJOCO_GL=egl by default; "
                                   "if that cannot render here, the error names the settings that can).")
    p.add_argument("file", help="the .mcap run log")
    p.add_argument("-o", "--output", type=MP4_PATH, required=True, help="the .mp4 to write")
    p.add_argument("--fps", type=FPS, default=30.0,
                   help=f"frames per second, {FPS.minimum:g} to {FPS.maximum:g} (default 30)")
    p.add_argument("--width", type=PIXELS, default=640,
                   help=f"pixels, even, {PIXELS.minimum} to {PIXELS.maximum} (default 640)")
    p.add_argument("--height", type=PIXELS, default=480,
                   help=f"pixels, even, {PIXELS.minimum} to {PIXELS.maximum} (default 480)")
    p.add_argument("--camera", default="follow", help="MJCF camera (default: follow, tracks the cart)")
    p.add_argument("--no-overlay", action="store_true", help="no text overlay")
    p.add_argument("--no-antialias", action="store_true", help="no multisampling (about 3x faster)")
    p.add_argument("--allow-incomplete", action="store_true",
                   help="render the complete ticks of a truncated log")
    p.add_argument("--json", action="store_true", help="print what was written as JSON")
    p.set_defaults(func=cmd_video)

    p = sub.add_parser("replay", help="re-simulate a logged run and compare with the log",
                       description="Rebuilds the plant from the log's model attachment and the "
                                   "run from its metadata, runs it again, and reports the largest "
                                   "difference from the logged run: every array, the times, the internals, "
                                   "the end time, the final state, the status and the reason (exit status 1 "
                                   "if any). A plug-in module the log names runs only with --controller.")
    p.add_argument("file", help="the .mcap run log (from ipmj run or ipmj reproduce)")
    p.add_argument("--controller", metavar="SPEC", default=None,
                   help="the log's plug-in spec (module.path:NAME), if you trust it: replay imports a plug-in "
                        "module only when named here, equal to the log's (the built-in families and installed, "
                        "registered names need none)")
    p.set_defaults(func=cmd_replay)
