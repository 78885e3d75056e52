"""Files written whole: every output of ipmj goes to a temporary name in its own folder and is
renamed into place only once it is complete.

A rename within one folder is atomic on POSIX and Windows (``os.replace``): a reader, a second
writer or an interrupted run sees either the old file, or the new one whole, never a part.
The temporary name starts with ``.`` and ends in ``.partial``, so an interrupted writer that
could not clean up (SIGKILL, power loss) leaves a file that no ipmj command mistakes for
output, and ``remove_partials`` sweeps such files.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

__all__ = ["atomic_path", "atomic_open", "write_text", "write_bytes", "write_json", "remove_partials",
           "PARTIAL_SUFFIX"]

#: Suffix of the temporary files (``.<name>.<random>.partial``).
PARTIAL_SUFFIX = ".partial"


def _temporary_name(path: Path) -> Path:
    # Unique per writer: two processes writing the same file never share a temporary.
    return path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}{PARTIAL_SUFFIX}")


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

    Only names of the form ``.<name>.<pid>-<tag>.partial`` whose writer process no longer
    exists are touched, so a writer still at work in the same folder keeps its file.
    Returns the removed paths.
    """
    removed: list[Path] = []
    root = Path(folder)
    if not root.is_dir():
        return removed
    for p in root.rglob(f".*{PARTIAL_SUFFIX}"):
        tag = p.name[: -len(PARTIAL_SUFFIX)].rsplit(".", 1)[-1]
        pid_text = tag.split("-", 1)[0]
        if not (p.is_file() and pid_text.isdigit()) or _writer_alive(int(pid_text)):
            continue
        with contextlib.suppress(OSError):
            p.unlink()
            removed.append(p)
    return removed
