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

import numpy as np

from ipmj.plant.parameters import TABLE_I, CartPoleParams, check_configuration

__all__ = [
    "LinearModel",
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


def mass_matrix(q: np.ndarray | float, params: CartPoleParams = TABLE_I) -> np.ndarray:
    """Mass matrix ``H(q)``, shape ``(..., 2, 2)``, order ``[x, q]``; kg and kg m, kg m^2."""
    q = np.asarray(q, dtype=float)
    c = params.m * params.l * np.cos(q)
    out = np.empty(q.shape + (2, 2))
    out[..., 0, 0] = params.M + params.m
    out[..., 0, 1] = c
    out[..., 1, 0] = c
    out[..., 1, 1] = params.pendulum_inertia
    return out


def bias_force(
    q: np.ndarray | float, q_dot: np.ndarray | float, params: CartPoleParams = TABLE_I
) -> np.ndarray:
    """Coriolis, centrifugal and gravity terms ``b(q, q_dot)``, shape ``(..., 2)``; N and N m.

    Same sign convention as MuJoCo's ``qfrc_bias``: ``H qacc + b = applied force``.
    """
    q, q_dot = np.broadcast_arrays(np.asarray(q, dtype=float), np.asarray(q_dot, dtype=float))
    s = np.sin(q)
    out = np.empty(q.shape + (2,))
    out[..., 0] = -params.m * params.l * q_dot**2 * s
    out[..., 1] = -params.m * params.g * params.l * s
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
    Solves ``H [x_ddot, q_ddot] = [F, 0] - b + p`` in closed form (Cramer's rule), with the
    viscous damping ``p`` (``passive_force``); ``cart_coulomb`` is not modelled.
    """
    state = np.asarray(state, dtype=float)
    q = hinge_angle(state[..., 0], configuration)
    q_dot = state[..., 1]
    force = np.asarray(applied_force(force, params), dtype=float)
    s, c = np.sin(q), np.cos(q)
    ml = params.m * params.l
    h00 = params.M + params.m
    h01 = ml * c
    h11 = params.pendulum_inertia
    r0 = force + ml * q_dot**2 * s  # [F, 0] - b + p
    r1 = params.m * params.g * params.l * s
    # Zero damping adds nothing, not even a signed zero: Table I's accelerations keep their bits.
    if params.cart_damping:
        r0 = r0 - params.cart_damping * state[..., 3]
    if params.pivot_damping:
        r1 = r1 - params.pivot_damping * q_dot
    det = h00 * h11 - h01 * h01
    out = np.empty(np.broadcast_shapes(q.shape, force.shape) + (2,))
    out[..., 0] = (h00 * r1 - h01 * r0) / det
    out[..., 1] = (h11 * r0 - h01 * r1) / det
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
    kinetic = (
        0.5 * (params.M + params.m) * x_dot**2
        + params.m * params.l * x_dot * q_dot * np.cos(q)
        + 0.5 * params.pendulum_inertia * q_dot**2
    )
    return kinetic + params.m * params.g * params.l * np.cos(q)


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

    With ``s = +1`` upright and ``-1`` hanging (``cos q`` at the equilibrium), ``I = m l^2 + J``,
    ``det = (M+m) I - (m l)^2``, cart damping ``b`` and pivot damping ``c``::

        theta_ddot = ((M+m) (s m g l theta - c theta_dot) - s m l (F - b x_dot)) / det
        x_ddot     = (I (F - b x_dot) - s m l (s m g l theta - c theta_dot)) / det

    (with ``J = b = c = 0``: upright ``theta_ddot = ((M+m) g theta - F)/(M l)``, hanging
    ``theta_ddot = (F - (M+m) g theta)/(M l)``, both ``x_ddot = (F - m g theta)/M``).
    ``F`` is the applied force: valid for ``|F| < force_limit``. Dry friction
    (``cart_coulomb``) has no linearisation at rest and is left out.
    """
    s = 1.0 if check_configuration(configuration) == "upright" else -1.0
    M, m, l, g = params.M, params.m, params.l, params.g
    b, c = params.cart_damping, params.pivot_damping
    inertia = params.pendulum_inertia
    det = (M + m) * inertia - (m * l) ** 2
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[2, 3] = 1.0
    # Hinge: theta = q - offset, sin q ~ s theta, cos q ~ s.
    A[1, 0] = s * (M + m) * m * g * l / det
    A[3, 0] = -((m * l) ** 2) * g / det
    # Damping, -c theta_dot on the hinge and -b x_dot on the cart, through H^-1 (entries
    # left at +0.0 without it, so that Table I's matrices keep their bits).
    if c:
        A[1, 1] = -(M + m) * c / det
        A[3, 1] = s * m * l * c / det
    if b:
        A[1, 3] = s * m * l * b / det
        A[3, 3] = -inertia * b / det
    B = np.zeros((4, 1))
    B[1, 0] = -s * m * l / det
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
