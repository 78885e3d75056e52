"""Offscreen videos of logged runs, rendered by MuJoCo over EGL.

A video replays a run's logged positions: for each frame the logged state is written into
``qpos`` of the model the run simulated (its ``model_xml``, so edited lengths and masses show)
and MuJoCo renders it from the ``follow`` camera, which tracks the cart. Nothing here runs
inside the control loop. Frames are sampled from the run every ``1/fps`` s (the tick in
force at that time), a text overlay gives time, angle, position and controller, and the
frames are encoded to H.264 (libx264, yuv420p) by the ffmpeg that imageio-ffmpeg bundles.

The OpenGL backend is chosen and loaded when the first frame is rendered, never before: a
process that only simulates (a training loop beside PyTorch, whose own LLVM clashes with
Mesa's) loads no OpenGL, EGL or LLVM library. It is the one ``MUJOCO_GL`` names (``egl``,
``osmesa``, ``glfw``), else ``egl``: Mesa's software EGL renders without a GPU or a display.
Shadows are off (``models/scene.xml``), which makes its frames much cheaper (docs/design.md
lists the costs measured). Where no OpenGL backend can be created, ``RenderError`` says so
(``ipmj video`` also names the settings that work here: ``ipmj.cli.gl``). Videos are written
whole (``ipmj.files``).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import threading
from collections.abc import Iterator
from pathlib import Path

import mujoco
import numpy as np

from ipmj.plant.parameters import CartPoleParams, check_configuration
from ipmj.plant.poses import Poser
from ipmj.loop.simulation import Run

__all__ = [
    "RenderError",
    "VideoInfo",
    "BACKENDS",
    "DEFAULT_BACKEND",
    "backend",
    "gl_available",
    "load_model",
    "frame_indices",
    "render_frames",
    "render_video",
    "render_log",
    "make_renderer",
    "DEFAULT_CAMERA",
]

#: Camera of models/cartpole.xml that tracks the cart.
DEFAULT_CAMERA = "follow"
_TINY_MODEL = "<mujoco><worldbody><light pos='0 0 1'/><geom type='sphere' size='0.1'/></worldbody></mujoco>"


class RenderError(RuntimeError):
    """Rendering is impossible here (no OpenGL backend) or for this run (no model, no camera)."""


@dataclasses.dataclass(frozen=True)
class VideoInfo:
    """A written video: path, frames, fps, width and height (pixels), duration (s)."""

    path: Path
    frames: int
    fps: float
    width: int
    height: int

    @property
    def duration(self) -> float:
        return self.frames / self.fps


#: The offscreen OpenGL backends of mujoco on Linux.
BACKENDS = ("egl", "osmesa", "glfw")
#: The backend of a process whose ``MUJOCO_GL`` names none (unset, or ``disable``: what the
#: non-rendering ``ipmj`` commands import mujoco with).
DEFAULT_BACKEND = "egl"
_CONTEXT_LOCK = threading.Lock()


def backend() -> str:
    """The backend the next frame renders with: ``MUJOCO_GL`` where it names one of
    ``BACKENDS``, else ``DEFAULT_BACKEND``."""
    setting = os.environ.get("MUJOCO_GL", "").strip().lower()
    return setting if setting in BACKENDS else DEFAULT_BACKEND


@functools.cache
def _context_class(name: str) -> type:
    # Importing a backend's module loads its libraries (libEGL, libOSMesa, GLFW's GL): here,
    # at the first frame, and not when mujoco is imported.
    if name == "egl":
        from mujoco.egl import GLContext
    elif name == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        from mujoco.glfw import GLContext
    return GLContext


def _renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    name = backend()
    try:
        context = _context_class(name)
        # mujoco.Renderer makes its context from the class its module holds, which mujoco set
        # from MUJOCO_GL when it was imported (none under MUJOCO_GL=disable): it is given the
        # chosen backend's for this construction alone.
        from mujoco.rendering.classic import gl_context

        with _CONTEXT_LOCK:
            missing = object()
            saved = getattr(gl_context, "GLContext", missing)
            gl_context.GLContext = context
            try:
                return mujoco.Renderer(model, height=height, width=width)
            finally:
                if saved is missing:
                    del gl_context.GLContext
                else:
                    gl_context.GLContext = saved
    except Exception as exc:  # noqa: BLE001 - any failure to get a context means no backend
        raise RenderError(
            f"cannot create an OpenGL context with MUJOCO_GL={name}: {type(exc).__name__}: {exc}. "
            "Install an EGL driver (Mesa's libegl1 and libgl1-mesa-dri render without a GPU) "
            "or set MUJOCO_GL=osmesa (with libosmesa6)."
        ) from exc


def make_renderer(model: mujoco.MjModel, *, width: int = 640, height: int = 480) -> mujoco.Renderer:
    """An offscreen ``mujoco.Renderer`` of ``model`` (what ``ipmj video`` renders with), or
    ``RenderError`` naming the backend and what to install where none can be made."""
    return _renderer(model, width, height)


@functools.cache
def gl_available() -> tuple[bool, str]:
    """Whether an offscreen OpenGL context works here: (True, "") or (False, why).

    Tries a 16x16 ``mujoco.Renderer`` on a one-sphere model and renders one frame.
    """
    try:
        model = mujoco.MjModel.from_xml_string(_TINY_MODEL)
        data = mujoco.MjData(model)
        renderer = _renderer(model, 16, 16)
        try:
            mujoco.mj_forward(model, data)
            renderer.update_scene(data)
            renderer.render()
        finally:
            renderer.close()
    except Exception as exc:  # noqa: BLE001
        return False, str(exc)
    return True, ""


def load_model(run: Run) -> mujoco.MjModel:
    """The model ``run`` simulated: its ``model_xml``, else one built from its parameters."""
    xml = run.model_xml
    if xml is None:
        params = run.metadata.get("params")
        if not isinstance(params, dict):
            raise RenderError("the run carries neither its model (model_xml) nor its parameters")
        from ipmj.plant.mjcf import build_xml

        xml = build_xml(CartPoleParams.from_mapping(params))
    try:
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise RenderError(f"the run's model does not compile: {exc}") from exc


def frame_indices(time: np.ndarray, fps: float, control_period: float) -> np.ndarray:
    """Index of the tick shown in each frame: frame j is at ``time[0] + j / fps``.

    Args:
        time: (N,) tick times, s, increasing.
        fps: frames per second.
        control_period: s; the run covers ``[time[0], time[-1] + control_period)``.

    Returns:
        (F,) int indices into ``time``: the last tick at or before each frame's time, for
        every frame time inside the run (so a 2 s run at 30 fps has 60 frames).
    """
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive and finite, got {fps!r}")
    if len(time) == 0:
        raise ValueError("the run has no samples to render")
    span = float(time[-1] - time[0]) + control_period
    n = max(1, math.ceil(span * fps - 1e-6))  # tolerance: 2 s * 30 fps is 60 frames, not 61
    t = time[0] + np.arange(n) / fps
    idx = np.searchsorted(time, t + 1e-9, side="right") - 1
    return np.clip(idx, 0, len(time) - 1)


def _control_period(run: Run) -> float:
    dt = run.metadata.get("control_period_s")
    if isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0:
        return float(dt)
    return float(run.time[1] - run.time[0]) if len(run) > 1 else 0.0


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError, ImportError):  # Pillow without FreeType: fixed bitmap font
        return ImageFont.load_default()


def _overlay(rgb: np.ndarray, lines: list[str], font) -> np.ndarray:
    """Draw ``lines`` on a translucent box in the top-left corner of ``rgb`` (H, W, 3) uint8."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(rgb)
    draw = ImageDraw.Draw(img, "RGBA")
    pad = 6
    boxes = [draw.textbbox((0, 0), s, font=font) for s in lines]
    line_h = max(b[3] - b[1] for b in boxes) + 4
    w = max(b[2] - b[0] for b in boxes) + 2 * pad
    draw.rectangle((0, 0, w, line_h * len(lines) + 2 * pad), fill=(0, 0, 0, 150))
    for i, s in enumerate(lines):
        draw.text((pad, pad + i * line_h), s, font=font, fill=(255, 255, 255, 255))
    return np.asarray(img)


