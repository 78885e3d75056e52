"""Offscreen videos of logged runs (ipmj.output.render) and ``ipmj video``."""

from __future__ import annotations

import os

import imageio.v2 as imageio
import mujoco
import numpy as np
import pytest

from ipmj import log

from ipmj.paper import printed as paper

from ipmj.output import render
from ipmj.cli import main
from ipmj.controllers.lqr import LQRController, lqr_design, reference_gain
from ipmj.plant.equations import linearise
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import CartPolePlant
from ipmj.problem.tasks import Step
from ipmj.loop.simulation import simulate

# Tries a tiny mujoco.Renderer: False only where no OpenGL backend can be created.
GL_OK, GL_WHY = render.gl_available()
needs_gl = pytest.mark.skipif(
    not GL_OK, reason=f"no OpenGL backend (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {GL_WHY}")


def _logged_run(path, duration: float, params=TABLE_I):
    lin = linearise(TABLE_I, "hanging")
    d = lqr_design(lin, paper.LQR_Q_DIAG, paper.LQR_R)
    plant = CartPolePlant(configuration="hanging")
    if params is not TABLE_I:
        plant.set_params(params)
    run = simulate(plant, LQRController(d.K, N=reference_gain(lin, d.K, 2)), reference=Step(0.3),
                   duration=duration, seed=1)
    return log.write(run, path), run


@pytest.fixture(scope="module")
def two_seconds(tmp_path_factory):
    return _logged_run(tmp_path_factory.mktemp("render") / "run.mcap", 2.0)


def _frames(path):
    reader = imageio.get_reader(str(path), "ffmpeg")
    try:
        return reader.get_meta_data(), [f for f in reader]
    finally:
        reader.close()


def test_frame_sampling():
    t = np.arange(2000) * 1e-3
    idx = render.frame_indices(t, 30.0, 1e-3)
    assert len(idx) == 60 and idx[0] == 0
    np.testing.assert_array_equal(idx, [int(np.floor(j / 30 * 1000 + 1e-6)) for j in range(60)])
    assert len(render.frame_indices(t[:1235], 30.0, 1e-3)) == 38  # a run that fell at 1.234 s
    with pytest.raises(ValueError, match="fps"):
        render.frame_indices(t, 0.0, 1e-3)


def test_model_comes_from_the_log(tmp_path):
    path, run = _logged_run(tmp_path / "long.mcap", 0.05, params=TABLE_I.scaled(l=1.5))
    model = render.load_model(log.read(path))
    assert model.geom("rod").size[1] == pytest.approx(TABLE_I.l * 1.5 / 2)
    assert model.geom("bob").pos[2] == pytest.approx(TABLE_I.l * 1.5)


@needs_gl
def test_video_of_two_seconds_at_30_fps(two_seconds, tmp_path):
    path, run = two_seconds
    out = tmp_path / "run.mp4"
    v = render.render_log(path, out, fps=30)
    assert (v.frames, v.width, v.height, v.duration) == (60, 640, 480, 2.0)
    meta, frames = _frames(out)
    assert len(frames) == 60 and meta["size"] == (640, 480) and meta["codec"] == "h264"
    first, last = frames[0].astype(float), frames[-1].astype(float)
    assert first.shape == (480, 640, 3) and first.std() > 20  # not blank
    # Below the overlay: the cart has moved 0.3 m, so the track and floor moved in the
    # camera that follows it.
    assert np.abs(first[240:] - last[240:]).mean() > 1.0
    assert np.abs(first[:80, :200] - frames[30][:80, :200]).mean() > 1.0  # the overlay's time changes


@needs_gl
def test_render_refuses_odd_sizes_and_unknown_cameras(two_seconds, tmp_path):
    run = log.read(two_seconds[0])
    with pytest.raises(ValueError, match="even"):
        render.render_video(run, tmp_path / "odd.mp4", width=641)
    with pytest.raises(render.RenderError, match="no camera 'nope'.*follow"):
        render.render_video(run, tmp_path / "cam.mp4", camera="nope")
    assert not list(tmp_path.iterdir())


def test_no_gl_backend_is_a_clear_error(two_seconds, tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("eglInitialize failed")

    monkeypatch.setattr(mujoco, "Renderer", broken)
    with pytest.raises(render.RenderError, match="cannot create an OpenGL context with MUJOCO_GL=.*eglInitialize"):
        render.render_video(log.read(two_seconds[0]), tmp_path / "x.mp4")
    assert not (tmp_path / "x.mp4").exists()


@needs_gl
def test_cli_video(tmp_path, capsys):
    path, _ = _logged_run(tmp_path / "one.mcap", 1.0)
    out = tmp_path / "one.mp4"
    assert main(["video", str(path), "-o", str(out), "--fps", "10", "--no-antialias"]) == 0
    assert "10 frames" in capsys.readouterr().out
    assert len(_frames(out)[1]) == 10
    assert main(["video", str(path), "-o", str(tmp_path / "nodir" / "x.mp4")]) == 2
    assert "does not exist" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:  # argparse refuses odd sizes
        main(["video", str(path), "-o", str(out), "--width", "641"])
    assert exit_.value.code == 2 and "even number of pixels" in capsys.readouterr().err
