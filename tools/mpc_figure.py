"""The controllers page's MPC figure: the first plan of a run against what the plant then did.

``ipmj run --controller mpc --task position --configuration hanging`` (its shipped tuned gains,
the 20 N limit): at t = 0 the MPC solves its first QP (``ipmj.mpc.formulation``). Its plan (the forces
``U`` over the horizon, and the predicted cart position and pendulum angle ``Phi z_0 + Gamma
U``) is drawn against the run on the MuJoCo plant, which re-plans every period. Writes
``docs/img/mpc_horizon.png``.

Usage: python tools/mpc_figure.py [--out DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "img", help="folder of the PNG")
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from ipmj.gains.sets import plugin_gains
    from ipmj.mpc.plugin import MPC
    from ipmj.plant.parameters import ACTUATOR_LIMIT, TABLE_I
    from ipmj.plant.mjcf import CartPolePlant
    from ipmj.problem.tasks import task
    from ipmj.loop.simulation import simulate

    t = task("position")
    controller = MPC(task="position", configuration="hanging", params=TABLE_I, control_period=0.001,
                     gains=plugin_gains("mpc", "hanging", "position"), force_limit=ACTUATOR_LIMIT)
    d = controller.design
    run = simulate(CartPolePlant(TABLE_I, configuration="hanging"), controller, reference=t.reference,
                   duration=1.0, force_limit=ACTUATOR_LIMIT)
    r = float(t.reference.amplitude)
    z0 = np.array([0.0, 0.0, -r, 0.0, 0.0])  # at rest, 0.3 m short of the reference
    lo, hi = np.full(d.horizon, -d.force_limit), np.full(d.horizon, d.force_limit)
    plan = np.zeros(d.horizon)
    from ipmj.mpc.box_qp import failure_reason, iteration_cap, solve_box_qp
    from ipmj.mpc.layout import workspace_size

    cap = iteration_cap(d.horizon)
    code = solve_box_qp(d.H.ravel(), d.G @ z0, lo, hi, plan, np.zeros(workspace_size(d.horizon)), cap)
    if code < 0:
        raise SystemExit(f"mpc_figure: the first plan's QP was not solved: {failure_reason(code, cap)}")
    nz = d.A.shape[0]
    z, predicted = z0.copy(), [z0.copy()]
    for u in plan:
        z = d.A @ z + d.B.ravel() * u
        predicted.append(z.copy())
    predicted = np.array(predicted)
    steps = d.period * np.arange(d.horizon + 1)

    fig, axes = plt.subplots(3, 1, figsize=(7.0, 6.0), sharex=True)
    axes[0].plot(run.time, run.state[:, 2], label="run (re-planned every period)")
    axes[0].plot(steps, predicted[:, 2] + r, "o--", ms=3, label="first plan's prediction")
    axes[0].axhline(r, color="0.6", lw=0.8)
    axes[0].set_ylabel("cart position, m")
    axes[1].plot(run.time, run.state[:, 0])
    axes[1].plot(steps, predicted[:, 0], "o--", ms=3)
    axes[1].set_ylabel("pendulum angle, rad")
    axes[2].plot(run.time, run.force_applied)
    axes[2].step(steps[:-1], plan, where="post", ls="--")
    axes[2].set_ylabel("force, N")
    axes[2].set_xlabel("time, s")
    for ax in axes:
        ax.axvspan(0.0, d.horizon * d.period, color="0.93", zorder=0)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower right", fontsize=8)
    axes[0].set_title(f"MPC, hanging position step 0.3 m: horizon {d.horizon} x {d.period * 1e3:.0f} ms "
                      f"(shaded), |F| <= {d.force_limit:g} N", fontsize=10)
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "mpc_horizon.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path} (nz {nz}, {d.horizon} steps)")
    return path


if __name__ == "__main__":
    main()