def _controller_name(run: Run) -> str:
    c = run.metadata.get("controller")
    if isinstance(c, dict):
        return str(c.get("name", "?"))
    return str(c) if c is not None else "?"


def render_frames(
    run: Run,
    *,
    fps: float = 30.0,
    width: int = 640,
    height: int = 480,
    camera: str = DEFAULT_CAMERA,
    overlay: bool = True,
    antialias: bool = True,
) -> Iterator[np.ndarray]:
    """Frames of ``run``, each (height, width, 3) uint8, one per ``1/fps`` s of the run.

    ``antialias=False`` turns MuJoCo's 4x multisampling off (faster in software EGL;
    docs/design.md lists the costs measured). A tick whose state is not finite (a diverged run)
    shows the last finite state.
    """
    for name, v in (("width", width), ("height", height)):
        if not (isinstance(v, int) and v > 0 and v % 2 == 0):
            raise ValueError(f"{name} must be a positive even number of pixels (H.264 yuv420p), got {v!r}")
    configuration = check_configuration(run.metadata.get("configuration", ""))
    indices = frame_indices(run.time, fps, _control_period(run))
    model = load_model(run)
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
        cams = [model.camera(i).name for i in range(model.ncam)]
        raise RenderError(f"the model has no camera {camera!r}; it has {', '.join(cams) or 'none'}")
    # The offscreen buffer must hold the frame; scene.xml asks for 1280x720.
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    if not antialias:
        model.vis.quality.offsamples = 0
    data = mujoco.MjData(model)
    poser = Poser(model, configuration)
    font = _font(max(12, height // 28)) if overlay else None
    controller = _controller_name(run)
    renderer = _renderer(model, width, height)
    try:
        last_ok: np.ndarray | None = None
        for j, k in enumerate(indices):
            s = run.state[k]
            if np.all(np.isfinite(s)):
                last_ok = s
            shown = last_ok if last_ok is not None else np.zeros(4)
            poser.set(data, shown, run.time[k])
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=camera)
            rgb = renderer.render()
            if overlay:
                lines = [
                    f"t = {run.time[k]:6.3f} s",
                    f"theta = {s[0]:+.4f} rad ({math.degrees(s[0]):+.2f} deg)",
                    f"x = {s[2]:+.4f} m",
                    f"controller: {controller} ({configuration})",
                ]
                if j == len(indices) - 1 and run.status != "completed":
                    lines.append(f"{run.status} at t = {run.end_time:.3f} s")
                rgb = _overlay(rgb, lines, font)
            yield rgb
    finally:
        renderer.close()


def render_video(
    run: Run,
    path: str | os.PathLike,
    *,
    fps: float = 30.0,
    width: int = 640,
    height: int = 480,
    camera: str = DEFAULT_CAMERA,
    overlay: bool = True,
    antialias: bool = True,
) -> VideoInfo:
    """Render ``run`` to the mp4 file ``path`` (H.264, yuv420p); returns what was written.

    The output path is checked before rendering, and the video is written whole (a temporary
    file beside ``path``, renamed onto it at the end, ``ipmj.files``): a failed or interrupted
    render leaves ``path`` as it was.
    """
    import imageio_ffmpeg

    from ipmj.files import atomic_path
    from ipmj.log import check_writable

    out = check_writable(path)
    frames = render_frames(run, fps=fps, width=width, height=height, camera=camera, overlay=overlay,
                           antialias=antialias)
    try:
        first = next(frames)  # fails (no GL, no model...) before any file is created
        count = 1
        with atomic_path(out) as tmp:
            # The temporary name does not end in .mp4: name the container for ffmpeg.
            writer = imageio_ffmpeg.write_frames(str(tmp), (width, height), fps=fps, codec="libx264",
                                                 pix_fmt_out="yuv420p", macro_block_size=2,
                                                 ffmpeg_log_level="error", output_params=["-f", "mp4"])
            writer.send(None)  # starts ffmpeg
            try:
                writer.send(np.ascontiguousarray(first))
                for frame in frames:
                    writer.send(np.ascontiguousarray(frame))
                    count += 1
            finally:
                writer.close()
    finally:
        frames.close()
    return VideoInfo(path=out, frames=count, fps=float(fps), width=width, height=height)


def render_log(log_path: str | os.PathLike, path: str | os.PathLike, *, allow_incomplete: bool = False,
               **options) -> VideoInfo:
    """Render the run logged in ``log_path`` (``ipmj.log.read``) to ``path``; options as
    ``render_video``."""
    from ipmj.log import read

    return render_video(read(log_path, allow_incomplete=allow_incomplete), path, **options)
