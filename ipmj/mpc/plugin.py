"""The MPC as a plug-in controller (``ipmj.gains.plugins``), registered as ``mpc``.

``MPC(*, task, configuration, params, control_period, gains, force_limit)`` designs the condensed MPC
(``ipmj.mpc.formulation``) on the linearisation of ``params`` in ``configuration`` and returns
an ``ipmj.mpc.controller.MPCController``, so ``ipmj run --controller mpc``, ``sweep``, ``tune``
and ``reproduce --controller`` take it. Its gains: the weights (``q_theta``, ``q_theta_dot``,
``q_x``, ``q_x_dot``, ``q_integral``, relative to the force's fixed ``R_WEIGHT``), the
``horizon`` (steps) and ``period_ticks`` (1 ms ticks per step), all tunable. Its constraint is
the run's ``force_limit`` (N, the plant's actuator limit; a run without one plans with
``ipmj.plant.parameters.ACTUATOR_LIMIT``, the motor's). As a plug-in its Python object solves each QP
with the compiled step's own active-set solver, so that the two engines agree bit for bit
(the contract's check); ``MPCController(solver="osqp")`` is the OSQP reference they are
tested against.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from ipmj.gains.plugins import Tunable, with_defaults

if TYPE_CHECKING:
    from ipmj.mpc.controller import MPCController

__all__ = ["MPC", "DEFAULTS", "R_WEIGHT"]

#: The force's weight, per N^2: fixed, as LQR's R (``ipmj.tuning.problems``): scaling every
#: weight together leaves the plan unchanged, so a free ``r`` would only add a direction the
#: tuning cost cannot see. The state's weights below are relative to it.
R_WEIGHT = 1.0
#: The untuned gains (a coarse grid's best on hanging position and upright balance, before any
#: tune): a heavy cart-position weight, a light integral, force weight 1; 30 steps of 10 ms
#: (0.3 s ahead).
DEFAULTS: dict[str, float] = {"q_theta": 66.7, "q_theta_dot": 6.67, "q_x": 1.53e7, "q_x_dot": 1.2e4,
                              "q_integral": 66.7, "horizon": 30, "period_ticks": 10}
_WEIGHTS = ("q_theta", "q_theta_dot", "q_x", "q_x_dot")


def MPC(*, task: str, configuration: str, params: Any, control_period: float,
        gains: Mapping[str, Any], force_limit: float = math.inf) -> "MPCController":
    """The factory (module docstring): an ``MPCController``. ``ValueError`` naming a bad gain."""
    from ipmj.mpc.controller import MPCController
    from ipmj.plant.equations import linearise
    from ipmj.mpc.formulation import TICK, design_mpc
    from ipmj.plant.parameters import ACTUATOR_LIMIT

    g = with_defaults("mpc", DEFAULTS, gains)
    if abs(control_period - TICK) > 1e-12:
        raise ValueError(f"mpc: its period is a whole number of {TICK:g} s ticks (period_ticks); "
                         f"the control period must be {TICK:g} s, got {control_period!r}")
    for name in ("horizon", "period_ticks"):  # whole numbers, also as floats from a gains file
        if isinstance(g[name], float) and g[name].is_integer():
            g[name] = int(g[name])
    velocity = task == "velocity"
    design = design_mpc(linearise(params, configuration), velocity=velocity,
                        q_diag=[g[k] for k in _WEIGHTS], q_integral=g["q_integral"], r=R_WEIGHT,
                        horizon=g["horizon"], period_ticks=g["period_ticks"],
                        force_limit=force_limit if math.isfinite(force_limit) else ACTUATOR_LIMIT)
    return MPCController(design, velocity=velocity, solver="active_set")


#: What ``ipmj tune`` searches: the five state weights (log scale, relative to ``R_WEIGHT``), the
#: horizon (steps) and the period (1 ms ticks), whole numbers.
MPC.tunable_parameters = (
    Tunable("q_theta", 1e-2, 1e6, default=DEFAULTS["q_theta"]),
    Tunable("q_theta_dot", 1e-3, 1e5, default=DEFAULTS["q_theta_dot"]),
    Tunable("q_x", 1e2, 1e12, default=DEFAULTS["q_x"]),
    Tunable("q_x_dot", 1e-1, 1e10, default=DEFAULTS["q_x_dot"]),
    Tunable("q_integral", 1e-2, 1e9, default=DEFAULTS["q_integral"]),
    Tunable("horizon", 5, 60, scale="linear", default=DEFAULTS["horizon"], integer=True),
    Tunable("period_ticks", 2, 20, scale="linear", default=DEFAULTS["period_ticks"], integer=True),
)
