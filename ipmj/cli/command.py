"""The ``ipmj`` command: its argparse tree and ``main``.

Each sub-command lives in a module of this package with a ``register(subparsers)`` function;
the commands parse nothing themselves. A bad option exits with status 2 and a one-line message.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ipmj.cli import assess, logs, reproduce, runs
from ipmj.cli.options import CliError

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The parser of every sub-command; each sets ``func``, the command to call with the options."""
    parser = argparse.ArgumentParser(prog="ipmj", description="MuJoCo cart-pole testbed")
    sub = parser.add_subparsers(dest="command", required=True)
    for module in (assess, runs, logs, reproduce):
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ipmj`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"ipmj {args.command}: error: {exc}", file=sys.stderr)
        return 2
