"""Section III's control assessment, and the errata of the paper's equations, computed.

``assess`` gives ranks, eigenvalues and a stability verdict of a linearisation; ``errata``
compares the paper's printed model and gains (``ipmj.paper.printed``) with the Lagrange model of
``ipmj.plant.equations``. Nothing in the errata is typed in: every number comes from the code.
"""

from __future__ import annotations

import math
from typing import Any

import control
import numpy as np

from ipmj.paper import printed as paper
from ipmj.plant.equations import LinearModel, linearise
from ipmj.plant.parameters import TABLE_I, CartPoleParams

__all__ = ["stability_verdict", "assess", "errata", "pid_x_only_closed_loop", "STABILITY_TOL"]

#: Real parts within this of zero (1/s) count as on the imaginary axis.
STABILITY_TOL = 1e-9


def stability_verdict(eigenvalues: np.ndarray, *, tol: float = STABILITY_TOL) -> str:
    """``asymptotically stable``, ``not asymptotically stable`` (poles on the axis) or ``unstable``."""
    re = np.real(np.asarray(eigenvalues))
    if np.any(re > tol):
        return "unstable"
    if np.any(re > -tol):
        return "not asymptotically stable"
    return "asymptotically stable"


def _eig(a: np.ndarray) -> np.ndarray:
    ev = np.linalg.eigvals(a)
    return ev[np.lexsort((np.imag(ev), -np.real(ev)))]


def assess(params: CartPoleParams = TABLE_I, configuration: str = "upright") -> dict[str, Any]:
    """Section III for one configuration: the linear model, ranks, eigenvalues, verdict.

    Returns a dict with ``A, B, C, D`` (nested lists), ``controllability_rank``,
    ``observability_rank`` (python-control's ``ctrb``/``obsv``), ``eigenvalues``
    (1/s, as ``[re, im]`` pairs) and ``verdict``.
    """
    lin = linearise(params, configuration)
    ev = _eig(lin.A)
    return {
        "configuration": configuration,
        "params": params.as_dict(),
        "A": lin.A.tolist(),
        "B": lin.B.tolist(),
        "C": lin.C.tolist(),
        "D": lin.D.tolist(),
        "controllability_rank": int(np.linalg.matrix_rank(control.ctrb(lin.A, lin.B))),
        "observability_rank": int(np.linalg.matrix_rank(control.obsv(lin.A, lin.C))),
        "eigenvalues": [[float(e.real), float(e.imag)] for e in ev],
        "verdict": stability_verdict(ev),
    }


def pid_x_only_closed_loop(lin: LinearModel, kp: float, ki: float, kd: float) -> np.ndarray:
    """Closed-loop matrix (5, 5) of an ideal PID on the cart position alone.

    ``u = kp e + ki z + kd de/dt`` with ``e = r - x``, ``z_dot = e``: state
    ``[theta, theta_dot, x, x_dot, z]``, reference 0.
    """
    a = np.zeros((5, 5))
    a[:4, :4] = lin.A
    gain_row = np.array([0.0, 0.0, -kp, -kd, ki])
    a[:4, :] += lin.B @ gain_row[None, :]
    a[4, 2] = -1.0
    return a


