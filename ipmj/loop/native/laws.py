"""Compiled twins of the LQR, PID and MIT-rule adaptive PID laws.

Each function is the Python class's per-tick arithmetic, operation for operation, on a block
of ``parameters`` and ``memory`` (``ipmj.loop.native.layout``; raw float64 pointers), so that a native run equals the
Python engine's bit for bit: numba compiles without fastmath (no fused multiply-adds, no
reassociation), and every expression keeps Python's left-to-right grouping.

- ``lqr_position`` / ``lqr_velocity``: ``ipmj.controllers.lqr.LQRController.__call__``;
- ``pid_update``: ``ipmj.controllers.pid.PID.update``;
- ``adaptive_step``: ``ipmj.controllers.mrac.AdaptivePID.step`` (its reference model and
  output filter: ``DiscreteReferenceModel.step``). The Python class raises for a non-finite
  reference; the engine never hands one here (``ipmj.loop.simulation`` runs such a run on the Python
  engine), and a measured output is finite once the state has passed the tick's checks.
"""

from __future__ import annotations

from ipmj.loop.native import layout as L
from ipmj.loop.native.compiling import njit

__all__ = ["lqr_position", "lqr_velocity", "pid_update", "adaptive_step", "clamp"]


@njit
def clamp(value, limit):
    """``min(limit, max(-limit, value))`` with Python's rules (NaN gives ``-limit``)."""
    v = value if value > -limit else -limit
    return v if v < limit else limit


@njit
def lqr_position(par, p, s0, s1, s2, s3, reference):
    """``-(K x) + N r``."""
    return -(par[p] * s0 + par[p + 1] * s1 + par[p + 2] * s2 + par[p + 3] * s3) + par[p + L.LQR_N] * reference


@njit
def lqr_velocity(par, p, mem, m, s0, s1, s2, s3, reference):
    """``-K (x - [0, 0, x_ref, r])``, then ``x_ref += r T``."""
    x_ref = mem[m]
    u = -(par[p] * s0 + par[p + 1] * s1 + par[p + 2] * (s2 - x_ref) + par[p + 3] * (s3 - reference))
    mem[m] = x_ref + reference * par[p + L.LQR_DT]
    return u


@njit
def pid_update(par, p, mem, m, error):
    """One sample with ``error``; the output, N (filtered derivative, anti-windup clamp)."""
    if mem[m + L.PID_FIRST] != 0.0:
        mem[m + L.PID_FIRST] = 0.0
        mem[m + L.PID_E] = error
    dt = par[p + L.PID_DT]
    d_raw = (error - mem[m + L.PID_E]) / dt
    derivative = mem[m + L.PID_DERIVATIVE]
    derivative = derivative + par[p + L.PID_ALPHA] * (d_raw - derivative)
    mem[m + L.PID_DERIVATIVE] = derivative
    mem[m + L.PID_E] = error
    integral = mem[m + L.PID_INTEGRAL] + error * dt
    ki = par[p + L.PID_KI]
    u = par[p + L.PID_KP] * error + ki * integral + par[p + L.PID_KD] * derivative
    lim = par[p + L.PID_LIMIT]
    if u > lim or u < -lim:
        u = lim if u > lim else -lim
        if error * ki * (1.0 if u > 0 else -1.0) <= 0:
            mem[m + L.PID_INTEGRAL] = integral  # integrating back out of saturation is allowed
    else:
        mem[m + L.PID_INTEGRAL] = integral
    return u


@njit
def adaptive_step(par, p, mem, m, r, y):
    """One sample with reference ``r`` and measured output ``y``; the force, N."""
    dt = par[p + L.AD_DT]
    ym = mem[m + L.AD_MODEL_X1]
    em = y - ym
    t1 = mem[m + L.AD_THETA1]
    t2 = mem[m + L.AD_THETA2]
    t3 = mem[m + L.AD_THETA3]
    tfb = mem[m + L.AD_THETA_FB]
    fb = tfb * y
    l1 = t1 * r - fb
    l2 = t2 * r - fb
    l3 = t3 * r - fb
    if mem[m + L.AD_FIRST] != 0.0:
        mem[m + L.AD_FIRST] = 0.0
        mem[m + L.AD_LAMBDA3] = l3
    d_raw = (l3 - mem[m + L.AD_LAMBDA3]) / dt
    derivative = mem[m + L.AD_DERIVATIVE]
    derivative = derivative + par[p + L.AD_ALPHA] * (d_raw - derivative)
    mem[m + L.AD_DERIVATIVE] = derivative
    mem[m + L.AD_LAMBDA3] = l3
    integral = mem[m + L.AD_INTEGRAL] + l2 * dt
    mem[m + L.AD_INTEGRAL] = integral
    u = par[p + L.AD_KP] * l1 + par[p + L.AD_KI] * integral + par[p + L.AD_KD] * derivative
    filtered = par[p + L.AD_FILTERED] != 0.0
    phi = mem[m + L.AD_FILTER_X1] if filtered else y
    g_ff = em * ym
    g_fb = em * phi
    if par[p + L.AD_NORMALISED] != 0.0:
        norm = par[p + L.AD_NORM_CONSTANT] + ym * ym + phi * phi
        g_ff = g_ff / norm
        g_fb = g_fb / norm
    lim = par[p + L.AD_LIMIT]
    gamma = par[p + L.AD_GAMMA_P]
    if gamma != 0.0:
        t1 = clamp(t1 - dt * gamma * g_ff, lim)
    gamma = par[p + L.AD_GAMMA_I]
    if gamma != 0.0:
        t2 = clamp(t2 - dt * gamma * g_ff, lim)
    gamma = par[p + L.AD_GAMMA_D]
    if gamma != 0.0:
        t3 = clamp(t3 - dt * gamma * g_ff, lim)
    gamma = par[p + L.AD_GAMMA_FB]
    if gamma != 0.0:
        tfb = clamp(tfb + dt * gamma * g_fb, lim)
    mem[m + L.AD_THETA1] = t1
    mem[m + L.AD_THETA2] = t2
    mem[m + L.AD_THETA3] = t3
    mem[m + L.AD_THETA_FB] = tfb
    mem[m + L.AD_MODEL_OUTPUT] = ym
    mem[m + L.AD_MODEL_ERROR] = em
    mem[m + L.AD_FEEDBACK] = phi
    _model_step(par, p + L.AD_MODEL, mem, m + L.AD_MODEL_X1, r)
    if filtered:
        _model_step(par, p + L.AD_FILTER, mem, m + L.AD_FILTER_X1, y)
    return u


@njit
def _model_step(par, p, mem, m, value):
    """``DiscreteReferenceModel.step``: ``x <- Ad x + Bd value``."""
    x1 = mem[m]
    x2 = mem[m + 1]
    mem[m] = par[p] * x1 + par[p + 1] * x2 + par[p + 4] * value
    mem[m + 1] = par[p + 2] * x1 + par[p + 3] * x2 + par[p + 5] * value
