"""The ``ipmj`` command: its argparse tree and ``main``.

Each sub-command lives in a module of this package with a ``register(subparsers)`` function;
the commands parse nothing themselves. A bad option exits with status 2 and a one-line
message; every other way a command can end is in ``ipmj.cli.faults``. Only ``video`` and
``reproduce --videos`` load an OpenGL backend (``ipmj.cli.gl``).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from ipmj.cli import assess, bound, faults, gl, identify, logs, reproduce, run, sweep, tune
from ipmj import settings as job_settings
from ipmj.cli.options import OneLineParser, job_settings_of

__all__ = ["OneLineParser", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The parser of every sub-command; each sets ``func``, the command to call with the options."""
    parser = OneLineParser(prog="ipmj", description="MuJoCo cart-pole testbed")
    sub = parser.add_subparsers(dest="command", required=True)
    for module in (assess, run, tune, logs, reproduce, sweep, bound, identify):
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ipmj`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    prog = f"ipmj {command}" if command in _COMMANDS else "ipmj"
    state: dict[str, argparse.Namespace] = {}

    def run() -> int:
        if rendering:  # before the parser imports mujoco: a bad MUJOCO_GL breaks that import
            gl.check_rendering()
        args = build_parser().parse_args(argv)
        args.argv = argv
        state["args"] = args
        with job_settings.use(job_settings_of(args)):  # the job's settings, one value for every worker
            return args.func(args)

    def output_folders() -> list[str]:
        args = state.get("args")
        return [args.out] if args is not None and args.command in ("reproduce", "sweep") else []

    rendering = gl.renders(argv)
    with gl.gl_off(not rendering), faults.notes_as_lines(prog):
        return faults.run_command(prog, run, sweep=output_folders)


_COMMANDS = ("assess", "run", "tune", "log", "video", "replay", "reproduce", "sweep", "bound", "identify", "excite")
