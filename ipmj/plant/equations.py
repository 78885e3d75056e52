"""The analytic cart-pole model, derived from the Lagrangian, and its linearisation.

State vectors are in the paper's order ``[theta, theta_dot, x, x_dot]`` (rad, rad/s, m, m/s),
where ``theta`` is the controller's angle of the chosen configuration (docs/design.md):

- ``upright``: ``theta`` is the hinge angle ``q``; 0 is the pendulum up, positive towards +x.
- ``hanging``: ``theta = q - pi``; 0 is the pendulum down, positive moves the bob towards -x
  (the paper's own convention).

Lagrangian in the hinge angle ``q`` (bob at ``(x + l sin q, l cos q)``, bob inertia ``J``)::

    L = 1/2 (M+m) x_dot^2 + m l x_dot q_dot cos q + 1/2 (m l^2 + J) q_dot^2 - m g l cos q

which, with the viscous friction of the plant options (cart ``b = cart_damping``, N s/m;
hinge ``c = pivot_damping``, N m s/rad) as generalised forces, gives
``H(q) [x_ddot, q_ddot] + b(q, q_dot) = [F, 0] + p(q_dot, x_dot)`` with

    H = [[M+m, m l cos q], [m l cos q, m l^2 + J]],   b = [-m l q_dot^2 sin q, -m g l sin q],
    p = [-b x_dot, -c q_dot].

``H``, ``b`` and ``p`` are in MuJoCo's generalised-coordinate order ``[x, q]`` (``mj_fullM``,
``qfrc_bias`` and ``qfrc_passive``: MuJoCo's joint ``damping``). ``theta_dot = q_dot`` in
both configurations, so the damping torque is ``-c theta_dot`` in the controller's terms too.
``F`` is the force the actuator applies: the command clipped to ``[-force_limit,
force_limit]``, as MuJoCo's ``ctrlrange`` clips it (``applied_force``).

Dry friction (``cart_coulomb``) is left out: MuJoCo solves it as a friction-loss constraint
(a soft, regularised force bounded by ``cart_coulomb``), which has no closed form here and
no linearisation at rest. Everything in this module is exact for ``cart_coulomb = 0`` and
ignores ``cart_coulomb`` otherwise. Everything here is vectorised: leading dimensions
broadcast.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numpy as np

from ipmj.plant.parameters import TABLE_I, CartPoleParams, check_configuration

__all__ = [
    "LinearModel",
    "Coefficients",
    "coefficients",
    "lagrange_terms",
    "lagrange_accelerations",
    "cramer",
    "regressors",
    "hinge_offset",
    "hinge_angle",
    "controller_angle",
    "wrap_angle",
    "mass_matrix",
    "bias_force",
    "passive_force",
    "applied_force",
    "accelerations",
    "state_derivative",
    "rk4_step",
    "energy",
    "linearise",
    "discretise",
]


def hinge_offset(configuration: str) -> float:
    """Hinge angle (rad) at which the controller's angle of ``configuration`` is zero."""
    return 0.0 if check_configuration(configuration) == "upright" else math.pi


def hinge_angle(theta: np.ndarray | float, configuration: str) -> np.ndarray | float:
    """MuJoCo's hinge angle ``q`` (rad) for the controller's angle ``theta`` (rad)."""
    return theta + hinge_offset(configuration)


def wrap_angle(a: float) -> float:
    """``a`` (rad) wrapped to (-pi, pi]; returned unchanged, bit for bit, if already inside."""
    if -math.pi < a <= math.pi:
        return a
    w = math.fmod(a + math.pi, 2.0 * math.pi)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi


