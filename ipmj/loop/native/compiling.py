"""Numba compilation of the native engine, cached on disk once per version of its sources.

numba's own cache (``cache=True``) is keyed by the defining file of each function only: a
compiled callback would survive an edit of a law it calls from another module. So every
compiled function of this package (and of ``ipmj.mpc``, whose compiled step it calls) is cached
under a directory named after a hash of both packages' sources and numba's version
(``cache_directory``): any edit compiles afresh.

The cache lives under ``NUMBA_CACHE_DIR`` if set, else in this package's ``__pycache__`` if it
is writable, else in ``~/.cache/ipmj``.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
from collections.abc import Callable, Iterator
from pathlib import Path

import numba

__all__ = ["cache_directory", "njit", "cached", "OPTIONS"]

_PACKAGE = Path(__file__).resolve().parent
#: The packages whose compiled functions are cached here (their sources make the hash): the
#: native engine, and the plug-ins that compile their steps with ``njit``.
_SOURCES = (_PACKAGE, *(_PACKAGE.parents[1] / name for name in ("mpc", "trajectory", "swingup")))


@functools.lru_cache(maxsize=1)
def source_hash() -> str:
    """16 hex digits over numba's version and every ``*.py`` file of ``_SOURCES``."""
    h = hashlib.sha256(numba.__version__.encode())
    for folder in _SOURCES:
        for path in sorted(folder.glob("*.py")):
            h.update(f"{folder.name}/{path.name}".encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(folder, os.W_OK)


@functools.lru_cache(maxsize=1)
def cache_directory() -> Path:
    """Where the compiled functions of this version of the sources are kept."""
    env = os.environ.get("NUMBA_CACHE_DIR")
    root = Path(env) if env else _PACKAGE / "__pycache__"
    if not env and not _writable(root):
        root = Path.home() / ".cache" / "ipmj"
    return root / f"ipmj-native-{source_hash()}"


@contextlib.contextmanager
def cached() -> Iterator[None]:
    """numba's cache locator is chosen when a function is decorated: point it here meanwhile."""
    previous = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = str(cache_directory())
    try:
        yield
    finally:
        numba.config.CACHE_DIR = previous


#: The options of every compiled function of ipmj.loop.native (the callback's too):
#: - no fastmath: no contraction into fused multiply-adds, no reassociation, so every
#:   operation rounds like Python's float arithmetic (the bit-for-bit claim rests on it);
#: - the numpy error model: a division never raises (none of the laws divides by zero);
#: - no reference counting (no NRT): nothing here allocates, and the callback's arrays are
#:   views of memory it does not own; one setting for every caller, so that each cached
#:   function has one meaning;
#: - forced inlining into the callback: one function, no calls, at MuJoCo's every call.
OPTIONS = {"fastmath": False, "error_model": "numpy", "_nrt": False, "forceinline": True}


def njit(fn: Callable) -> Callable:
    """``numba.njit(cache=True, **OPTIONS)`` under ``cache_directory()``."""
    with cached():
        return numba.njit(cache=True, **OPTIONS)(fn)
