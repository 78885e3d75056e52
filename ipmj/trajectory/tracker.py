"""The tracker: a time-varying LQR along the plan, then the infinite-horizon LQR at the goal.

At each tick ``k`` of the plan the analytic model (``ipmj.plant.equations``, no force limit) is
linearised at the plan's state and force, ``A_k = df/dx``, ``B_k = df/dF`` (central
differences of ``state_derivative``), and discretised at the tick with the force held
(zero-order hold: the matrix exponential). The discrete Riccati recursion runs backward from
the terminal cost ``P_K``, the discrete algebraic Riccati equation's solution at the goal::

    K_k = (R + B_k' P_{k+1} B_k)^-1 B_k' P_{k+1} A_k,   P_k = Q + A_k' P_{k+1} (A_k - B_k K_k)

with the running cost ``Q`` and ``P_K`` from the hold's ``Q_hold`` (``Q`` with its cart weights
scaled by ``hold_x``: the hold may keep the cart stiffer than the tracker follows the plan),
so that where the plan ends at rest at the goal the last gains are the hold's stationary
(``dlqr``) gain.

The force at tick ``k < K`` is ``F_k - K_k (x - x_k)``; from ``K`` on, the hold's
``b v_goal(t) - K_inf (x - goal(t))`` with ``K_inf`` the infinite-horizon gain of the goal's
linearisation, the goal ramping from the plan's end to the reference; both are saturated at
the plant's limit (``ipmj.trajectory.step``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.linalg

from ipmj.plant.equations import discretise, linearise, state_derivative
from ipmj.plant.parameters import CartPoleParams
from ipmj.trajectory.plan import Plan

__all__ = ["TrackerDesign", "design_tracker", "jacobians", "zoh", "linearised_plan", "STEP"]

#: The central differences' step, relative to ``1 + |value|`` (the error is of its square).
STEP = 1e-6


@dataclasses.dataclass(frozen=True)
class TrackerDesign:
    """Attributes:
        plan: the ``Plan`` followed.
        gains: (K, 4) the time-varying gain of each tick, N per state unit.
        hold_gain: (4,) the infinite-horizon gain at the goal.
        damping: N s/m, the design plant's cart damping (the hold's force is it times the
            goal's speed).
        Q: (4, 4), R: the weights (state units^-2, N^-2); Q_hold: (4, 4) the hold's.
        force_limit: N, the saturation (the plant's limit).
        reference: the task's reference (m or m/s); ramp: s the hold takes to bring the cart
            from the plan's end to a position reference (``ipmj.trajectory.step``).
    """

    plan: Plan
    gains: np.ndarray
    hold_gain: np.ndarray
    damping: float
    Q: np.ndarray
    R: float
    force_limit: float
    Q_hold: np.ndarray
    reference: float = 0.0
    ramp: float = 1.0


def jacobians(states: np.ndarray, forces: np.ndarray, params: CartPoleParams,
              configuration: str) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)``, shapes (K, 4, 4) and (K, 4, 1): the continuous Jacobians of the analytic
    model without force limit at ``states`` (K, 4) and ``forces`` (K,)."""
    p = params.replace(force_limit=math.inf)
    x = np.asarray(states, dtype=float)
    u = np.asarray(forces, dtype=float)
    a = np.empty(x.shape[:-1] + (4, 4))
    for j in range(4):
        h = STEP * (1.0 + np.abs(x[..., j]))
        up, down = x.copy(), x.copy()
        up[..., j] += h
        down[..., j] -= h
        a[..., :, j] = (state_derivative(up, u, p, configuration)
                        - state_derivative(down, u, p, configuration)) / (2.0 * h)[..., None]
    h = STEP * (1.0 + np.abs(u))
    b = ((state_derivative(x, u + h, p, configuration) - state_derivative(x, u - h, p, configuration))
         / (2.0 * h)[..., None])[..., None]
    return a, b


def zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Bd)`` of continuous ``a`` (..., 4, 4), ``b`` (..., 4, 1) with the input held over
    ``dt`` s: the exponential of ``[[A, B], [0, 0]] dt``."""
    n, m = a.shape[-1], b.shape[-1]
    aug = np.zeros(a.shape[:-2] + (n + m, n + m))
    aug[..., :n, :n] = a
    aug[..., :n, n:] = b
    phi = scipy.linalg.expm(aug * dt)
    return phi[..., :n, :n], phi[..., :n, n:]


#: The plans' discretised linearisations, kept for the last 128 plans (a tune visits up to 72, 9 margins
#: times 8 bands; each a few MB at most): they depend on the plan
#: and the design plant, not the weights, so a tune's candidates of one plan share them.
_LINEARISED: dict[tuple[int, CartPoleParams], tuple[Plan, np.ndarray, np.ndarray]] = {}
_LINEARISED_KEPT = 128


def linearised_plan(plan: Plan, params: CartPoleParams) -> tuple[np.ndarray, np.ndarray]:
    """``zoh(jacobians(...))`` along ``plan`` on ``params``: (K, 4, 4) and (K, 4, 1), read-only,
    computed once per plan object and plant."""
    key = (id(plan), params)
    kept = _LINEARISED.get(key)
    if kept is not None and kept[0] is plan:
        return kept[1], kept[2]
    a, b = zoh(*jacobians(plan.states[:-1], plan.forces, params, plan.configuration), plan.dt)
    a.setflags(write=False)
    b.setflags(write=False)
    if len(_LINEARISED) >= _LINEARISED_KEPT:
        _LINEARISED.pop(next(iter(_LINEARISED)))
    _LINEARISED[key] = (plan, a, b)
    return a, b


def _gain(a: np.ndarray, b: np.ndarray, p: np.ndarray, r: float) -> np.ndarray:
    btp = b.T @ p
    return np.linalg.solve(r + btp @ b, btp @ a)


def design_tracker(plan: Plan, params: CartPoleParams, q_diag, r: float, *, force_limit: float,
                   ramp: float = 1.0, hold_x: float = 1.0) -> TrackerDesign:
    """The tracker (module docstring) of ``plan`` on the design plant ``params`` with ``Q =
    diag(q_diag)`` (4 positive weights, paper order) and ``R = r`` (> 0); ``force_limit``: N;
    ``ramp``: s (> 0) from the plan's end to a position reference; ``hold_x`` (> 0): the hold's
    cart weights over the tracker's."""
    q_diag = np.asarray(q_diag, dtype=float)
    if q_diag.shape != (4,) or not np.all(np.isfinite(q_diag)) or np.any(q_diag <= 0):
        raise ValueError(f"q_diag must be 4 positive finite weights, got {q_diag.tolist()!r}")
    if not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0):
        raise ValueError(f"r must be a positive finite weight, got {r!r}")
    if not (isinstance(hold_x, (int, float)) and math.isfinite(hold_x) and hold_x > 0):
        raise ValueError(f"hold_x must be a positive finite factor, got {hold_x!r}")
    if not (isinstance(ramp, (int, float)) and math.isfinite(ramp) and ramp > 0):
        raise ValueError(f"ramp must be a positive finite number of seconds, got {ramp!r}")
    q = np.diag(q_diag)
    q_hold = np.diag(q_diag * np.array([1.0, 1.0, hold_x, hold_x]))
    dt = plan.dt
    lin = linearise(params, plan.configuration)
    ad_goal, bd_goal = discretise(lin, dt, method="zoh")
    p = scipy.linalg.solve_discrete_are(ad_goal, bd_goal, q_hold, np.array([[r]]))
    hold_gain = _gain(ad_goal, bd_goal, p, r).ravel()
    a, b = linearised_plan(plan, params)
    gains = np.empty((plan.ticks, 4))
    for k in range(plan.ticks - 1, -1, -1):
        kk = _gain(a[k], b[k], p, r)
        gains[k] = kk.ravel()
        p = q + a[k].T @ p @ (a[k] - b[k] @ kk)
        p = 0.5 * (p + p.T)
    from ipmj.problem.tasks import task as get_task

    return TrackerDesign(plan=plan, gains=gains, hold_gain=hold_gain, damping=float(params.cart_damping), Q=q, R=float(r),
                         force_limit=float(force_limit), Q_hold=q_hold, reference=float(get_task(plan.task).reference.amplitude),
                         ramp=float(ramp))