def controller_angle(q: np.ndarray | float, configuration: str) -> np.ndarray | float:
    """The controller's angle (rad, wrapped to (-pi, pi]) for the hinge angle ``q`` (rad).

    Angles already in (-pi, pi] after removing the configuration's offset are returned
    without further arithmetic (the upright angle is the hinge angle exactly); scalars and
    arrays give the same bits as ``wrap_angle``.
    """
    offset = hinge_offset(configuration)
    if np.ndim(q) == 0:
        return wrap_angle(float(q) - offset)
    a = np.asarray(q, dtype=float) - offset
    w = np.fmod(a + np.pi, 2.0 * np.pi)
    w = np.where(w <= 0.0, w + 2.0 * np.pi, w) - np.pi
    return np.where((a > -np.pi) & (a <= np.pi), a, w)


class Coefficients(NamedTuple):
    """The constants the equations of motion are linear in (``coefficients(params)``).

    Attributes:
        total_mass: ``M + m``, kg.
        first_moment: the pendulum's mass times its centre's distance from the hinge, kg m.
        hinge_inertia: the pendulum's moment of inertia about the hinge, kg m^2.
        gravity_moment: ``first_moment * g``, N m (written apart: it is computed as ``m g l``).
        cart_damping: N s/m; pivot_damping: N m s/rad.
        cart_friction: the largest dry friction force on the cart, N (scales ``friction_shape``).
    """

    total_mass: float
    first_moment: float
    hinge_inertia: float
    gravity_moment: float
    cart_damping: float
    pivot_damping: float
    cart_friction: float


def coefficients(params: CartPoleParams = TABLE_I, *, cart_friction: float = 0.0) -> Coefficients:
    """The ``Coefficients`` of ``params``; dry friction (``cart_coulomb``) only where asked for
    (``cart_friction``, N): the analytic model leaves it out (module docstring)."""
    return Coefficients(params.total_mass, params.first_moment, params.pendulum_inertia, params.gravity_moment,
                        params.cart_damping, params.pivot_damping, cart_friction)


def lagrange_terms(s, c, q_dot, x_dot, force, k, friction_shape=0.0):
    """The equations of motion, written once: ``H [x_ddot, q_ddot] = r`` as
    ``(h00, h01, h11, r0, r1)``, with ``r = [F, 0] - b + p`` (module docstring).

    ``s``, ``c``: sine and cosine of the hinge angle ``q``; ``q_dot`` (rad/s), ``x_dot`` (m/s),
    ``force`` (N, applied); ``k``: ``Coefficients``; ``friction_shape``: the dry friction's sign
    of ``x_dot`` in [-1, 1] (used only where ``k.cart_friction`` is not 0). Only ``+ - * /``
    touch the arguments, so one text serves every scalar type: numpy arrays (``accelerations``),
    CasADi symbols (``ipmj.bounds.model``), numba's floats (``ipmj.identification.model``), and
    one-hot coefficients (``regressors``). A damping or friction that is the number 0 adds
    nothing, not even a signed zero: Table I's accelerations keep their bits.
    """
    h01 = k.first_moment * c
    r0 = force + k.first_moment * (q_dot * q_dot) * s
    r1 = k.gravity_moment * s
    if k.cart_damping:
        r0 = r0 - k.cart_damping * x_dot
    if k.cart_friction:
        r0 = r0 - k.cart_friction * friction_shape
    if k.pivot_damping:
        r1 = r1 - k.pivot_damping * q_dot
    return k.total_mass, h01, k.hinge_inertia, r0, r1


def cramer(h00, h01, h11, r0, r1):
    """``(q_ddot, x_ddot)`` solving ``[[h00, h01], [h01, h11]] [x_ddot, q_ddot] = [r0, r1]`` by
    Cramer's rule (``lagrange_terms``' output; any scalar type)."""
    det = h00 * h11 - h01 * h01
    return (h00 * r1 - h01 * r0) / det, (h11 * r0 - h01 * r1) / det


def lagrange_accelerations(s, c, q_dot, x_dot, force, k, friction_shape=0.0):
    """``(q_ddot, x_ddot)``: ``cramer`` of ``lagrange_terms`` (the same arguments). A compiler
    that cannot call a Python function from compiled code (numba) compiles the two and chains
    them (``ipmj.identification.model``)."""
    h00, h01, h11, r0, r1 = lagrange_terms(s, c, q_dot, x_dot, force, k, friction_shape)
    return cramer(h00, h01, h11, r0, r1)


