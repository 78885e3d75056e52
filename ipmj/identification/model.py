"""The rig model identification fits: the Lagrange cart-pole with viscous and dry friction.

In MuJoCo's hinge angle ``q`` (``ipmj.plant.equations``: 0 up; the hanging pendulum's ``q = theta +
pi``), with ``s(v)`` a smooth sign (``tanh(v / COULOMB_SPEED)``: MuJoCo's friction loss is a
soft constraint, not a step)::

    (M + m) x'' + m l cos q q'' - m l sin q q'^2 = F - b x' - f s(x')
    m l cos q x'' + m l^2 q'' - m g l sin q = -c q'

with ``b = cart_damping``, ``c = pivot_damping``, ``f = cart_coulomb`` (the bob a point with
Table I's bob inertia, ``BOB_INERTIA``: far below anything data can see, and what MuJoCo's
plant carries, so that this model equals MuJoCo's to rounding). ``simulate`` integrates
it (classical RK4 at the data's period, the force held over each sample), compiled by numba from
the one definition of the equations (``ipmj.plant.equations.lagrange_terms``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ipmj.plant.equations import Coefficients, cramer, lagrange_terms
from ipmj.plant.parameters import BOB_INERTIA

__all__ = ["COULOMB_SPEED", "PARAMETERS", "simulate"]

#: Speed (m/s) over which the dry friction's smooth sign rises: MuJoCo's friction loss, a
#: soft constraint, is about as soft.
COULOMB_SPEED = 3e-3
#: The identified parameters, in the order of the vectors here.
PARAMETERS = ("M", "m", "l", "cart_damping", "pivot_damping", "cart_coulomb")


#: The one definition of the equations (``ipmj.plant.equations``), compiled: its terms and their solution.
_terms = numba.njit(cache=True)(lagrange_terms)
_cramer = numba.njit(cache=True)(cramer)


@numba.njit(cache=True)
def _derivative(q, qd, xd, force, M, m, l, g, b, c, f, eps):
    k = Coefficients(M + m, m * l, m * l * l + BOB_INERTIA, m * g * l, b, c, f)
    h00, h01, h11, r0, r1 = _terms(math.sin(q), math.cos(q), qd, xd, force, k, math.tanh(xd / eps))
    return _cramer(h00, h01, h11, r0, r1)


@numba.njit(cache=True)
def _simulate(state0, forces, dt, M, m, l, g, b, c, f, eps):
    n = forces.shape[0]
    out = np.empty((n + 1, 4))  # q, q_dot, x, x_dot
    q, qd, x, xd = state0[0], state0[1], state0[2], state0[3]
    out[0, 0], out[0, 1], out[0, 2], out[0, 3] = q, qd, x, xd
    for k in range(n):
        u = forces[k]
        a1q, a1x = _derivative(q, qd, xd, u, M, m, l, g, b, c, f, eps)
        a2q, a2x = _derivative(q + 0.5 * dt * qd, qd + 0.5 * dt * a1q, xd + 0.5 * dt * a1x, u, M, m, l, g, b, c, f, eps)
        q2d, x2d = qd + 0.5 * dt * a1q, xd + 0.5 * dt * a1x
        a3q, a3x = _derivative(q + 0.5 * dt * q2d, qd + 0.5 * dt * a2q, xd + 0.5 * dt * a2x, u, M, m, l, g, b, c, f, eps)
        q3d, x3d = qd + 0.5 * dt * a2q, xd + 0.5 * dt * a2x
        a4q, a4x = _derivative(q + dt * q3d, qd + dt * a3q, xd + dt * a3x, u, M, m, l, g, b, c, f, eps)
        q4d, x4d = qd + dt * a3q, xd + dt * a3x
        q += dt / 6.0 * (qd + 2 * q2d + 2 * q3d + q4d)
        x += dt / 6.0 * (xd + 2 * x2d + 2 * x3d + x4d)
        qd += dt / 6.0 * (a1q + 2 * a2q + 2 * a3q + a4q)
        xd += dt / 6.0 * (a1x + 2 * a2x + 2 * a3x + a4x)
        out[k + 1, 0], out[k + 1, 1], out[k + 1, 2], out[k + 1, 3] = q, qd, x, xd
    return out


def simulate(values, forces: np.ndarray, state0, *, g: float = 9.8, dt: float = 1e-3,
             coulomb_speed: float = COULOMB_SPEED) -> np.ndarray:
    """(n+1, 4) ``[q, q_dot, x, x_dot]`` from ``state0`` (same order) under ``forces`` (n,) held
    over each period ``dt``; ``values``: the ``PARAMETERS`` in order; ``coulomb_speed``: m/s over
    which the dry friction rises."""
    M, m, l, b, c, f = (float(v) for v in values)
    return _simulate(np.asarray(state0, dtype=float), np.ascontiguousarray(forces, dtype=float), dt,
                     M, m, l, g, b, c, f, float(coulomb_speed))
