"""MuJoCo's process-wide control callback, shared by every run in the process.

``mujoco.set_mjcb_control`` is process-wide: ``control_callback`` installs one dispatcher that
routes each call to the handler of that ``MjData`` (calls for any other ``MjData`` go to the
callback that was there before), and restores the previous callback on every exit path. A
handler that ignores other ``MjData`` itself may be installed directly, without the
dispatcher, while it is alone: as a Python callable, or as a native function pointer that
does the same thing (the native engine, ``ipmj.loop.native.engine``), which MuJoCo then calls
without entering Python.

Installing and removing handlers holds one process-wide lock, so that threads entering and
leaving ``control_callback`` at once cannot lose a handler or restore the wrong callback.
A callback replaced from outside (``mujoco.set_mjcb_control`` in a controller) is not seen
here: the run itself counts its ticks (``ipmj.loop.simulation``).
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator
from typing import Any

import mujoco

__all__ = ["control_callback"]

# id(data) -> (data, Python handler, what to install directly while it is alone or None)
_handlers: dict[int, tuple[mujoco.MjData, Callable, Any]] = {}
_previous: list[Callable | None] = []
#: Held while the registry (``_handlers``, ``_previous``) and MuJoCo's callback change.
_lock = threading.RLock()


def _dispatch(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    entry = _handlers.get(id(data))
    if entry is not None and entry[0] is data:
        entry[1](model, data)
    elif _previous and _previous[0] is not None:
        _previous[0](model, data)


def _install() -> None:
    """The dispatcher, or the only handler itself where it may go in directly."""
    if len(_handlers) == 1 and _previous[0] is None:
        (_, _, direct), = _handlers.values()
        if direct is not None:
            mujoco.set_mjcb_control(direct)
            return
    mujoco.set_mjcb_control(_dispatch)


@contextlib.contextmanager
def control_callback(
    data: mujoco.MjData,
    handler: Callable[[mujoco.MjModel, mujoco.MjData], None],
    *,
    handler_checks_data: bool = False,
    native: Any = None,
) -> Iterator[None]:
    """Route MuJoCo's control callback for ``data`` to ``handler`` inside the ``with`` block.

    The callback that was installed before is restored when the last handler leaves, on
    every exit path; calls for other ``MjData`` go to it meanwhile. Compiling a model while
    a callback is installed fails in MuJoCo, so build models before entering.

    Args:
        handler_checks_data: the handler itself ignores calls for any other ``MjData``. Then,
            while it is the only handler and there was no callback before, it is installed
            directly, without the dispatcher (one Python call less on every callback).
        native: a native function pointer (what ``mujoco.set_mjcb_control`` accepts, e.g. a
            ``ctypes`` function) doing exactly what ``handler`` does and ignoring other
            ``MjData``; installed instead of ``handler`` whenever that would go in directly.
    """
    key = id(data)
    direct = native if native is not None else (handler if handler_checks_data else None)
    with _lock:
        if key in _handlers:
            raise RuntimeError("a control handler is already installed for this MjData")
        if not _handlers:
            _previous[:] = [mujoco.get_mjcb_control()]
        _handlers[key] = (data, handler, direct)
        try:
            _install()
        except BaseException:
            _remove(key)
            raise
    try:
        yield
    finally:
        with _lock:
            _remove(key)


def _remove(key: int) -> None:
    """Drop the handler of ``key`` and install what remains (the previous callback when
    none does); called with ``_lock`` held."""
    del _handlers[key]
    if not _handlers:
        mujoco.set_mjcb_control(_previous[0] if _previous else None)
        _previous.clear()
    else:
        _install()
