"""The tracker's table as one float64 array: the compiled step's ``parameters``.

Header (``HEADER`` entries): ``K`` (ticks of the plan), ``dt`` (s), the force limit (N),
whether the reference is a velocity (1.0) or a position (0.0), the design plant's cart damping
(N s/m: the hold's force at a speed), the reference (m or m/s), the hold's ramp (s), the goal
where the plan ends (4,) and the hold gain (4,). Then ``K`` rows of ``ROW`` entries: the plan's
force (N), its state (4,) and the tick's gain (4,).
"""

from __future__ import annotations

import numpy as np

from ipmj.trajectory.tracker import TrackerDesign

__all__ = ["HEADER", "ROW", "MEMORY", "pack"]

#: Entries before the table.
HEADER = 15
#: Entries per tick: force, state (4), gain (4).
ROW = 9
#: The memory's size (the step keeps nothing between ticks; the contract wants an array).
MEMORY = 1


def pack(design: TrackerDesign) -> tuple[np.ndarray, np.ndarray]:
    """``(parameters, memory)`` of ``design`` (module docstring)."""
    plan = design.plan
    velocity = plan.task == "velocity"
    header = [plan.ticks, plan.dt, design.force_limit, 1.0 if velocity else 0.0, design.damping, design.reference,
              design.ramp, *plan.goal, *design.hold_gain]
    table = np.column_stack([plan.forces, plan.states[:-1], design.gains])
    parameters = np.concatenate([np.asarray(header, dtype=float), table.ravel()])
    return np.ascontiguousarray(parameters), np.zeros(MEMORY)
