"""The Lagrange model of ``ipmj.plant.equations`` in CasADi's symbols: one 1 ms control tick.

``tick_function`` is ``ipmj.plant.equations.rk4_step`` (the scheme MuJoCo's RK4 integrator runs) with
the force held over the tick, written in CasADi's ``SX`` so that IPOPT gets exact derivatives:
the one definition of the equations, ``lagrange_accelerations`` (``tests/test_bounds.py`` checks it against
``rk4_step`` to 1e-13). The force is the applied one: the optimiser bounds it by the limit
itself, so no clip appears here.
"""

from __future__ import annotations

import casadi as ca

from ipmj.plant.equations import coefficients, hinge_offset, lagrange_accelerations
from ipmj.plant.parameters import CartPoleParams

__all__ = ["state_derivative", "tick_function"]


def state_derivative(state: ca.SX, force: ca.SX, params: CartPoleParams, configuration: str) -> ca.SX:
    """``d/dt [theta, theta_dot, x, x_dot]`` (4,) for the applied ``force`` (N): the one definition
    of the equations (``ipmj.plant.equations.lagrange_accelerations``) on CasADi's symbols."""
    theta_dot, x_dot = state[1], state[3]
    q = state[0] + hinge_offset(configuration)
    q_ddot, x_ddot = lagrange_accelerations(ca.sin(q), ca.cos(q), theta_dot, x_dot, force, coefficients(params))
    return ca.vertcat(theta_dot, q_ddot, x_dot, x_ddot)


def tick_function(params: CartPoleParams, configuration: str, dt: float) -> ca.Function:
    """``tick(state (4,), force) -> next state (4,)``: one classical Runge-Kutta step of ``dt``
    seconds with the force held (``ipmj.plant.equations.rk4_step``)."""
    state, force = ca.SX.sym("state", 4), ca.SX.sym("force")
    k1 = state_derivative(state, force, params, configuration)
    k2 = state_derivative(state + 0.5 * dt * k1, force, params, configuration)
    k3 = state_derivative(state + 0.5 * dt * k2, force, params, configuration)
    k4 = state_derivative(state + dt * k3, force, params, configuration)
    return ca.Function("tick", [state, force], [state + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)])
