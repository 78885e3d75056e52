"""The plant file ``ipmj identify`` writes, and the figure of the fit.

The file holds ``params`` (every field of ``CartPoleParams``: the identified ones, the rest
Table I's), the 95% ``intervals`` of the identified ones, the ``fit`` (normalised RMS errors on
the fitted and the held-back parts), the measurement ``delay`` found, the data's file and
SHA-256, and the command: what ``--plant FILE`` reads (``ipmj.plant.files``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any


from ipmj.identification.estimate import Identified, hinge_angle, rest_state
from ipmj.identification.recording import Recording
from ipmj.plant.parameters import TABLE_I

__all__ = ["plant_document", "draw_fit"]


def plant_document(found: Identified, rec: Recording, *, name: str, command: str) -> dict[str, Any]:
    """The plant file's contents (module docstring)."""
    params = TABLE_I.replace(**found.values)
    values = params.as_dict()
    return {"name": name, "params": values,
            "intervals": {k: list(v) for k, v in found.intervals.items()},
            "fixed": list(found.fixed), "first_estimate": found.first, "delay_samples": found.delay,
            "fit": found.fit, "data": {"file": rec.source, "sha256": rec.sha256, "samples": len(rec.t),
                                       "period_s": rec.period, "configuration": rec.configuration},
            "command": command}


def draw_fit(rec: Recording, found: Identified, path: Path) -> None:
    """The measured cart position and angle against the identified plant's simulation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ipmj.identification.plant_fit import simulate_on_plant

    sim = simulate_on_plant(rec.configuration, found.values, rec.force, rest_state(rec), rec.period)
    d = found.delay
    n = len(rec.t) - d
    t = rec.t[d:]
    q = hinge_angle(rec)
    offset = math.pi if rec.configuration == "hanging" else 0.0
    held = rec.t[0] + (1 - found.fit["held_back"]) * (rec.t[-1] - rec.t[0])
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    axes[0].plot(t, rec.x[d:], lw=0.8, label="measured")
    axes[0].plot(t, sim[:n, 0], lw=0.8, ls="--", label="identified plant")
    axes[0].set_ylabel("cart x (m)")
    axes[1].plot(t, q[d:] - offset, lw=0.8, label="measured")
    axes[1].plot(t, sim[:n, 1] - offset, lw=0.8, ls="--", label="identified plant")
    axes[1].set_ylabel("angle theta (rad)")
    axes[2].plot(rec.t, rec.force, lw=0.6, color="tab:red")
    axes[2].set_ylabel("force (N)")
    axes[2].set_xlabel("time t (s)")
    for ax in axes:
        ax.axvline(held, color="0.4", ls=":", lw=1)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    e = found.fit["nrmse_held_back"]
    fig.suptitle(f"Identified plant against the recording ({rec.source}); held back after the dotted line: "
                 f"NRMSE x {e['x']:.3g}, theta {e['theta']:.3g}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)

