"""The MPC as a plug-in controller (``ipmj.plugins``), registered as ``mpc``.

``MPC(*, task, configuration, params, control_period, gains)`` designs the condensed MPC
(``ipmj.mpc.formulation``) on the linearisation of ``params`` in ``configuration`` and returns
an ``ipmj.controllers.mpc.MPCController``, so ``ipmj run --controller mpc``, ``sweep``, ``tune``
and ``reproduce --controller`` take it. Its gains: the weights (``q_theta``, ``q_theta_dot``,
``q_x``, ``q_x_dot``, ``q_integral``, ``r``; tunable), the ``horizon`` (steps) and
``period_ticks`` (1 ms ticks per step), and the ``force_limit`` it plans with (N, the
reproduction's ``ipmj.params.ACTUATOR_LIMIT`` by default). As a plug-in its Python object
solves each QP with the compiled step's own active-set solver, so that the two engines agree
bit for bit (the contract's check); ``MPCController(solver="osqp")`` is the OSQP reference
they are tested against.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from ipmj.plugins import Tunable

if TYPE_CHECKING:
    from ipmj.controllers.mpc import MPCController

__all__ = ["MPC", "DEFAULTS"]

#: The untuned gains (a coarse grid's best on hanging position and upright balance, before any
#: tune): a heavy cart-position weight, a light integral, a force weight that lets the plan
#: reach the limit; 30 steps of 10 ms (0.3 s ahead).
DEFAULTS: dict[str, float] = {"q_theta": 1.0, "q_theta_dot": 0.1, "q_x": 230000.0, "q_x_dot": 180.0,
                              "q_integral": 1.0, "r": 0.015, "horizon": 30, "period_ticks": 10}
_WEIGHTS = ("q_theta", "q_theta_dot", "q_x", "q_x_dot")


def MPC(*, task: str, configuration: str, params: Any, control_period: float,
        gains: Mapping[str, Any]) -> "MPCController":
    """The factory (module docstring): an ``MPCController``. ``ValueError`` naming a bad gain."""
    from ipmj.controllers.mpc import MPCController
    from ipmj.dynamics import linearise
    from ipmj.mpc.formulation import TICK, design_mpc
    from ipmj.params import ACTUATOR_LIMIT

    unknown = sorted(set(gains) - set(DEFAULTS) - {"force_limit"})
    if unknown:
        raise ValueError(f"mpc: unknown gain {unknown[0]!r}; allowed: {', '.join([*DEFAULTS, 'force_limit'])}")
    if abs(control_period - TICK) > 1e-12:
        raise ValueError(f"mpc: its period is a whole number of {TICK:g} s ticks (period_ticks); "
                         f"the control period must be {TICK:g} s, got {control_period!r}")
    g = {**DEFAULTS, "force_limit": ACTUATOR_LIMIT, **gains}
    for name in ("horizon", "period_ticks"):  # whole numbers, also as floats from a gains file
        if isinstance(g[name], float) and g[name].is_integer():
            g[name] = int(g[name])
    velocity = task == "velocity"
    design = design_mpc(linearise(params, configuration), velocity=velocity,
                        q_diag=[g[k] for k in _WEIGHTS], q_integral=g["q_integral"], r=g["r"],
                        horizon=g["horizon"], period_ticks=g["period_ticks"], force_limit=g["force_limit"])
    return MPCController(design, velocity=velocity, solver="active_set")


#: What ``ipmj tune`` searches: the six weights, log scale.
MPC.tunable_parameters = (
    Tunable("q_theta", 1e-3, 1e4, default=DEFAULTS["q_theta"]),
    Tunable("q_theta_dot", 1e-3, 1e4, default=DEFAULTS["q_theta_dot"]),
    Tunable("q_x", 1e-2, 1e7, default=DEFAULTS["q_x"]),
    Tunable("q_x_dot", 1e-2, 1e5, default=DEFAULTS["q_x_dot"]),
    Tunable("q_integral", 1e-3, 1e5, default=DEFAULTS["q_integral"]),
    Tunable("r", 1e-6, 10.0, default=DEFAULTS["r"]),
)