def regressors(s, c, q_dot, x_dot, x_ddot, q_ddot, friction_shape=0.0) -> tuple[dict[str, Any], dict[str, Any]]:
    """The equations as rows linear in the coefficients: ``(cart, hinge)``, each a mapping
    from a ``Coefficients`` field to its regressor, so that ``sum(k_i cart[i]) = F`` and
    ``sum(k_i hinge[i]) = 0`` (N and N m). Derived from ``lagrange_terms`` by linearity: each
    coefficient one, the others zero, no force: ``H a - r``."""
    cart, hinge = {}, {}
    for i, name in enumerate(Coefficients._fields):
        k = Coefficients(*(1.0 if j == i else 0.0 for j in range(len(Coefficients._fields))))
        h00, h01, h11, r0, r1 = lagrange_terms(s, c, q_dot, x_dot, 0.0, k, friction_shape)
        cart[name] = h00 * x_ddot + h01 * q_ddot - r0
        hinge[name] = h01 * x_ddot + h11 * q_ddot - r1
    return cart, hinge


def mass_matrix(q: np.ndarray | float, params: CartPoleParams = TABLE_I) -> np.ndarray:
    """Mass matrix ``H(q)``, shape ``(..., 2, 2)``, order ``[x, q]``; kg and kg m, kg m^2
    (``lagrange_terms``)."""
    q = np.asarray(q, dtype=float)
    h00, h01, h11, _, _ = lagrange_terms(0.0, np.cos(q), 0.0, 0.0, 0.0, coefficients(params))
    out = np.empty(q.shape + (2, 2))
    out[..., 0, 0] = h00
    out[..., 0, 1] = h01
    out[..., 1, 0] = h01
    out[..., 1, 1] = h11
    return out


def bias_force(
    q: np.ndarray | float, q_dot: np.ndarray | float, params: CartPoleParams = TABLE_I
) -> np.ndarray:
    """Coriolis, centrifugal and gravity terms ``b(q, q_dot)``, shape ``(..., 2)``; N and N m
    (``-r`` of ``lagrange_terms`` without force and friction).

    Same sign convention as MuJoCo's ``qfrc_bias``: ``H qacc + b = applied force``.
    """
    q, q_dot = np.broadcast_arrays(np.asarray(q, dtype=float), np.asarray(q_dot, dtype=float))
    k = coefficients(params)._replace(cart_damping=0.0, pivot_damping=0.0)
    _, _, _, r0, r1 = lagrange_terms(np.sin(q), 0.0, q_dot, 0.0, 0.0, k)
    out = np.empty(q.shape + (2,))
    out[..., 0] = -r0
    out[..., 1] = -r1
    return out


def passive_force(
    q_dot: np.ndarray | float, x_dot: np.ndarray | float, params: CartPoleParams = TABLE_I
) -> np.ndarray:
    """Viscous friction ``p = [-cart_damping x_dot, -pivot_damping q_dot]``, shape ``(..., 2)``;
    N and N m, order ``[x, q]``: MuJoCo's ``qfrc_passive`` of the joints' ``damping``."""
    q_dot, x_dot = np.broadcast_arrays(np.asarray(q_dot, dtype=float), np.asarray(x_dot, dtype=float))
    out = np.empty(q_dot.shape + (2,))
    out[..., 0] = -params.cart_damping * x_dot
    out[..., 1] = -params.pivot_damping * q_dot
    return out


def applied_force(force: np.ndarray | float, params: CartPoleParams = TABLE_I) -> np.ndarray | float:
    """The force (N) the actuator applies for the command ``force`` (N): clipped to
    ``[-force_limit, force_limit]`` (MuJoCo's ``ctrlrange``); returned as it is, bit for bit,
    without a limit."""
    limit = params.force_limit
    if math.isinf(limit):
        return force
    return np.clip(force, -limit, limit)


