"""OpenGL only where it is needed (issue 11): every command but ``video`` and ``reproduce
--videos`` works whatever ``MUJOCO_GL`` says; ``video`` under an unusable one names the
settings that render here. (``reproduce`` under ``MUJOCO_GL=bogus``, workers included, is
``tests/test_cli_faults.py``'s SIGINT test.)"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import mujoco
import pytest

import ipmj
from ipmj.output import render
from ipmj.cli import gl

ROOT = Path(ipmj.__file__).resolve().parent.parent


def _ipmj(*args: str, gl_setting: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": gl_setting}
    env.pop("DISPLAY", None)
    return subprocess.run([sys.executable, "-m", "ipmj.cli", *args], env=env, capture_output=True, text=True,
                          timeout=300)


def test_which_command_lines_render():
    assert gl.renders(["video", "a.mcap", "-o", "a.mp4"])
    assert gl.renders(["reproduce", "--quick", "--videos"]) and gl.renders(["reproduce", "--vid"])
    assert not gl.renders(["reproduce", "--quick"]) and not gl.renders(["run", "--videos"])
    assert not gl.renders(["video", "--help"]) and not gl.renders([]) and not gl.renders(["reproduce", "--"])


def test_gl_off_holds_for_the_block_only(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    monkeypatch.delitem(sys.modules, "mujoco")  # as in a fresh process
    with gl.gl_off():
        assert os.environ["MUJOCO_GL"] == "disable"
    assert os.environ["MUJOCO_GL"] == "osmesa"
    with gl.gl_off(False):
        assert os.environ["MUJOCO_GL"] == "osmesa"


@pytest.mark.parametrize("setting", ["osmesa", "bogus", "glfw"])
def test_run_log_and_replay_work_whatever_mujoco_gl_says(setting, tmp_path):
    done = _ipmj("run", "--controller", "pid", "--gains", "paper", "--duration", "0.2", "--out", str(tmp_path),
                 gl_setting=setting)
    assert done.returncode == 0 and done.stderr == "", done.stderr
    (logged,) = tmp_path.glob("*.mcap")
    if setting == "bogus":  # one setting is enough for the other two commands
        for args in (["log", str(logged)], ["replay", str(logged)]):
            done = _ipmj(*args, gl_setting=setting)
            assert done.returncode == 0 and done.stderr == "", (args, done.stderr)


def test_video_under_an_unusable_setting_names_those_that_render(tmp_path):
    done = _ipmj("video", str(tmp_path / "x.mcap"), "-o", str(tmp_path / "x.mp4"), gl_setting="bogus")
    assert done.returncode == 2 and done.stdout == "" and done.stderr.count("\n") == 1, done.stderr
    assert done.stderr.startswith("ipmj video: error: cannot render with MUJOCO_GL=bogus (RuntimeError: invalid value")
    # This process renders with the MUJOCO_GL it was started with: that one must be named.
    ok, _ = render.gl_available()
    here = os.environ.get("MUJOCO_GL")
    if ok and here in gl.BACKENDS:
        assert "settings that render here: " in done.stderr and f"MUJOCO_GL={here}" in done.stderr
    elif not ok:
        assert "MUJOCO_GL=" in done.stderr.split(";", 1)[1]  # names some other, or says none does
    assert list(tmp_path.iterdir()) == []


def test_rendering_after_gl_was_disabled_loads_the_backend_then():
    # Under MUJOCO_GL=disable mujoco's Renderer has no context class; ipmj's first frame
    # loads the backend it chooses (egl here) and renders all the same, in a fresh process.
    code = ("import os; os.environ['MUJOCO_GL'] = 'disable'; import mujoco; "
            "from mujoco.rendering.classic import gl_context; assert not hasattr(gl_context, 'GLContext'); "
            "from ipmj.output import render; print(render.backend(), render.gl_available())")
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    name, verdict = done.stdout.strip().split(" ", 1)
    assert name == "egl"
    # As in this process (where mujoco chose its backend from MUJOCO_GL): a frame, or where this
    # machine has no EGL the same clean error.
    assert verdict.startswith(f"({render.gl_available()[0]}, ")
