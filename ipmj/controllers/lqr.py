"""Linear quadratic regulator with the reference scaling of the paper's equation (11).

Gains come from the continuous algebraic Riccati equation of the analytic linearisation
(``ipmj.plant.equations``) of the chosen configuration, solved by SciPy exactly as python-control's
``lqr`` does without slycot (bit for bit, tested), without importing python-control: that
import is slow, and every worker process would pay for it. The controller itself only holds
numbers (no mujoco import).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.linalg

from ipmj.controllers.base import ControllerBase, check_finite
from ipmj.plant.equations import LinearModel

__all__ = ["LQRDesign", "lqr_design", "reference_gain", "LQRController"]


@dataclasses.dataclass(frozen=True)
class LQRDesign:
    """Attributes: K (4,) gain for ``u = -K x``; P (4, 4) Riccati solution; eigenvalues of
    A - B K (4,), 1/s; Q (4, 4); R (scalar)."""

    K: np.ndarray
    P: np.ndarray
    closed_loop_eigenvalues: np.ndarray
    Q: np.ndarray
    R: float


def lqr_design(lin: LinearModel, q_diag, r: float) -> LQRDesign:
    """The continuous LQR for ``lin`` with ``Q = diag(q_diag)`` and ``R = r``: P solves
    ``A'P + PA - PB R^-1 B'P + Q = 0`` (stabilising), ``K = R^-1 B'P`` (python-control's
    ``lqr``, operation for operation)."""
    q = np.diag(np.asarray(q_diag, dtype=float))
    rr = np.array([[float(r)]])
    p = scipy.linalg.solve_continuous_are(lin.A, lin.B, q, rr)
    k = np.linalg.solve(rr, lin.B.T @ p)
    e, _ = np.linalg.eig(lin.A - lin.B @ k)
    return LQRDesign(K=np.asarray(k).ravel(), P=np.asarray(p), closed_loop_eigenvalues=np.asarray(e),
                     Q=q, R=float(r))


def reference_gain(lin: LinearModel, k: np.ndarray, output_index: int) -> float:
    """Equation (11)'s N for output ``output_index``: ``N = -1 / (C (A - B K)^-1 B)``.

    It makes the DC gain from r to the output 1. Returns ``inf`` where the closed loop's DC
    gain to that output is zero (the cart velocity: any constant input ends at rest).
    """
    c = np.zeros((1, 4))
    c[0, output_index] = 1.0
    acl = lin.A - lin.B @ np.asarray(k, dtype=float).reshape(1, 4)
    dc = float(-(c @ np.linalg.solve(acl, lin.B))[0, 0])
    return math.inf if abs(dc) < 1e-12 else 1.0 / dc


class LQRController(ControllerBase):
    """State feedback ``u = -K x + N r`` (position), or ``u = -K (x - x_ref)`` (velocity).

    Args:
        K: gain (4,) in the paper's state order.
        N: reference scaling of equation (11) for a position reference.
        task_output: ``position`` (reference is the cart position, ``u = -K x + N r``) or
            ``velocity``: equation (11) cannot track a velocity (N is infinite), so the
            reference state ``[0, 0, integral of r, r]`` is tracked instead.
        sample_time: s, to integrate the velocity reference.
    """

    name = "lqr"

    def __init__(self, K, *, N: float = 0.0, task_output: str = "position", sample_time: float = 0.001) -> None:
        k = np.asarray(K, dtype=float).ravel()
        if k.shape != (4,) or not np.all(np.isfinite(k)):
            raise ValueError(f"K must be 4 finite numbers, got {K!r}")
        if task_output not in ("position", "velocity"):
            raise ValueError(f"task_output must be 'position' or 'velocity', got {task_output!r}")
        self.K = k
        self.N = check_finite("N", N) if task_output == "position" else 0.0
        self.task_output = task_output
        self.dt = sample_time
        self._k = tuple(float(v) for v in k)
        self.signal_names = ("lqr_reference_position",) if task_output == "velocity" else ()
        self.reset()

    def reset(self) -> None:
        self._x_ref = 0.0

    def __call__(self, t: float, state: np.ndarray, reference: float) -> float:
        k0, k1, k2, k3 = self._k
        if self.task_output == "position":
            return -(k0 * state[0] + k1 * state[1] + k2 * state[2] + k3 * state[3]) + self.N * reference
        u = -(k0 * state[0] + k1 * state[1] + k2 * (state[2] - self._x_ref) + k3 * (state[3] - reference))
        self._x_ref += reference * self.dt
        return u

    def signals(self) -> tuple[float, ...]:
        return (self._x_ref,) if self.task_output == "velocity" else ()

    def sample_times(self) -> tuple[float, ...]:
        """The velocity task integrates its reference at ``sample_time``; the position task
        does not depend on it."""
        return (self.dt,) if self.task_output == "velocity" else ()

    def describe(self) -> dict:
        return {"name": self.name, "K": self.K.tolist(), "N": self.N, "task_output": self.task_output}
