"""No OpenGL in a process that does not render (issue 32): every entry point that simulates,
each in a fresh interpreter with ``MUJOCO_GL`` unset, loads no OpenGL, EGL, OSMesa or LLVM
library (``/proc/self/maps``), worker processes included; the first rendered frame loads the
backend. PyTorch's own LLVM (triton) crashes beside Mesa's, so this is what lets a learning
library train on ipmj's environments. Linux only (``/proc``)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import ipmj

ROOT = Path(ipmj.__file__).resolve().parent.parent

pytestmark = pytest.mark.skipif(not Path("/proc/self/maps").is_file(), reason="needs Linux's /proc")

#: File-name stems of the libraries a rendering backend brings in.
GL_LIBRARIES = ("libEGL", "libGL", "libOpenGL", "libOSMesa", "libLLVM")


def gl_libraries(maps: str) -> list[str]:
    """The OpenGL, EGL, OSMesa and LLVM libraries mapped in a process (its ``/proc/PID/maps``)."""
    names = {line.split()[-1].rsplit("/", 1)[-1] for line in maps.splitlines() if ".so" in line}
    return sorted(n for n in names if n.startswith(GL_LIBRARIES))


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    env["PYTHONPATH"] = str(ROOT)
    env.pop("IPMJ_TUNED_GAINS", None)
    return env


# Appended to the code a fresh interpreter runs: its own maps, copied to the file MAPS_TO names.
_REPORT = """
import os as _os, shutil as _shutil
_shutil.copyfile('/proc/self/maps', _os.environ['MAPS_TO'])
"""


def _maps_after(code: str, tmp_path: Path) -> str:
    maps = tmp_path / "maps.txt"
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(code) + _REPORT], env={**_env(), "MAPS_TO": str(maps)},
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return maps.read_text()


def test_the_check_sees_a_backend_when_one_is_loaded(tmp_path):
    # The check itself: mujoco imported under MUJOCO_GL=egl maps libEGL (where Mesa is installed).
    maps = _maps_after("import os; os.environ['MUJOCO_GL'] = 'egl'\ntry:\n    import mujoco\nexcept Exception:\n    pass",
                       tmp_path)
    from ipmj.output import render

    if render.gl_available()[0]:
        assert any(n.startswith("libEGL") for n in gl_libraries(maps)), gl_libraries(maps)


IN_PROCESS = {
    "plant": "import ipmj; ipmj.CartPolePlant(ipmj.TABLE_I, configuration='upright')",
    "simulate": """
        import ipmj
        plant = ipmj.CartPolePlant(ipmj.TABLE_I, configuration='upright')
        c = ipmj.build_controller('lqr', {'family': 'lqr', 'Q_diag': [1, 9, 230, 180], 'R': 1.5},
                                  task_name='balance', configuration='upright')
        ipmj.simulate(plant, c, reference=ipmj.Step(0.3), duration=0.2)
        """,
    "run_scenario": "import ipmj; ipmj.run_scenario(ipmj.Scenario(controller='hybrid', task='balance', duration=0.2))",
    "gymnasium": """
        import gymnasium, ipmj.envs
        env = gymnasium.make('ipmj/CartPoleBalance-v0'); env.reset(seed=0); env.step(env.action_space.sample())
        """,
    "gymnasium_vector": """
        import gymnasium, ipmj.envs
        env = gymnasium.make_vec('ipmj/CartPolePosition-v0', num_envs=3); env.reset(seed=0)
        env.step(env.action_space.sample())
        """,
    "dm_control": "import ipmj.envs; env = ipmj.envs.dm_env(task='balance', seed=0); env.reset(); env.step([0.5])",
}


@pytest.mark.parametrize("entry", list(IN_PROCESS))
def test_simulating_loads_no_gl(entry, tmp_path):
    maps = _maps_after(IN_PROCESS[entry], tmp_path)
    assert "libmujoco" in maps  # it did load MuJoCo
    assert gl_libraries(maps) == []


def _descendants(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    kids = [int(p) for p in out.split()]
    return kids + [g for k in kids for g in _descendants(k)]


def _watch(argv: list[str], tmp_path: Path, workers: bool) -> tuple[dict[int, list[str]], set[int]]:
    """Run ``ipmj argv`` in a fresh interpreter that reports its own maps at the end; while it
    runs, read its worker processes' maps. Returns the GL libraries per process and the worker
    pids seen with MuJoCo loaded."""
    code = f"import sys\nfrom ipmj.cli import main\nrc = main({argv!r})\n{_REPORT}\nsys.exit(rc)\n"
    own = tmp_path / "maps.txt"
    p = subprocess.Popen([sys.executable, "-c", code], env={**_env(), "MAPS_TO": str(own)}, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)
    found: dict[int, list[str]] = {}
    with_mujoco: set[int] = set()
    deadline = time.monotonic() + 300
    while p.poll() is None and time.monotonic() < deadline:
        for pid in _descendants(p.pid) if workers else ():
            try:
                maps = Path(f"/proc/{pid}/maps").read_text()
            except OSError:
                continue
            found[pid] = sorted(set(found.get(pid, [])) | set(gl_libraries(maps)))
            if "libmujoco" in maps:
                with_mujoco.add(pid)
        time.sleep(0.05)
    _, stderr = p.communicate(timeout=60)
    assert p.returncode == 0, stderr[-2000:]
    found[p.pid] = gl_libraries(own.read_text())
    return found, with_mujoco


def test_ipmj_run_loads_no_gl(tmp_path):
    found, _ = _watch(["run", "--controller", "lqr", "--configuration", "hanging", "--task", "position",
                       "--duration", "1", "--out", str(tmp_path / "run")], tmp_path, workers=False)
    assert found == {pid: [] for pid in found}


COMMANDS = {
    "tune": ["tune", "--controllers", "pid", "--configurations", "hanging", "--tasks", "velocity", "--budget", "40",
             "--horizon", "1", "--jobs", "2", "--out", "{tmp}/gains.json"],
    "sweep": ["sweep", "--controller", "lqr", "--task", "balance", "--configuration", "upright",
              "--axis", "M=0.8:1.2:6", "--duration", "2", "--jobs", "2", "--out", "{tmp}/sweep", "--no-progress"],
    "reproduce": ["reproduce", "--quick", "--tables", "VI", "--jobs", "2", "--logs", "none", "--out",
                  "{tmp}/reproduction", "--no-progress"],
}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_commands_and_their_workers_load_no_gl(command, tmp_path):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in COMMANDS[command]]
    found, with_mujoco = _watch(argv, tmp_path, workers=True)
    assert with_mujoco, "no worker was seen with MuJoCo loaded: the check saw nothing"
    assert found == {pid: [] for pid in found}