def _lqr(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    k, _s, _e = control.lqr(a, b, np.diag(paper.LQR_Q_DIAG), paper.LQR_R)
    return np.asarray(k).ravel()


def errata(params: CartPoleParams = TABLE_I) -> dict[str, Any]:
    """The paper's errata, computed (docs/design.md, "What the paper's equations really describe").

    Returns a dict of findings, each with the numbers behind it and a one-line ``finding``.
    """
    pointmass = params.replace(bob_inertia=1e-300)  # the paper's bob has no inertia of its own
    M, m, l, g = params.M, params.m, params.l, params.g
    hanging, upright = linearise(params, "hanging"), linearise(params, "upright")

    # 1. The Lagrangian (1): linearise its equations at theta = 0 by central differences.
    h = 1e-6
    jac = np.zeros((4, 5))
    for i in range(5):
        dz = np.zeros(5)
        dz[i] = h
        fp = _paper_rhs(dz, params)
        fm = _paper_rhs(-dz, params)
        jac[:, i] = (fp - fm) / (2 * h)
    a_lagr, b_lagr = jac[:, :4], jac[:, 4:]
    ev_lagr = _eig(a_lagr)
    hanging_pm = linearise(pointmass, "hanging")
    lagrangian = {
        "A_of_eq1": a_lagr.tolist(),
        "A10": float(a_lagr[1, 0]),
        "A10_expected_hanging": -(M + m) * g / (M * l),
        "max_abs_difference_from_hanging_model": float(
            max(np.abs(a_lagr - hanging_pm.A).max(), np.abs(b_lagr - hanging_pm.B).max())
        ),
        "eigenvalues": [[float(e.real), float(e.imag)] for e in ev_lagr],
        "verdict": stability_verdict(ev_lagr, tol=1e-6),
        "finding": (
            "The Lagrangian (1) has +m g l cos(theta): its equilibrium theta = 0 is the pendulum "
            "hanging down (a gantry crane), not upright; its linearisation is not unstable."
        ),
    }

    # 2. The printed A drops g in A[1,0].
    a_printed = paper.printed_A(params)
    printed = {
        "A_printed": a_printed.tolist(),
        "A_derived_hanging": hanging_pm.A.tolist(),
        "A10_printed": float(a_printed[1, 0]),
        "A10_derived": float(hanging_pm.A[1, 0]),
        "ratio_derived_over_printed": float(hanging_pm.A[1, 0] / a_printed[1, 0]),
        "other_entries_max_abs_difference": float(
            np.abs(np.delete(a_printed.ravel(), 4) - np.delete(hanging_pm.A.ravel(), 4)).max()
        ),
        "B_max_abs_difference": float(np.abs(paper.printed_B(params) - hanging_pm.B).max()),
        "finding": "The printed A[1,0] = -(M+m)/(M l) drops g: the derived entry is g times it.",
    }

    # 3. Equation (6) has x_dot*theta_dot terms that (1) does not produce.
    rng = np.random.default_rng(6)
    states = rng.uniform([-1.0, -3.0, -1.0, -2.0], [1.0, 3.0, 1.0, 2.0], size=(1000, 4))
    forces = rng.uniform(-10.0, 10.0, size=1000)
    diff = paper.eq6_accelerations(states, forces, params) - paper.lagrangian_accelerations(states, forces, params)
    extra = paper.eq6_extra_terms(states, params)
    still = states.copy()
    still[:, 3] = 0.0  # no cart velocity: the extra terms vanish
    diff_still = paper.eq6_accelerations(still, forces, params) - paper.lagrangian_accelerations(still, forces, params)
    eq6 = {
        "max_abs_eq6_minus_eq1": float(np.abs(diff).max()),
        "max_abs_difference_minus_extra_terms": float(np.abs(diff - extra).max()),
        "max_abs_difference_at_zero_cart_velocity": float(np.abs(diff_still).max()),
        "extra_terms": [
            "x_ddot numerator: - m l x_dot theta_dot sin(theta) cos(theta)",
            "theta_ddot numerator: - (M+m) m l x_dot theta_dot sin(theta)",
        ],
        "finding": (
            "Equation (6) adds x_dot*theta_dot terms that the Lagrangian (1) does not give; "
            "they are the whole difference between (6) and (1)."
        ),
    }

    # 4. The reported K is not the LQR solution of the printed matrices.
    k_rep = np.asarray(paper.K_REPORTED)
    k_printed = _lqr(a_printed, paper.printed_B(params))
    k_hanging = _lqr(hanging.A, hanging.B)
    k_upright = _lqr(upright.A, upright.B)
    flip = np.diag([-1.0, -1.0, 1.0, 1.0])  # theta measured the other way round
    closed = {
        "hanging": _eig(hanging.A - hanging.B @ k_rep[None, :]),
        "upright": _eig(upright.A - upright.B @ k_rep[None, :]),
        "upright_theta_flipped": _eig(upright.A - upright.B @ (k_rep @ flip)[None, :]),
        "printed": _eig(a_printed - paper.printed_B(params) @ k_rep[None, :]),
    }
    gain = {
        "K_reported": k_rep.tolist(),
        "K_lqr_printed_A_B": k_printed.tolist(),
        "K_lqr_hanging": k_hanging.tolist(),
        "K_lqr_upright": k_upright.tolist(),
        "sqrt_Q33_over_R": math.sqrt(paper.LQR_Q_DIAG[2] / paper.LQR_R),
        # Which entries of the reported K agree (to 1e-3, in magnitude) with each LQR gain.
        "matching_entries": {
            name: [int(i) for i in np.flatnonzero(np.abs(np.abs(k) - np.abs(k_rep)) < 1e-3)]
            for name, k in (("printed", k_printed), ("hanging", k_hanging), ("upright", k_upright))
        },
        "closed_loop_eigenvalues": {
            name: [[float(e.real), float(e.imag)] for e in ev] for name, ev in closed.items()
        },
        "closed_loop_verdicts": {name: stability_verdict(ev) for name, ev in closed.items()},
        "finding": (
            "The reported K is not the LQR gain of the printed A, B, Q, R (only K[2] = "
            "sqrt(230/1.5) is); with u = -K x it stabilises the hanging model and neither sign "
            "convention of the upright one."
        ),
    }

    # 5. The angle PID of Table III is too weak for the upright pendulum.
    kp_angle = paper.PID_TABLE_III["angle"]["kp"]
    angle_pid = {
        "kp_angle": kp_angle,
        "required_minimum_(M+m)g": (M + m) * g,
        "sufficient": bool(kp_angle > (M + m) * g),
        "finding": (
            "Table III's angle gain Kp = 6.9 N/rad is below (M+m) g: no linear state feedback "
            "with that angle gain holds the upright pendulum."
        ),
    }

    # 6. Section VI.A: a PID on x alone. Table II's gains, then a seeded sweep of random
    # gains showing which configuration such a loop can hold at all.
    pos = paper.PID_TABLE_II["position"]
    x_only = {}
    sweep_rng = np.random.default_rng(20)
    sweep = sweep_rng.uniform(-50.0, 50.0, size=(2000, 3))
    for lin in (hanging, upright):
        ev = _eig(pid_x_only_closed_loop(lin, pos["kp"], pos["ki"], pos["kd"]))
        stable = sum(
            stability_verdict(_eig(pid_x_only_closed_loop(lin, *g))) == "asymptotically stable"
            for g in sweep
        )
        x_only[lin.configuration] = {
            "eigenvalues": [[float(e.real), float(e.imag)] for e in ev],
            "verdict": stability_verdict(ev),
            "stable_in_random_sweep": int(stable),
        }
    pid_x = {
        "gains": dict(pos),
        "closed_loop": x_only,
        "sweep": "2000 random (kp, ki, kd) in [-50, 50]^3, seed 20",
        "finding": (
            "Section VI.A's PID on the cart position alone can only work with the pendulum "
            "hanging (no gains of the sweep hold it upright); Table II's own gains, verbatim "
            "and ideal, leave even the hanging linear model slowly unstable."
        ),
    }
    return {
        "lagrangian_equilibrium": lagrangian,
        "printed_A": printed,
        "equation_6": eq6,
        "reported_K": gain,
        "angle_pid_gain": angle_pid,
        "position_pid_alone": pid_x,
    }


def _paper_rhs(z: np.ndarray, params: CartPoleParams) -> np.ndarray:
    state, force = z[:4], z[4]
    acc = paper.lagrangian_accelerations(state, force, params)
    return np.array([state[1], acc[0], state[3], acc[1]])
