"""The README's swing-up strip: frames of ``ipmj video`` of one swing-up, tiled into one PNG.

It runs ``ipmj run --task swingup --controller energy`` (Table I's pendulum from hanging at rest,
the energy controller with its LQR catch, 20 N, nominal, seed 0), renders the run's log with
``ipmj video`` (offscreen, ``MUJOCO_GL=egl`` unless set: Mesa's software EGL needs no GPU),
takes ``--frames`` frames evenly spaced from 0 s to the run's swing-up time (both included), and
tiles them in rows of ``--columns``, each scaled by ``--scale``. The run and the video stay in
``--work``. Writes ``docs/img/swingup_strip.png`` by default.

Usage: python tools/swingup_strip.py [--frames 6] [--columns 3] [--scale 0.6] [--out PNG] [--work DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Frames per second of the video: the frames picked lie within half a frame (10 ms) of their time.
FPS = 50
#: White pixels between the frames.
GAP = 4


def _ipmj(*args: str) -> str:
    """Run ``ipmj ARGS`` (this interpreter's ipmj); its stdout, or ``SystemExit`` with its error."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    p = subprocess.run([sys.executable, "-m", "ipmj.cli", *args], capture_output=True, text=True, env=env)
    if p.returncode != 0:
        raise SystemExit(f"swingup_strip: `ipmj {' '.join(args)}` failed: {p.stderr.strip()}")
    return p.stdout


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=6, help="frames in the strip, 2 to 24 (default 6)")
    parser.add_argument("--columns", type=int, default=3, help="frames per row (default 3)")
    parser.add_argument("--scale", type=float, default=0.6, help="each 640x480 frame scaled by this (default 0.6)")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "img" / "swingup_strip.png", help="the PNG")
    parser.add_argument("--work", type=Path, default=None, help="folder for the run's log and video (default: a "
                                                                "temporary one)")
    args = parser.parse_args(argv)
    if not 2 <= args.frames <= 24:
        parser.error(f"--frames must be from 2 to 24, got {args.frames}")
    if not 1 <= args.columns <= args.frames:
        parser.error(f"--columns must be from 1 to --frames ({args.frames}), got {args.columns}")
    if not 0.1 <= args.scale <= 1.0:
        parser.error(f"--scale must be from 0.1 to 1, got {args.scale:g}")

    import imageio.v3 as iio
    import numpy as np
    from PIL import Image

    work = args.work or Path(tempfile.mkdtemp(prefix="swingup_strip-"))
    work.mkdir(parents=True, exist_ok=True)
    _ipmj("run", "--task", "swingup", "--controller", "energy", "--out", str(work))
    stem = next(work.glob("swingup_*_energy_s0.json")).stem
    indices = json.loads((work / f"{stem}.json").read_text())
    swung = _swingup_time(indices)
    if swung is None:
        raise SystemExit(f"swingup_strip: the run did not swing up ({work / (stem + '.json')}): nothing to show")
    video = work / f"{stem}.mp4"
    info = json.loads(_ipmj("video", str(work / f"{stem}.mcap"), "-o", str(video), "--fps", str(FPS), "--json"))
    times = np.linspace(0.0, swung, args.frames)
    picks = [min(int(round(t * FPS)), info["frames"] - 1) for t in times]
    w, h = round(info["width"] * args.scale), round(info["height"] * args.scale)
    rows = -(-args.frames // args.columns)
    strip = Image.new("RGB", (args.columns * (w + GAP) - GAP, rows * (h + GAP) - GAP), "white")
    for i, k in enumerate(picks):
        frame = Image.fromarray(iio.imread(video, index=k)).resize((w, h), Image.LANCZOS)
        strip.paste(frame, ((i % args.columns) * (w + GAP), (i // args.columns) * (h + GAP)))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    strip.save(args.out, optimize=True)
    print(f"{args.out}: {args.frames} frames at " + ", ".join(f"{k / FPS:.2f}" for k in picks)
          + f" s of {video} (swung up at {swung:.3f} s)")
    return args.out


def _swingup_time(indices: dict) -> float | None:
    """The swing-up time (s) in ``ipmj run``'s indices file (its ``swing-up`` measure), or None."""
    measure = (indices.get("measures") or {}).get("swing-up") or {}
    return measure.get("swingup_time")


if __name__ == "__main__":
    main()
