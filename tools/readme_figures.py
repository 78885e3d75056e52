"""The README's and the docs' home-page pictures: a frame of a run's video beside a plot of the same run.

One run (the tuned hybrid, upright balance, nominal, seed 0, the 20 N motor: ``ipmj run --controller
hybrid --task balance --configuration upright --force-limit 20``), rendered offscreen from its positions at ``--at``
seconds (``ipmj.output.render.render_frames``, as ``ipmj video`` renders) and plotted: the pendulum
angle, the cart position with its reference, and the force. Writes
``docs/img/hybrid_frame.png`` and ``docs/img/hybrid_run.png``.

Usage: python tools/readme_figures.py [--at SECONDS] [--out DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> list[Path]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--at", type=float, default=0.15, help="s, the time of the video frame (default 0.15)")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "img", help="folder of the two PNGs")
    args = parser.parse_args(argv)

    import ipmj  # sets MUJOCO_GL before mujoco is imported
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    from ipmj.output import render

    from ipmj.plant.parameters import ACTUATOR_LIMIT

    scenario = ipmj.Scenario(controller="hybrid", task="balance", configuration="upright",
                             force_limit=ACTUATOR_LIMIT)  # the reproduction's 20 N motor
    run = ipmj.run_scenario(scenario)
    fps = 1.0 / args.at
    frames = render.render_frames(run, fps=fps, width=640, height=480)
    next(frames)  # t = 0
    frame = next(frames)  # t = args.at
    frames.close()
    args.out.mkdir(parents=True, exist_ok=True)
    frame_path, plot_path = args.out / "hybrid_frame.png", args.out / "hybrid_run.png"
    Image.fromarray(frame).save(frame_path)

    end = 3.0
    keep = run.time <= end
    t = run.time[keep]
    fig, axes = plt.subplots(3, 1, figsize=(6.4, 4.8), sharex=True)
    axes[0].plot(t, run.signal("theta")[keep], color="tab:blue")
    axes[0].set_ylabel("angle (rad)")
    axes[1].plot(t, run.signal("x")[keep], color="tab:green", label="cart")
    axes[1].plot(t, run.reference[keep], color="black", linestyle="--", linewidth=1, label="reference")
    axes[1].set_ylabel("position (m)")
    axes[1].legend(loc="lower right", fontsize=8)
    axes[2].plot(t, run.force_applied[keep], color="tab:red")
    axes[2].set_ylabel("force (N)")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.axvline(args.at, color="grey", linewidth=0.8, linestyle=":")
        ax.grid(alpha=0.3)
    fig.suptitle("tuned hybrid, upright balance (0.3 m), 20 N motor, seed 0; dotted: the frame", fontsize=9)
    fig.tight_layout()
    fig.savefig(plot_path, dpi=100)
    plt.close(fig)
    print(f"{run.status} after {run.end_time:.1f} s; wrote {frame_path} and {plot_path}")
    return [frame_path, plot_path]


if __name__ == "__main__":
    main()
