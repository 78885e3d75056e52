"""The trajectory family (issue 46): the time-optimal motion, planned and tracked in feedback.

- ``plan``: the time-optimal trajectory of the run's task on the controller's design plant
  (``ipmj.bounds``: IPOPT's optimal forces, replayed through the analytic model for the
  states), at a planning limit ``F_plan = F_max - margin`` so that the margin is left to the
  feedback; plans are cached per plant, task, limit and margin;
- ``tracker``: the time-varying LQR along the plan (the discrete Riccati recursion backward
  over the plan's linearisations, one gain per tick) and the infinite-horizon LQR that holds
  the goal after the plan ends;
- ``step``: the tick as a function of float64 arrays (a table look-up, one matrix-vector
  product, a saturation), compiled for the native engine; ``layout`` packs the table;
- ``controller``: ``TrajectoryController``, the tick on the Python engine and the plug-in
  contract's compiled step;
- ``plugin``: the factory registered as the plug-in ``trajectory``, with its tunables.

What it may import: numpy, scipy, numba (through ``ipmj.loop.native.compiling``), ``ipmj.bounds``
(planning; its cache's MuJoCo replay is the only way mujoco is reached), ``ipmj.plant.equations``,
``ipmj.plant.parameters``, ``ipmj.problem.tasks`` and ``ipmj.controllers.base``. The controller object
itself holds numbers only (no mujoco import).
"""

from ipmj.trajectory.plan import Plan, PlanError, plan
from ipmj.trajectory.tracker import TrackerDesign, design_tracker

__all__ = ["Plan", "PlanError", "plan", "TrackerDesign", "design_tracker"]
