"""Files written whole: every output of ipmj goes to a temporary name in its own folder and is
renamed into place only once it is complete.

A rename within one folder is atomic on POSIX and Windows (``os.replace``): a reader, a second
writer or an interrupted run sees either the old file, or the new one whole, never a part.
The temporary name, ``.NAME.HOST-PID-TAG.partial``, starts with ``.`` and ends in ``.partial``,
so an interrupted writer that could not clean up (SIGKILL, power loss) leaves a file that no
ipmj command mistakes for output, and ``remove_partials`` sweeps such files. It names the
writer's machine (``HOST``, the host name with every character but ``A-Za-z0-9-`` made a
``-``) and process: in a folder shared by the nodes of a cluster, a clean-up removes only its
own machine's temporaries whose process is gone, never another node's live writer's. A name
without a host (``.NAME.PID-TAG.partial``, an older ipmj's) is taken as this machine's.

A set of files that belong together (a reproduction's report and the files it links) is written
whole the same way: into a staging folder ``.staging.HOST-PID-TAG.partial`` inside the target
folder, swapped in entry by entry once all of it is finished (``staged_folder``).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import shutil
import signal
import socket
import threading
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import IO, Any

__all__ = ["signals_held", "atomic_path", "atomic_open", "write_text", "write_bytes", "write_json", "remove_partials",
           "staged_folder", "PARTIAL_SUFFIX", "PARTIAL_NAME", "host_tag"]

#: Suffix of the temporary files (``.<name>.<host>-<pid>-<tag>.partial``).
PARTIAL_SUFFIX = ".partial"
#: A temporary's name: ``name`` (the file it becomes), ``host`` (None in an older ipmj's name,
#: ``.<name>.<pid>-<tag>.partial``), ``pid`` and ``tag``. The host has no ``.``, the pid and
#: the tag no ``-``: the last two ``-`` fields are the pid and the tag, whatever the host.
PARTIAL_NAME = re.compile(r"^\.(?P<name>.+)\.(?:(?P<host>[A-Za-z0-9-]+)-)?(?P<pid>\d+)-(?P<tag>[0-9a-f]+)\.partial$")


def host_tag() -> str:
    """This machine in a temporary's name: its host name with every character but
    ``A-Za-z0-9-`` made a ``-`` (at most 63 of them; ``host`` if none is left)."""
    return re.sub(r"[^A-Za-z0-9-]+", "-", socket.gethostname()).strip("-")[:63].strip("-") or "host"


def _writer_tag() -> str:
    # Unique per writer: two processes (on one machine or two) never share a temporary.
    return f"{host_tag()}-{os.getpid()}-{secrets.token_hex(4)}{PARTIAL_SUFFIX}"


def _temporary_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.{_writer_tag()}")


def _stale(path: Path) -> bool:
    """Whether ``path`` is a temporary of a writer that is gone: its name is of ipmj's form,
    it names this machine (or no machine: an older ipmj's) and its process no longer exists
    here. Another machine's temporary is never stale here: its process cannot be checked."""
    m = PARTIAL_NAME.match(path.name)
    if m is None or (m["host"] is not None and m["host"] != host_tag()):
        return False
    return not _writer_alive(int(m["pid"]))


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside ``path``; renamed onto ``path`` when the block ends normally.

    Write the file at the yielded path (any library that takes a file name: matplotlib,
    imageio...). On an exception, KeyboardInterrupt and SystemExit included, the temporary
    file is removed and ``path`` is left as it was (absent, or its old content).

    Raises:
        OSError: the folder does not exist or is not writable, or the rename failed.
    """
    target = Path(path)
    tmp = _temporary_name(target)
    try:
        yield tmp
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **kwargs: Any) -> Iterator[IO]:
    """``open`` for writing, whole or not at all: the file is flushed, synced and renamed onto
    ``path`` when the block ends normally (``mode`` is ``"w"`` or ``"wb"``)."""
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    with atomic_path(path) as tmp:
        with open(tmp, mode, **kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` whole (see ``atomic_open``); returns the path."""
    with atomic_open(path, "wb") as f:
        f.write(data)
    return Path(path)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` whole; returns the path."""
    return write_bytes(path, text.encode("utf-8"))


def write_json(path: str | os.PathLike, data: Any, *, indent: int | None = 2) -> Path:
    """Write ``data`` as JSON (strict: NaN and infinities are refused) to ``path`` whole."""
    text = json.dumps(data, indent=indent, allow_nan=False)
    return write_text(path, text + "\n")


def _writer_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    return True


def remove_partials(folder: str | os.PathLike) -> list[Path]:
    """Delete the temporary files that interrupted writers left in ``folder`` (and below it).

    Only names of the form ``.<name>.<host>-<pid>-<tag>.partial`` of this machine whose writer
    process no longer exists are touched, so a writer still at work in the same folder keeps
    its file, on this machine or another sharing the folder (``.<name>.<pid>-<tag>.partial``,
    an older ipmj's, counts as this machine's). Returns the removed paths.
    """
    removed: list[Path] = []
    root = Path(folder)
    if not root.is_dir():
        return removed
    for p in root.rglob(f".*{PARTIAL_SUFFIX}"):
        if not p.is_file() or not _stale(p):
            continue
        with contextlib.suppress(OSError):
            p.unlink()
            removed.append(p)
    return removed


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM wait (noted, not lost) until the block ends: a swap of many entries is
    not cut in half by a Ctrl-C, nor a worker's start-up data by a parent that dies writing it;
    the signal acts, through its own handler, once the block is done."""
    if threading.current_thread() is not threading.main_thread():
        yield  # Python runs signal handlers in the main thread only: nothing interrupts this one
        return
    pending: list[int] = []
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    # A handler, not a signal mask: the kernel would hand a masked signal to another thread.
    held = [s for s, h in saved.items() if h not in (None, signal.SIG_IGN)]
    for s in held:
        signal.signal(s, lambda signum, frame: pending.append(signum))
    try:
        yield
    finally:
        for s in held:
            signal.signal(s, saved[s])
        if pending:
            signal.raise_signal(pending[0])


def _sweep_stagings(root: Path) -> None:
    # What a killed ``staged_folder`` left: its staging folder, or the old entries it was removing.
    for p in root.glob(f".*{PARTIAL_SUFFIX}"):
        if p.is_dir() and not p.is_symlink() and _stale(p):
            shutil.rmtree(p, ignore_errors=True)


@contextlib.contextmanager
def staged_folder(folder: str | os.PathLike, entries: Collection[str], *, last: str | None = None) -> Iterator[Path]:
    """An empty staging folder inside ``folder`` (made if missing) to write a set of outputs
    into; when the block ends normally, the staging's entries replace ``folder``'s.

    Only the names in ``entries`` (files or folders directly in ``folder``) are touched:
    each is replaced by the staging's entry of that name, or removed if the staging has none;
    anything else in ``folder`` stays. A file is replaced by one ``os.replace`` (never absent);
    a folder is first moved aside. ``last`` (one of ``entries``, e.g. the report that links the
    others) is removed before every other entry is swapped and put in place after them, so that
    a ``last`` present always matches the entries beside it. SIGINT and SIGTERM wait for the
    swap to finish.

    On an exception (KeyboardInterrupt included) the staging folder is removed and ``folder``
    is left as it was. A killed writer leaves ``.staging.HOST-PID-TAG.partial`` (or
    ``.replaced.HOST-PID-TAG.partial``), which the next ``staged_folder`` on ``folder`` on that
    machine removes once that process is gone.

    Raises:
        ValueError: the block wrote an entry that is not in ``entries`` (nothing is swapped).
        OSError: ``folder`` cannot be made or written.
    """
    root = Path(folder)
    entries = list(dict.fromkeys(entries))
    if last is not None and last not in entries:
        raise ValueError(f"last must be one of entries {entries}, got {last!r}")
    root.mkdir(parents=True, exist_ok=True)
    _sweep_stagings(root)
    tag = _writer_tag()
    stage = root / f".staging.{tag}"
    stage.mkdir()
    try:
        yield stage
        unknown = sorted(set(os.listdir(stage)) - set(entries))
        if unknown:
            raise ValueError(f"staged entries {unknown} are not among the entries to replace {entries}")
        with signals_held():
            _swap(stage, root, root / f".replaced.{tag}", entries, last)
    except BaseException:
        with signals_held():
            shutil.rmtree(stage, ignore_errors=True)
        raise


def _swap(stage: Path, root: Path, trash: Path, entries: list[str], last: str | None) -> None:
    trash.mkdir()
    if last is not None and os.path.lexists(root / last):
        os.replace(root / last, trash / last)
    for name in [e for e in entries if e != last] + ([last] if last is not None else []):
        new, old = stage / name, root / name
        new_is_file = os.path.lexists(new) and not new.is_dir()
        if os.path.lexists(old) and not (new_is_file and not old.is_dir()):
            os.replace(old, trash / name)  # a folder (or a file giving way to one): aside first
        if os.path.lexists(new):
            os.replace(new, old)
    shutil.rmtree(trash, ignore_errors=True)
    stage.rmdir()
