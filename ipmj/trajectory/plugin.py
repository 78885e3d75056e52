"""The trajectory tracker as a plug-in controller (``ipmj.gains.plugins``), registered as ``trajectory``.

``Trajectory(*, task, configuration, params, control_period, gains, force_limit)`` plans the
time-optimal trajectory of ``task`` on the design plant ``params`` (the nominal one, as the
contract gives it, also on the variation tables: the tracker absorbs the difference) under
``force_limit - margin`` (``ipmj.trajectory.plan``), designs the time-varying LQR along it
(``ipmj.trajectory.tracker``) and returns a ``TrajectoryController``. Its gains:

- ``margin``: N left to the feedback (whole newtons);
- ``band_tenths``: the plan settles in that many tenths of the task's band, so that it ends
  inside the band, not on its edge (room for noise and for the hold's way to the reference);
- ``q_theta``, ``q_theta_dot``, ``q_x``, ``q_x_dot``: the tracker's state weights, relative to
  the force's fixed ``R_WEIGHT``;
- ``ramp``: s the hold takes from the plan's end to the reference;
- ``hold_x``: the hold's cart weights over the tracker's.

A run without a force limit plans with ``ipmj.plant.parameters.ACTUATOR_LIMIT``. ``PlanError`` (a
``ValueError``, one line) where no plan exists: the run that asked ends as ``error`` with the
reason, and ``ipmj run`` prints it and exits with status 2.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from ipmj.gains.plugins import Tunable, with_defaults

if TYPE_CHECKING:
    from ipmj.trajectory.controller import TrajectoryController

__all__ = ["Trajectory", "DEFAULTS", "R_WEIGHT"]

#: The force's weight, per N^2: fixed (scaling every weight together leaves the gains alone).
R_WEIGHT = 1.0
#: The untuned gains by configuration (a coarse grid's best over the nominal, noisy and varied
#: plants, before any tune): 1 N of margin, the plan settling in eight tenths of the band, a
#: ramp of 1 s to the reference, the weights on the deviation from the plan (rad^-2,
#: (rad/s)^-2, m^-2, (m/s)^-2 relative to ``R_WEIGHT``) and the hold's cart weights as the
#: tracker's: upright, the pendulum's first (a stiffer cart weight saturates the feedback on
#: the varied plant, and it falls; a softer one lets the noise carry the cart out of the band);
#: hanging, the cart's (it must stay in the band while the pendulum swings on after the plan).
DEFAULTS: dict[str, dict[str, float]] = {
    "upright": {"margin": 1, "band_tenths": 8, "q_theta": 1e5, "q_theta_dot": 1e3, "q_x": 1e4, "q_x_dot": 1e3,
                "ramp": 1.0, "hold_x": 1.0},
    "hanging": {"margin": 1, "band_tenths": 8, "q_theta": 1.0, "q_theta_dot": 0.1, "q_x": 1e6, "q_x_dot": 1e4,
                "ramp": 1.0, "hold_x": 1.0},
}
_WEIGHTS = ("q_theta", "q_theta_dot", "q_x", "q_x_dot")


def Trajectory(*, task: str, configuration: str, params: Any, control_period: float,
               gains: Mapping[str, Any], force_limit: float = math.inf) -> "TrajectoryController":
    """The factory (module docstring). ``ValueError`` naming a bad gain; ``PlanError`` where
    no plan exists."""
    from ipmj.bounds import CONTROL_TICK
    from ipmj.plant.parameters import ACTUATOR_LIMIT, check_configuration
    from ipmj.trajectory.controller import TrajectoryController
    from ipmj.trajectory.plan import plan
    from ipmj.trajectory.tracker import design_tracker

    g = with_defaults("trajectory", DEFAULTS[check_configuration(configuration)], gains)
    if abs(control_period - CONTROL_TICK) > 1e-12:
        raise ValueError(f"trajectory: the plan is per {CONTROL_TICK:g} s tick; the control period must be "
                         f"{CONTROL_TICK:g} s, got {control_period!r}")
    limit = force_limit if math.isfinite(force_limit) else ACTUATOR_LIMIT
    p = plan(task, configuration, params, limit, float(g["margin"]), band=float(g["band_tenths"]) / 10.0)
    design = design_tracker(p, params, [g[k] for k in _WEIGHTS], R_WEIGHT, force_limit=limit, ramp=float(g["ramp"]),
                            hold_x=float(g["hold_x"]))
    return TrajectoryController(design)


def _tunables(*, configuration: str) -> tuple[Tunable, ...]:
    """What ``ipmj tune`` searches, from the configuration's defaults: the margin in whole
    newtons and the plan's band in tenths (each pair is a plan: IPOPT's search, cached), the
    four state weights (log scale, relative to ``R_WEIGHT``), the ramp (s) and the hold's cart
    weights over the tracker's."""
    d = DEFAULTS[configuration]
    return (
        Tunable("margin", 0, 8, scale="linear", default=d["margin"], integer=True),
        Tunable("band_tenths", 3, 10, scale="linear", default=d["band_tenths"], integer=True),
        Tunable("q_theta", 1e-2, 1e7, default=d["q_theta"]),
        Tunable("q_theta_dot", 1e-3, 1e5, default=d["q_theta_dot"]),
        Tunable("q_x", 1e-1, 1e9, default=d["q_x"]),
        Tunable("q_x_dot", 1e-2, 1e6, default=d["q_x_dot"]),
        Tunable("ramp", 0.05, 5.0, default=d["ramp"]),
        Tunable("hold_x", 1e-2, 1e6, default=d["hold_x"]),
    )


Trajectory.tunable_parameters = _tunables
