"""Option types and checks shared by the sub-commands of ``ipmj`` (and the table scripts).

An option type is an argparse ``type=``: it returns the value or raises
``argparse.ArgumentTypeError`` with a one-line message, which argparse prints before exiting
with status 2. A user error found after parsing is a ``CliError``: ``main`` prints it as one
line and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["CliError", "int_at_least", "nonnegative_int", "positive_int", "positive_float", "even_pixels",
           "output_folder", "write_json"]


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


def int_at_least(minimum: int, what: str) -> Callable[[str], int]:
    """An option type: an integer >= ``minimum`` (``what`` names the kind in the message)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = minimum - 1
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be a {what} integer, got {text!r}")
        return value

    return parse


#: An option type: an integer >= 0.
nonnegative_int = int_at_least(0, "non-negative")
#: An option type: an integer >= 1.
positive_int = int_at_least(1, "positive")


def positive_float(text: str) -> float:
    """An option type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def even_pixels(text: str) -> int:
    """An option type: a positive even number of pixels (H.264 needs even frame sizes)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v <= 0 or v % 2:
        raise argparse.ArgumentTypeError(f"must be a positive even number of pixels (H.264), got {v}")
    return v


def output_folder(path: str | os.PathLike) -> Path:
    """``path`` as a folder to write into, made if missing; ``CliError`` if it cannot be written."""
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if not os.access(folder, os.W_OK):
            raise OSError("not writable")
    except OSError as exc:
        raise CliError(f"cannot write to {folder}: {exc}") from None
    return folder


def write_json(path: str | os.PathLike, data: Any) -> None:
    """Write ``data`` as indented JSON, making the folder if missing."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2) + "\n")
