"""The controllers page's trajectory figure: the plan, the closed-loop runs and the force.

For each of Table IV's task (position step, hanging cart) and Table X's (balance, upright
cart), the trajectory tracker's plan (``ipmj.trajectory``: the time-optimal trajectory at
``F_max - margin`` on the nominal plant) is drawn against its runs on the MuJoCo plant (nominal,
and under the paper's input noise, seed 0), with the force it applied beside the plan's and the
bound's own force profile (the time-optimal trajectory at the full limit, ``ipmj.bounds``).
The gains are the tracker's defaults, or its tuned ones where the tuned-gains file has them.
Writes ``docs/img/trajectory.png``.

Usage: python tools/trajectory_figure.py [--out DIR] [--duration S]
"""

from __future__ import annotations

import argparse
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: (task, configuration, table) of the figure's columns.
CASES = (("position", "hanging", "IV"), ("balance", "upright", "X"))


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "img", help="folder of the PNG")
    parser.add_argument("--duration", type=float, default=1.2, help="s drawn (and simulated)")
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from ipmj.gains.sets import default_gain_set
    from ipmj.plant.parameters import ACTUATOR_LIMIT, TABLE_I
    from ipmj.runs.scenario import Scenario, run_scenario
    from ipmj.problem.tasks import task
    from ipmj.trajectory import plan
    from ipmj.trajectory.plugin import DEFAULTS

    fig, axes = plt.subplots(3, len(CASES), figsize=(6.2 * len(CASES), 8.5), sharex=True)
    for col, (task_name, configuration, table) in enumerate(CASES):
        gains = default_gain_set("trajectory", task=task_name, configuration=configuration)
        runs = {cond: run_scenario(Scenario(controller="trajectory", task=task_name, configuration=configuration,
                                            condition=cond, gains=gains, duration=args.duration))
                for cond in ("nominal", "disturbance")}
        g = {**DEFAULTS[configuration], **(runs["nominal"].metadata.get("gains") or {})}  # the runs' gains
        p = plan(task_name, configuration, TABLE_I, ACTUATOR_LIMIT, float(g.get("margin", 0)),
                 band=float(g.get("band_tenths", 10)) / 10.0)
        b = plan(task_name, configuration, TABLE_I, ACTUATOR_LIMIT, 0.0)  # the bound's
        tp = np.arange(p.ticks + 1) * p.dt
        tb = np.arange(b.ticks) * b.dt
        keep = tp <= args.duration
        ax_x, ax_th, ax_f = axes[:, col]
        ax_x.plot(tp[keep], p.states[keep, 2], "k--", lw=1.2, label=f"plan ({p.margin:g} N margin)")
        ax_th.plot(tp[keep], p.states[keep, 0], "k--", lw=1.2, label="plan")
        for cond, colour in (("nominal", "C0"), ("disturbance", "C3")):
            r = runs[cond]
            ax_x.plot(r.time, r.state[:, 2], colour, lw=1.0, label=f"run, {cond}")
            ax_th.plot(r.time, r.state[:, 0], colour, lw=1.0, label=f"run, {cond}")
        ref = task(task_name).reference.amplitude
        ax_x.axhspan(ref - 0.02 * ref, ref + 0.02 * ref, color="0.85", label="2% band")
        ax_x.axvline(b.settling_time, color="0.4", lw=0.8, ls=":", label=f"bound {b.settling_time:.3f} s")
        ax_f.plot(tb[tb <= args.duration], b.forces[tb <= args.duration], color="0.6", lw=2.0,
                  label=f"bound's force ({b.planning_limit:g} N)")
        ax_f.plot(tp[:-1][keep[:-1]], p.forces[keep[:-1]], "k--", lw=1.0, label=f"plan's force ({p.planning_limit:g} N)")
        r = runs["nominal"]
        ax_f.plot(r.time, r.force_applied, "C0", lw=0.8, label="applied, nominal")
        ax_x.set_title(f"Table {table}: {task_name}, {configuration}")
        ax_x.set_ylabel("cart position (m)")
        ax_th.set_ylabel("pendulum angle (rad)")
        ax_f.set_ylabel("force (N)")
        ax_f.set_xlabel("time (s)")
        for ax in (ax_x, ax_th, ax_f):
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "trajectory.png"
    fig.savefig(path, dpi=110)
    print(path)
    return path


if __name__ == "__main__":
    main()
