"""``TrajectoryController``: the plan tracked in feedback, on both engines.

The controller holds the tracker's table (``ipmj.trajectory.layout``) and runs its tick
(``ipmj.trajectory.step``): compiled on the native engine (``compiled_step``, ``parameters``,
``memory``: the plug-in contract's, ``ipmj.gains.plugins``), the same function uncompiled on the
Python engine. The plan is the task's step from t = 0: the ``reference`` argument is not read.
No mujoco import.
"""

from __future__ import annotations

import numpy as np

from ipmj.controllers.base import ControllerBase
from ipmj.trajectory.layout import pack
from ipmj.trajectory.tracker import TrackerDesign

__all__ = ["TrajectoryController"]


class TrajectoryController(ControllerBase):
    """The tracker of ``design`` (``ipmj.trajectory.tracker``)."""

    name = "trajectory"
    signal_names = ("trajectory_plan_force", "trajectory_feedback", "trajectory_tick")

    def __init__(self, design: TrackerDesign) -> None:
        self.design = design
        self.parameters, self._memory0 = pack(design)
        self._signals = np.zeros(3)
        self._step = None
        self.reset()

    @property
    def compiled_step(self):
        """The native engine's tick (``ipmj.trajectory.step.trajectory_step``), imported on first use."""
        if self._step is None:
            from ipmj.trajectory.step import trajectory_step

            self._step = trajectory_step
        return self._step

    def reset(self) -> None:
        self.memory = self._memory0.copy()
        self._signals[:] = 0.0

    def __call__(self, t: float, state: np.ndarray, reference: float) -> float:
        from ipmj.trajectory.step import trajectory_step

        return float(trajectory_step.py_func(self.parameters, self.memory, np.asarray(state, dtype=float),
                                             float(t), float(reference), self._signals))

    def signals(self) -> tuple[float, ...]:
        return tuple(float(v) for v in self._signals)

    def sample_times(self) -> tuple[float, ...]:
        """The plan's tick: the gains and the table are per tick of it."""
        return (float(self.design.plan.dt),)

    def describe(self) -> dict:
        d, p = self.design, self.design.plan
        return {"name": self.name, "task": p.task, "configuration": p.configuration, "force_limit": d.force_limit,
                "margin": p.margin, "planning_limit": p.planning_limit, "plan_ticks": p.ticks,
                "plan_settling_time": p.settling_time, "Q_diag": np.diag(d.Q).tolist(), "R": d.R,
                "hold_gain": d.hold_gain.tolist()}