def accelerations(
    state: np.ndarray,
    force: np.ndarray | float,
    params: CartPoleParams = TABLE_I,
    configuration: str = "upright",
) -> np.ndarray:
    """``[theta_ddot, x_ddot]`` (rad/s^2, m/s^2), shape ``(..., 2)``, for states ``(..., 4)``.

    ``force`` (N), the command to the cart's actuator, broadcasts against the leading
    dimensions of ``state``; it is clipped to ``params.force_limit`` (``applied_force``).
    ``lagrange_accelerations`` on numpy arrays; ``cart_coulomb`` is not modelled.
    """
    state = np.asarray(state, dtype=float)
    q = hinge_angle(state[..., 0], configuration)
    force = np.asarray(applied_force(force, params), dtype=float)
    q_ddot, x_ddot = lagrange_accelerations(np.sin(q), np.cos(q), state[..., 1], state[..., 3], force,
                                            coefficients(params))
    out = np.empty(np.broadcast_shapes(q.shape, force.shape) + (2,))
    out[..., 0] = q_ddot
    out[..., 1] = x_ddot
    return out


def state_derivative(
    state: np.ndarray,
    force: np.ndarray | float,
    params: CartPoleParams = TABLE_I,
    configuration: str = "upright",
) -> np.ndarray:
    """Time derivative of ``state`` (paper order), shape ``(..., 4)``."""
    state = np.asarray(state, dtype=float)
    acc = accelerations(state, force, params, configuration)
    out = np.empty(acc.shape[:-1] + (4,))
    out[..., 0] = state[..., 1]
    out[..., 1] = acc[..., 0]
    out[..., 2] = state[..., 3]
    out[..., 3] = acc[..., 1]
    return out


def rk4_step(
    state: np.ndarray,
    force: np.ndarray | float,
    dt: float,
    params: CartPoleParams = TABLE_I,
    configuration: str = "upright",
) -> np.ndarray:
    """One classical Runge-Kutta step of ``dt`` seconds with the force held constant.

    The same scheme as MuJoCo's RK4 integrator (which, like this, treats the damping
    explicitly), so the analytic plant and the MuJoCo plant differ only by rounding; the
    command is clipped to ``params.force_limit`` like MuJoCo's ``ctrlrange`` clips it.
    """
    state = np.asarray(state, dtype=float)
    k1 = state_derivative(state, force, params, configuration)
    k2 = state_derivative(state + 0.5 * dt * k1, force, params, configuration)
    k3 = state_derivative(state + 0.5 * dt * k2, force, params, configuration)
    k4 = state_derivative(state + dt * k3, force, params, configuration)
    return state + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def energy(
    state: np.ndarray, params: CartPoleParams = TABLE_I, configuration: str = "upright"
) -> np.ndarray:
    """Total mechanical energy (J), shape ``(...)``; potential zero at the hinge height.
    Conserved without force and damping; damping dissipates ``b x_dot^2 + c theta_dot^2`` W."""
    state = np.asarray(state, dtype=float)
    q = hinge_angle(state[..., 0], configuration)
    q_dot, x_dot = state[..., 1], state[..., 3]
    k = coefficients(params)
    kinetic = 0.5 * k.total_mass * x_dot**2 + k.first_moment * x_dot * q_dot * np.cos(q) + 0.5 * k.hinge_inertia * q_dot**2
    return kinetic + k.gravity_moment * np.cos(q)


