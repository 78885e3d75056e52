"""A force sequence played open loop: one force per control tick, whatever is measured.

What an optimal trajectory's replay (``ipmj.bounds.replay``) and a designed excitation
(``ipmj.identification.excitation``) run on the plant.
"""

from __future__ import annotations

import numpy as np

from ipmj.controllers.base import ControllerBase

__all__ = ["ForceSequence"]


class ForceSequence(ControllerBase):
    """Plays ``forces`` (N, one per tick of ``period`` s) open loop; 0 after the last."""

    name = "force_sequence"

    def __init__(self, forces: np.ndarray, period: float = 0.001):
        self.forces = np.asarray(forces, dtype=float).copy()
        self.period = float(period)

    def __call__(self, t: float, state: np.ndarray, reference: float) -> float:
        k = int(round(t / self.period))
        return float(self.forces[k]) if 0 <= k < self.forces.size else 0.0

    def sample_times(self) -> tuple[float, ...]:
        return (self.period,)

    def describe(self) -> dict:
        return {"name": self.name, "ticks": int(self.forces.size), "period": self.period}
