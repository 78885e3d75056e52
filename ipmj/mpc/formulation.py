"""Linear MPC of the cart-pole as one condensed, box-constrained QP (built once per design).

The prediction model is the linearisation of the run's configuration (``ipmj.plant.equations``),
discretised by zero-order hold at the MPC's period ``h`` (a whole number of 1 ms ticks), in
error coordinates ``e = x - x_ref`` (paper state order ``[theta, theta_dot, x, x_dot]``):
``x_ref = [0, 0, r, 0]`` for a position reference ``r`` (the position and balance tasks), and
``[0, 0, integral of r, r]`` for a velocity reference (as ``ipmj.controllers.lqr`` tracks one).
For a position reference the state gains the integral of the cart's position error,
``xi_{k+1} = xi_k + h e_x``: integral action, so that a constant force the model leaves out (dry
friction, a biased motor) leaves no steady-state error. (A velocity's tracked position error
is already that integral.)

Over ``N`` steps of ``z = [e, xi]``, with ``z_{k+1} = A z_k + B u_k`` and the cost

    sum_{k<N} (z_k' Q z_k + R u_k^2) + z_N' P z_N,    P from the discrete Riccati equation,

the predicted states are ``Z = Phi z_0 + Gamma U``, and the forces ``U`` (N,) solve

    minimise 1/2 U' H U + (G z_0)' U   subject to   -F <= U <= F

with ``H = Gamma' Qbar Gamma + R I`` and ``G = Gamma' Qbar Phi`` (``Qbar = blockdiag(Q, ..., Q,
P)``), ``F`` the actuator limit (N). Without the constraint the first force is the discrete LQR's
``-K z_0``: the terminal cost makes the horizon's tail that of the infinite one. Nor does the
constraint act where the unconstrained plan ``U = L z_0`` (``L = -H^-1 G``) stays inside the
box: that plan is then the QP's solution (its gradient vanishes), so the compiled tick forms it
first and calls the solver only when it leaves the box.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.linalg

from ipmj.plant.equations import LinearModel

__all__ = ["MPCDesign", "design_mpc", "discretise", "TICK"]

#: The control tick, s: the MPC's period is a whole number of them.
TICK = 0.001


@dataclasses.dataclass(frozen=True)
class MPCDesign:
    """A condensed MPC (module docstring).

    Attributes:
        H: (N, N) the QP's Hessian; G: (N, nz) its linear term's map from ``z_0``.
        A: (nz, nz), B: (nz, 1) the discrete prediction model; P: (nz, nz) its terminal cost.
        K: (nz,) the discrete LQR gain of the same Q, R (the unconstrained MPC's law).
        L: (N, nz) the unconstrained plan's map, ``-H^-1 G``: its first row is ``-K``.
        horizon: N, steps; period_ticks: ticks per step; force_limit: F, N (``inf``: none).
        integral: whether ``z`` holds the integral state (position references).
    """

    H: np.ndarray
    G: np.ndarray
    A: np.ndarray
    B: np.ndarray
    P: np.ndarray
    K: np.ndarray
    L: np.ndarray
    horizon: int
    period_ticks: int
    force_limit: float
    integral: bool

    @property
    def period(self) -> float:
        """The MPC's period, s."""
        return self.period_ticks * TICK


def discretise(lin: LinearModel, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order hold of ``lin``'s ``(A, B)`` over ``period`` s: ``expm([[A, B], [0, 0]] h)``."""
    n = lin.A.shape[0]
    block = np.zeros((n + 1, n + 1))
    block[:n, :n], block[:n, n:] = lin.A, lin.B
    e = scipy.linalg.expm(block * period)
    return e[:n, :n], e[:n, n:]


def _whole(name: str, value, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be a whole number of at least {minimum}, got {value!r}")
    return int(value)


def design_mpc(lin: LinearModel, *, velocity: bool, q_diag, q_integral: float, r: float, horizon: int,
               period_ticks: int, force_limit: float) -> MPCDesign:
    """The condensed MPC of ``lin`` (module docstring). ``velocity``: a velocity reference (no
    integral state); ``q_diag`` (4,) the error state's weights (per squared unit of each state),
    ``q_integral`` the integral's (per (m s)^2), ``r`` the force's (per N^2);
    ``horizon`` steps of ``period_ticks`` ticks; ``force_limit`` N. ``ValueError`` naming the
    bad argument: weights not positive (``r``, and ``q_integral`` for a position reference) or
    negative (the state's), a horizon or period
    not a positive whole number, a model the weights cannot stabilise (no Riccati solution)."""
    horizon = _whole("horizon", horizon)
    period_ticks = _whole("period_ticks", period_ticks)
    q = np.asarray(q_diag, dtype=float).ravel()
    if q.shape != (4,) or not np.all(np.isfinite(q)) or np.any(q < 0):
        raise ValueError(f"q_diag must be 4 finite weights >= 0, got {q_diag!r}")
    if not (isinstance(r, (int, float, np.floating)) and math.isfinite(r) and r > 0):
        raise ValueError(f"r must be a finite weight > 0 (R positive definite), got {r!r}")
    if not velocity and not (isinstance(q_integral, (int, float, np.floating)) and math.isfinite(q_integral)
                             and q_integral > 0):
        # 0 would leave the integral state unweighted: no integral action, silently.
        raise ValueError(f"q_integral must be a finite weight > 0 (a position reference's integral action), "
                         f"got {q_integral!r}")
    if not (force_limit > 0):
        raise ValueError(f"force_limit must be positive (N), got {force_limit!r}")
    h = period_ticks * TICK
    ad, bd = discretise(lin, h)
    if velocity:
        a, b, qz = ad, bd, np.diag(q)
    else:
        a = np.zeros((5, 5))
        a[:4, :4], a[4, 2], a[4, 4] = ad, h, 1.0
        b = np.vstack([bd, [[0.0]]])
        qz = np.diag([*q, float(q_integral)])
    rr = np.array([[float(r)]])
    try:
        p = scipy.linalg.solve_discrete_are(a, b, qz, rr)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(f"the weights q_diag={q.tolist()}, q_integral={q_integral!r} give no stabilising "
                         f"Riccati solution for this model: {exc}") from None
    k = np.linalg.solve(rr + b.T @ p @ b, b.T @ p @ a).ravel()
    nz = a.shape[0]
    phi = np.zeros((horizon * nz, nz))
    gamma = np.zeros((horizon * nz, horizon))
    power, pushed = np.eye(nz), [b.ravel()]  # pushed[k] = A^k B
    for _ in range(1, horizon):
        pushed.append(a @ pushed[-1])
    for i in range(horizon):  # z_{i+1} = A^{i+1} z_0 + sum_{j<=i} A^{i-j} B u_j
        power = a @ power
        phi[i * nz:(i + 1) * nz] = power
        for j in range(i + 1):
            gamma[i * nz:(i + 1) * nz, j] = pushed[i - j]
    qbar = scipy.linalg.block_diag(*([qz] * (horizon - 1) + [p]))
    hess = gamma.T @ qbar @ gamma + float(r) * np.eye(horizon)
    hess = 0.5 * (hess + hess.T)
    # z_0's own cost term is a constant: it changes no force.
    lin_term = gamma.T @ qbar @ phi
    try:
        plan_map = -scipy.linalg.cho_solve(scipy.linalg.cho_factor(hess), lin_term)
    except np.linalg.LinAlgError:
        raise ValueError(f"the weights q_diag={q.tolist()}, q_integral={q_integral!r}, r={r!r} over horizon "
                         f"{horizon} give a QP Hessian that is not positive definite in float64 (its "
                         f"condition number is beyond 1e16): weights closer together or a shorter horizon") from None
    return MPCDesign(H=hess, G=lin_term, A=a, B=b, P=p, K=k, L=plan_map, horizon=horizon, period_ticks=period_ticks,
                     force_limit=float(force_limit), integral=not velocity)
