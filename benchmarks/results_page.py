"""A benchmark's results page for the documentation site, written by the benchmark itself.

A measured figure copied by hand into the docs rots: the code changes, the figure stays. So
each script in ``benchmarks/`` takes ``--write-docs [DIR]`` and, with it, writes
``DIR/<script name>.md`` (default ``docs/benchmarks/`` of the repository): what the script
measures (its docstring's first paragraph), the command as it was run, the date, the commit,
the machine, whether it was a ``--quick`` smoke test, and everything it printed. Without the
option nothing is captured or written. In a script::

    results_page.add_option(parser)
    args = parser.parse_args(argv)
    with results_page.recorded(__file__, __doc__, argv, args.write_docs, quick=args.quick):
        return measure(args)

Only the standard library and ``ipmj.files`` here: the benchmarks import it before their own set-up.
"""

from __future__ import annotations

import contextlib
import datetime
import importlib.metadata
import io
import os
import platform
import re
import shlex
import subprocess
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Where ``--write-docs`` without a folder puts the page.
DEFAULT_FOLDER = ROOT / "docs" / "benchmarks"

QUICK_WARNING = ("> **Smoke test, not a measurement.** This page was written by a `--quick` run: every path "
                 "ran once, briefly, so its figures say only that the benchmark works. Do not quote them; "
                 "rerun without `--quick` for the measurement.")


def add_option(parser) -> None:
    """Add ``--write-docs [DIR]`` to a benchmark's argparse ``parser`` (``args.write_docs``:
    the folder, or None when the option is absent)."""
    parser.add_argument("--write-docs", nargs="?", const=str(DEFAULT_FOLDER), default=None, metavar="DIR",
                        help="also write this run's results page, DIR/<script>.md "
                             f"(DIR default {DEFAULT_FOLDER.relative_to(ROOT)}/ of the repository)")


class _Tee:
    """A text stream that writes to ``stream`` and keeps a copy: the run still prints as it goes."""

    def __init__(self, stream, copy: io.StringIO):
        self._stream, self._copy = stream, copy

    def write(self, text: str) -> int:
        self._copy.write(text)
        return self._stream.write(text)

    def flush(self) -> None:
        self._stream.flush()

    def __getattr__(self, name: str):  # fileno, isatty, encoding, ...: the real stream's
        return getattr(self._stream, name)


@contextlib.contextmanager
def recorded(script: str, doc: str | None, argv: Sequence[str] | None, folder: str | os.PathLike | None,
             quick: bool = False) -> Iterator[None]:
    """Tee stdout during the block and, if it ends without an exception, write the page of
    ``script`` (its ``__file__``) into ``folder``; with ``folder`` None, do nothing at all.

    The context (date, commit, machine) is taken when the block starts: it is that of the code
    that ran. ``argv`` is what ``main`` got (None: the command line's).
    """
    if folder is None:
        yield
        return
    name = Path(script).stem
    args = sys.argv[1:] if argv is None else list(argv)
    facts = {"command": command(name, args), "date": utc_now(), "commit": commit(Path(folder)),
             "machine": machine()}
    copy = io.StringIO()
    with contextlib.redirect_stdout(_Tee(sys.stdout, copy)):
        yield
    path = write_page(Path(folder) / f"{name}.md", page(name, doc, facts, quick, copy.getvalue()))
    print(f"results page: {path}", file=sys.stderr)


def command(name: str, args: Sequence[str]) -> str:
    """The command line as a user types it, from the repository's root."""
    return shlex.join(["python", f"benchmarks/{name}.py", *args])


def utc_now() -> str:
    """The date and time in UTC, ISO 8601, to the second."""
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _git(*args: str) -> str | None:
    """``git args`` in the repository: its stdout, or None if git is missing or fails."""
    try:
        proc = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return proc.stdout if proc.returncode == 0 else None


def commit(folder: Path) -> str:
    """The short commit hash, with "+ local changes" if the work tree differs from it; "unknown"
    without git. The pages' own folder is left out: writing one page does not mark the next
    benchmark's run as changed code."""
    head = _git("rev-parse", "--short", "HEAD")
    if head is None:
        return "unknown"
    pathspec = ["--", "."]
    with contextlib.suppress(ValueError):
        pathspec.append(f":(exclude){folder.resolve().relative_to(ROOT).as_posix()}")
    status = _git("status", "--porcelain", *pathspec)
    if status is None:
        return f"{head.strip()} (work tree state unknown)"
    return head.strip() + (" + local changes" if status.strip() else "")


def cpu_model() -> str:
    """The CPU's "model name" from /proc/cpuinfo, or what ``platform`` knows."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine() or "unknown CPU"


def _version(package: str) -> str:
    """An installed package's version, read without importing it."""
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def machine() -> str:
    """One line: CPU model, CPU count, Python, mujoco and numpy versions."""
    return (f"{cpu_model()}, {os.cpu_count()} CPUs; Python {platform.python_version()}, "
            f"mujoco {_version('mujoco')}, numpy {_version('numpy')}")


def first_paragraph(doc: str | None) -> str:
    """The docstring's first paragraph on one line (what the benchmark measures)."""
    paragraph = (doc or "").strip().split("\n\n", 1)[0]
    return " ".join(line.strip() for line in paragraph.splitlines())


def _fence(text: str) -> str:
    """A backtick fence longer than any run of backticks in ``text``."""
    longest = max((len(m) for m in re.findall(r"`+", text)), default=0)
    return "`" * max(3, longest + 1)


def page(name: str, doc: str | None, facts: dict[str, str], quick: bool, output: str) -> str:
    """The page's Markdown."""
    fence = _fence(output)
    lines = [f"# Benchmark: {name}", "", first_paragraph(doc), ""]
    if quick:
        lines += [QUICK_WARNING, ""]
    lines += [f"- Command: `{facts['command']}`",
              f"- Date (UTC): {facts['date']}",
              f"- Commit: {facts['commit']}",
              f"- Machine: {facts['machine']}",
              f"- Mode: {'--quick (smoke test, not a measurement)' if quick else 'full measurement'}",
              "",
              "Written by the benchmark's `--write-docs`; rerun the command to replace it.",
              "",
              "## Output",
              "",
              f"{fence}text",
              output.rstrip("\n"),
              fence,
              ""]
    return "\n".join(lines)


def write_page(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` whole (``ipmj.files.write_text``: a temporary file renamed
    over it), so a reader never sees half a page."""
    from ipmj.files import write_text

    path.parent.mkdir(parents=True, exist_ok=True)
    return write_text(path, text)
