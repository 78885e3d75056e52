"""The paper's own model and numbers, as printed, kept as data to compare against.

Nothing here is used to simulate the testbed's plant: these are the printed equations
(1)-(7), the reported LQR gain and the PID gains of Tables II and III, so that
``ipmj.paper.assessment`` can compute the errata listed in docs/design.md rather than state them.
State order ``[theta, theta_dot, x, x_dot]``; the paper's ``theta`` is measured from the
pendulum hanging down, positive moving the bob towards -x (see ``paper_lagrangian``).
"""

from __future__ import annotations

import numpy as np

from ipmj.plant.parameters import TABLE_I, CartPoleParams

__all__ = [
    "LQR_Q_DIAG",
    "LQR_R",
    "K_REPORTED",
    "PID_TABLE_II",
    "PID_TABLE_III",
    "printed_A",
    "printed_B",
    "eq6_accelerations",
    "eq6_extra_terms",
    "lagrangian_accelerations",
]

#: Section VI: Q = diag(1, 9, 230, 180), R = 1.5.
LQR_Q_DIAG = (1.0, 9.0, 230.0, 180.0)
LQR_R = 1.5
#: Section VI: "The LQR gain was obtained as K = [2.0960 -1.2221 12.3828 12.7813]".
K_REPORTED = (2.0960, -1.2221, 12.3828, 12.7813)

#: Table II, PID constants for cart position control (section VI.A).
PID_TABLE_II = {
    "position": {"kp": 0.6, "ki": 16.0, "kd": 10.0},
    "velocity": {"kp": 10.0, "ki": 8.9, "kd": 0.009},
}
#: Table III, PID constants for cart position and pendulum angle control (section VI.B).
PID_TABLE_III = {
    "angle": {"kp": 6.9, "ki": 0.009, "kd": 1.4},
    "position": {"kp": 1.0, "ki": 18.0, "kd": 1.0},
}


def printed_A(params: CartPoleParams = TABLE_I) -> np.ndarray:
    """The A matrix of equation (7) exactly as printed (note ``A[1,0]`` has no g), (4, 4)."""
    M, m, l, g = params.M, params.m, params.l, params.g
    return np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-(M + m) / (M * l), 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [-g * m / M, 0.0, 0.0, 0.0],
        ]
    )


def printed_B(params: CartPoleParams = TABLE_I) -> np.ndarray:
    """The B matrix of equation (7) as printed, (4, 1)."""
    return np.array([[0.0], [1.0 / (params.M * params.l)], [0.0], [1.0 / params.M]])


def _split(state: np.ndarray):
    state = np.asarray(state, dtype=float)
    return state[..., 0], state[..., 1], state[..., 2], state[..., 3]


def eq6_accelerations(
    state: np.ndarray, force: np.ndarray | float, params: CartPoleParams = TABLE_I
) -> np.ndarray:
    """``[theta_ddot, x_ddot]`` of equation (6) as printed, shape ``(..., 2)``."""
    th, th_d, _x, x_d = _split(state)
    M, m, l, g = params.M, params.m, params.l, params.g
    s, c = np.sin(th), np.cos(th)
    F = np.asarray(force, dtype=float)
    x_dd = ((F - m * l * th_d**2 * s) * l - m * g * l * s * c - m * l * x_d * th_d * s * c) / (
        l * (M + m) - m * l * c**2
    )
    th_dd = (m * l * c * (F - m * l * th_d**2 * s) + (-m * g * l * s - m * l * x_d * th_d * s) * (M + m)) / (
        (M + m) * m * l**2 - (m * l) ** 2 * c**2
    )
    return np.stack(np.broadcast_arrays(th_dd, x_dd), axis=-1)


def lagrangian_accelerations(
    state: np.ndarray, force: np.ndarray | float, params: CartPoleParams = TABLE_I
) -> np.ndarray:
    """``[theta_ddot, x_ddot]`` that the paper's Lagrangian (1) really gives, ``(..., 2)``.

    From ``L = 1/2 (M+m) x_dot^2 - m l x_dot theta_dot cos(theta) + 1/2 m l^2 theta_dot^2
    + m g l cos(theta)`` with a generalised force F on x: equations (3) and (5) solved
    together. Its equilibrium ``theta = 0`` is the pendulum hanging down.
    """
    th, th_d, _x, _x_d = _split(state)
    M, m, l, g = params.M, params.m, params.l, params.g
    s, c = np.sin(th), np.cos(th)
    F = np.asarray(force, dtype=float)
    x_dd = ((F - m * l * th_d**2 * s) * l - m * g * l * s * c) / (l * (M + m) - m * l * c**2)
    th_dd = (m * l * c * (F - m * l * th_d**2 * s) - m * g * l * s * (M + m)) / (
        (M + m) * m * l**2 - (m * l) ** 2 * c**2
    )
    return np.stack(np.broadcast_arrays(th_dd, x_dd), axis=-1)


def eq6_extra_terms(state: np.ndarray, params: CartPoleParams = TABLE_I) -> np.ndarray:
    """The ``x_dot theta_dot`` terms that equation (6) has and the Lagrangian (1) does not.

    ``[theta_ddot, x_ddot]`` contributions, shape ``(..., 2)``: numerators
    ``-(M+m) m l x_dot theta_dot sin(theta)`` and ``-m l x_dot theta_dot sin(theta) cos(theta)``
    over the printed denominators.
    """
    th, th_d, _x, x_d = _split(state)
    M, m, l = params.M, params.m, params.l
    s, c = np.sin(th), np.cos(th)
    x_dd = -m * l * x_d * th_d * s * c / (l * (M + m) - m * l * c**2)
    th_dd = -(M + m) * m * l * x_d * th_d * s / ((M + m) * m * l**2 - (m * l) ** 2 * c**2)
    return np.stack(np.broadcast_arrays(th_dd, x_dd), axis=-1)
