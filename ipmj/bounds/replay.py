"""The optimal forces replayed open loop on the MuJoCo plant: the upper bound's check.

``replay`` runs ``ipmj.loop.simulation.simulate`` on the plant of the bound (its parameters and force limit)
with a controller that plays the optimiser's force of each tick, whatever it measures; ipmj's
metrics then give the replay's settling time (``BoundSpec.settling_ticks``), and its states are
compared with the optimiser's.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ipmj.bounds.problem import CONTROL_TICK, BoundSpec
from ipmj.controllers.open_loop import ForceSequence

__all__ = ["Replay", "replay"]


@dataclasses.dataclass(frozen=True)
class Replay:
    """Attributes: settling_time, s (None if not settled); states (K+1, 4), MuJoCo's at the
    ticks; largest_difference: the largest absolute difference from the optimiser's states."""

    settling_time: float | None
    states: np.ndarray
    largest_difference: float


def replay(spec: BoundSpec, forces: np.ndarray, states: np.ndarray | None = None) -> Replay:
    """``forces`` (K,) replayed on the MuJoCo plant of ``spec``; compared with ``states`` (K+1,
    4), the optimiser's, where given."""
    from ipmj.plant.mjcf import shared_plant
    from ipmj.problem.tasks import Step
    from ipmj.loop.simulation import simulate

    plant = shared_plant(spec.configuration)
    plant.set_params(spec.params)
    task = spec.task_def
    run = simulate(plant, ForceSequence(forces), reference=Step(spec.reference), duration=forces.size * CONTROL_TICK,
                   initial_state=spec.start, angle_limit=task.angle_limit, track_limit=task.track_limit,
                   force_limit=spec.force_limit, engine="python")
    if run.status != "completed":
        raise RuntimeError(f"the replay ended {run.status}: {run.reason}")
    mj = np.vstack([run.state, run.final_state[None, :]])
    ticks = spec.settling_ticks(mj)
    diff = float("nan")
    if states is not None:  # the angle compared modulo whole turns (MuJoCo's run records it wrapped)
        d = mj - states
        d[:, 0] = np.angle(np.exp(1j * d[:, 0]))
        diff = float(np.max(np.abs(d)))
    return Replay(None if ticks is None else ticks * CONTROL_TICK, mj, diff)