@dataclasses.dataclass(frozen=True)
class LinearModel:
    """A continuous linear model ``x_dot = A x + B u, y = C x + D u``, paper state order.

    Attributes:
        A: (4, 4), B: (4, 1), C: (4, 4), D: (4, 1).
        configuration: ``upright`` or ``hanging``.
        params: the parameters it was linearised with.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    configuration: str
    params: CartPoleParams


def linearise(params: CartPoleParams = TABLE_I, configuration: str = "upright") -> LinearModel:
    """Linearisation at the equilibrium ``theta = 0`` of ``configuration``, in closed form.

    With ``s = +1`` upright and ``-1`` hanging (``cos q`` at the equilibrium), ``I`` the pendulum's
    inertia about the hinge, ``l`` its centre's distance (``rod_fraction``), ``det = (M+m) I -
    (m l)^2``, cart damping ``b`` and pivot damping ``c``::

        theta_ddot = ((M+m) (s m g l theta - c theta_dot) - s m l (F - b x_dot)) / det
        x_ddot     = (I (F - b x_dot) - s m l (s m g l theta - c theta_dot)) / det

    (with ``J = b = c = 0``: upright ``theta_ddot = ((M+m) g theta - F)/(M l)``, hanging
    ``theta_ddot = (F - (M+m) g theta)/(M l)``, both ``x_ddot = (F - m g theta)/M``).
    ``F`` is the applied force: valid for ``|F| < force_limit``. Dry friction
    (``cart_coulomb``) has no linearisation at rest and is left out.
    """
    s = 1.0 if check_configuration(configuration) == "upright" else -1.0
    M, m, g = params.M, params.m, params.g
    b, c = params.cart_damping, params.pivot_damping
    inertia, ml, lc = params.pendulum_inertia, params.first_moment, params.centre_distance
    det = (M + m) * inertia - ml**2
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[2, 3] = 1.0
    # Hinge: theta = q - offset, sin q ~ s theta, cos q ~ s.
    A[1, 0] = s * (M + m) * m * g * lc / det
    A[3, 0] = -(ml**2) * g / det
    # Damping, -c theta_dot on the hinge and -b x_dot on the cart, through H^-1 (entries
    # left at +0.0 without it, so that Table I's matrices keep their bits).
    if c:
        A[1, 1] = -(M + m) * c / det
        A[3, 1] = s * ml * c / det
    if b:
        A[1, 3] = s * ml * b / det
        A[3, 3] = -inertia * b / det
    B = np.zeros((4, 1))
    B[1, 0] = -s * ml / det
    B[3, 0] = inertia / det
    return LinearModel(A=A, B=B, C=np.eye(4), D=np.zeros((4, 1)), configuration=configuration, params=params)


def discretise(model: LinearModel, dt: float, *, method: str = "zoh") -> tuple[np.ndarray, np.ndarray]:
    """Discretise ``model`` with step ``dt`` (s) and the input held over the step.

    Args:
        method: ``zoh`` (exact, matrix exponential of ``[[A, B], [0, 0]]``), ``rk4`` (one
            classical Runge-Kutta step: what MuJoCo's RK4 does to a linear system) or
            ``euler`` (MuJoCo's semi-implicit Euler: velocities first, then positions with the
            new velocities; positions are state entries 0 and 2, velocities 1 and 3).

    Returns:
        ``(Ad, Bd)``, shapes (4, 4) and (4, 1).
    """
    a, b = model.A, model.B
    n = a.shape[0]
    if method == "zoh":
        from scipy.linalg import expm

        k = b.shape[1]
        aug = np.zeros((n + k, n + k))
        aug[:n, :n] = a
        aug[:n, n:] = b
        phi = expm(aug * dt)
        return phi[:n, :n], phi[:n, n:]
    if method == "rk4":
        ha = a * dt
        eye = np.eye(n)
        ad = eye + ha + ha @ ha / 2 + ha @ ha @ ha / 6 + ha @ ha @ ha @ ha / 24
        bd = dt * (eye + ha / 2 + ha @ ha / 6 + ha @ ha @ ha / 24) @ b
        return ad, bd
    if method == "euler":
        pos, vel = [0, 2], [1, 3]
        ad, bd = np.eye(n), np.zeros_like(b)
        ad[vel, :] += dt * a[vel, :]  # v+ = v + h (A_v x + B_v u)
        bd[vel, :] = dt * b[vel, :]
        ad[pos, :] += dt * ad[vel, :]  # p+ = p + h v+
        bd[pos, :] += dt * bd[vel, :]
        return ad, bd
    raise ValueError(f"method must be one of zoh, rk4, euler; got {method!r}")
