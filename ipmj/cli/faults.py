"""How an ``ipmj`` command ends when something outside it goes wrong: one line, a status, no
traceback, nothing partial.

=================================  ===========  ==============================================
what                               exit status  message (stderr)
=================================  ===========  ==============================================
a user error (``CliError``)        2            ``ipmj CMD: error: ...``
SIGINT (Ctrl-C)                    130          ``ipmj CMD: interrupted``
SIGTERM                            143          ``ipmj CMD: terminated``
an operating-system error          1            ``ipmj CMD: error: <why>: <file>`` (a full disk,
(``OSError``: a full disk, an                   an unwritable or read-only folder, ...)
unwritable folder, ...)
out of memory (``MemoryError``)    1            ``ipmj CMD: error: out of memory (...)``
a worker process died              1            ``ipmj CMD: error: a worker process died
(``ipmj.runs.backends.WorkerLost``)                  (signal SIGKILL); rerun to resume``
stdout closed early (``| head``)   141          none (the shell's status for SIGPIPE)
=================================  ===========  ==============================================

SIGTERM is turned into ``Terminated`` (a ``KeyboardInterrupt``) in the main thread, so that it
unwinds the command exactly like a Ctrl-C: ``with`` blocks close, files being written whole
(``ipmj.files``) are removed, process pools are terminated. After that, the ``.partial`` files
that killed worker processes left in the command's output folders are swept
(``ipmj.files.remove_partials``).
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from ipmj.runs.backends import WorkerLost
from ipmj.cli.options import CliError, one_line
from ipmj.files import PARTIAL_NAME, remove_partials

__all__ = ["Terminated", "EXIT_ERROR", "EXIT_USAGE", "EXIT_INTERRUPTED", "EXIT_TERMINATED",
           "EXIT_BROKEN_PIPE", "signals_as_exceptions", "run_command", "describe_os_error"]

EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 128 + signal.SIGINT
EXIT_TERMINATED = 128 + signal.SIGTERM
EXIT_BROKEN_PIPE = 128 + signal.SIGPIPE

#: ``ipmj.files``' temporary names, ``.<name>.<host>-<pid>-<tag>.partial`` (or an older
#: ipmj's ``.<name>.<pid>-<tag>.partial``): an error names ``<name>``.
_PARTIAL: re.Pattern[str] = PARTIAL_NAME


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread (a ``KeyboardInterrupt``: whatever cleans up after a
    Ctrl-C cleans up after it too)."""


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated()


@contextlib.contextmanager
def signals_as_exceptions() -> Iterator[None]:
    """Within the block SIGTERM raises ``Terminated`` (SIGINT raises ``KeyboardInterrupt`` as
    Python's default does). Only in the main thread; the previous handler comes back after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGTERM)
    if previous is not signal.SIG_IGN:  # a caller that ignores SIGTERM keeps ignoring it
        signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def describe_os_error(exc: OSError) -> str:
    """An ``OSError`` as one line: why, and on which file (the file being written, not its
    temporary name)."""
    why = exc.strerror or str(exc) or type(exc).__name__
    names = []
    for f in (exc.filename, exc.filename2):
        if f is not None:
            path = Path(os.fsdecode(f))
            m = _PARTIAL.match(path.name)
            names.append(str(path.with_name(m["name"]) if m else path))
    return one_line(why + "".join(f": {n}" for n in names))


def _silence_stdout() -> None:
    # As the Python docs advise for SIGPIPE: point stdout at devnull, so that the flush at
    # exit does not fail again (and print "Exception ignored ... BrokenPipeError").
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # not a real file (captured output)
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


@contextlib.contextmanager
def notes_as_lines(prog: str) -> Iterator[None]:
    """Within: a warning of ipmj's own (``ipmj.loop.simulation.PythonEngineFallback``: a controller without a
    compiled twin) prints as one line, ``{prog}: note: ...``, not as Python's two."""
    import warnings

    shown = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        # By name: importing ipmj.loop.simulation here would import mujoco before MUJOCO_GL is checked.
        if category.__name__ == "PythonEngineFallback" and category.__module__ == "ipmj.loop.simulation":
            _say(prog, f"note: {one_line(str(message))}")
        else:
            shown(message, category, filename, lineno, file, line)

    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = shown


def _say(prog: str, text: str) -> None:
    with contextlib.suppress(OSError, ValueError):
        print(f"{prog}: {text}", file=sys.stderr, flush=True)


def run_command(prog: str, command: Callable[[], int | None], *,
                sweep: Callable[[], Iterable[str | os.PathLike]] = tuple) -> int:
    """Run ``command`` and return its exit status, ending every fault as the table above says.

    ``sweep`` gives the folders whose stale ``.partial`` files to remove after a fault.
    """
    with signals_as_exceptions():
        try:
            status = int(command() or 0)
            sys.stdout.flush()  # a closed pipe shows here, not at exit
            return status
        except (KeyboardInterrupt, OSError, MemoryError, CliError, WorkerLost) as exc:  # a bug keeps its traceback
            # A second Ctrl-C while this one is reported would be a traceback: ignore both
            # signals for the few lines left (the pools are gone by now).
            with _signals_ignored():
                status = _report(prog, exc)
                if status != EXIT_USAGE:
                    with contextlib.suppress(OSError):
                        for folder in sweep():
                            remove_partials(folder)
            return status


def _report(prog: str, exc: BaseException) -> int:
    if isinstance(exc, Terminated):
        _say(prog, "terminated")
        return EXIT_TERMINATED
    if isinstance(exc, KeyboardInterrupt):
        _say(prog, "interrupted")
        return EXIT_INTERRUPTED
    if isinstance(exc, BrokenPipeError):
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    if isinstance(exc, CliError):
        _say(prog, f"error: {one_line(str(exc))}")
        return EXIT_USAGE
    if isinstance(exc, WorkerLost):
        _say(prog, f"error: {one_line(str(exc))}")
        return EXIT_ERROR
    if isinstance(exc, MemoryError):  # the machine's, like an OSError: what was written so far is kept
        _say(prog, "error: out of memory (rerun with fewer --jobs, or a shorter --duration)")
        return EXIT_ERROR
    assert isinstance(exc, OSError)
    _say(prog, f"error: {describe_os_error(exc)}")
    return EXIT_ERROR


@contextlib.contextmanager
def _signals_ignored() -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for s in saved:
        signal.signal(s, signal.SIG_IGN)
    try:
        yield
    finally:
        for s, h in saved.items():
            signal.signal(s, h)
