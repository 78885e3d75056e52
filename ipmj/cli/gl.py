"""OpenGL only where it is needed: which ``ipmj`` commands render, and which ``MUJOCO_GL``
settings render here.

``import mujoco`` loads the OpenGL backend that ``MUJOCO_GL`` names (and fails if that backend
is missing or the value is not one mujoco knows), although only rendering uses it (ipmj's own
frames load theirs at the first frame: ``ipmj.output.render``). So every
command but ``video`` and ``reproduce --videos`` runs with ``MUJOCO_GL=disable`` in force
when mujoco is first imported (``gl_off``; its worker processes inherit it), and works
whatever ``MUJOCO_GL`` says. The rendering commands first try the setting in a child process
(a GL driver can crash or hang a process) and, if it cannot render, name the settings that can
(``check_rendering``).
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from collections.abc import Iterator, Sequence

from ipmj.cli.options import CliError, one_line

__all__ = ["BACKENDS", "renders", "gl_off", "probe", "working_settings", "check_rendering"]

@contextlib.contextmanager
def _environment_variable(name: str, value: str) -> Iterator[None]:
    """``os.environ[name] = value`` within the block (mujoco reads ``MUJOCO_GL`` there, and the
    worker processes started in it inherit it); afterwards its earlier value, or unset."""
    saved = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = saved


#: The offscreen backends mujoco offers on Linux, tried in this order.
BACKENDS = ("egl", "osmesa", "glfw")
#: The value mujoco and dm_control read as "load no OpenGL backend".
_OFF = "disable"
#: Seconds a probe may take (an import of mujoco and one 16x16 frame take about one).
PROBE_TIMEOUT = 60.0

# ipmj's own first frame (ipmj.output.render: the backend MUJOCO_GL names, else egl).
_PROBE = """
import mujoco
from ipmj.output.render import gl_available
ok, why = gl_available()
if not ok:
    raise SystemExit(why)
print("rendered")
"""


def renders(argv: Sequence[str]) -> bool:
    """Whether the ``ipmj`` command line ``argv`` renders: ``video``, or ``reproduce`` with
    ``--videos`` (or an abbreviation argparse takes for it: ``--v``, ``--vid``...); asking for
    ``--help`` renders nothing."""
    if any(a in ("-h", "--help") for a in argv):
        return False
    command = next((a for a in argv if not a.startswith("-")), None)
    if command == "video":
        return True
    return command == "reproduce" and any(len(a) >= 3 and "--videos".startswith(a.split("=")[0]) for a in argv)


@contextlib.contextmanager
def gl_off(off: bool = True) -> Iterator[None]:
    """Within the block, mujoco (if first imported in it) and worker processes started in it
    load no OpenGL backend. Nothing changes if ``off`` is False or mujoco is already imported
    (its backend is chosen once per process). ``MUJOCO_GL`` is restored afterwards."""
    if not off or "mujoco" in sys.modules:
        yield
        return
    with _environment_variable("MUJOCO_GL", _OFF):
        yield


def probe(setting: str | None, *, timeout: float = PROBE_TIMEOUT) -> tuple[bool, str]:
    """Whether mujoco renders a frame with ``MUJOCO_GL=setting`` (None: as the environment
    says), tried in a child process: ``(True, "")`` or ``(False, why)`` in one line."""
    env = dict(os.environ)
    if setting is not None:
        env["MUJOCO_GL"] = setting
        env.pop("PYOPENGL_PLATFORM", None)  # mujoco sets it to match the backend
    try:
        done = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        return False, f"no frame within {timeout:g} s"
    except OSError as exc:
        return False, f"cannot start {sys.executable}: {exc.strerror or exc}"
    if done.returncode == 0 and "rendered" in done.stdout:
        return True, ""
    lines = [ln.strip() for ln in done.stderr.splitlines() if ln.strip()]
    why = lines[-1] if lines else f"exit status {done.returncode}"
    return False, one_line(why)[:200]


def working_settings(*, timeout: float = PROBE_TIMEOUT) -> list[str]:
    """The ``BACKENDS`` that render here (each tried in a child process)."""
    return [b for b in BACKENDS if probe(b, timeout=timeout)[0]]


def check_rendering() -> None:
    """Return if the ``MUJOCO_GL`` in force renders here; else ``CliError`` naming the
    settings that do, or saying that none does and what to install."""
    setting = os.environ.get("MUJOCO_GL", "")
    if "mujoco" in sys.modules:  # its backend is fixed already: try it in this process
        from ipmj.output.render import gl_available

        ok, why = gl_available()
        why = one_line(why)[:200]
    else:
        ok, why = probe(None)
    if ok:
        return
    works = [b for b in BACKENDS if b != setting.strip().lower() and probe(b)[0]]
    if works:
        hint = "settings that render here: " + ", ".join(f"MUJOCO_GL={b}" for b in works)
    else:
        hint = (f"no setting renders here (tried MUJOCO_GL={', '.join(BACKENDS)}): install Mesa's EGL "
                "(libegl1, libgl1-mesa-dri) or OSMesa (libosmesa6)")
    raise CliError(f"cannot render with MUJOCO_GL={setting or '(unset)'} ({why}); {hint}")
