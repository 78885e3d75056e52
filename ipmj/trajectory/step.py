"""The tracker's tick as a function of float64 arrays: its compiled step for the native engine.

``trajectory_step(parameters, memory, state, t, reference, signals) -> force`` follows the
plug-in contract (``ipmj.gains.plugins``: a compiled step). At tick ``k = round(t / dt)`` within the
plan it looks up row ``k`` (``ipmj.trajectory.layout``) and returns ``F_k - K_k (x - x_k)``
(the angle's error taken modulo whole turns: the swing-up's plan passes the wrap point);
after the plan, ``b v_goal(t) - K_inf (x - goal(t))`` (``b``: the cart damping); either
saturated at the limit. The goal goes from where the plan ends (in the band, not at the
reference: a step to it would leave the band) to the reference along a smoothstep over the
ramp: the cart position for a position task, the cart speed (and the position, its integral)
for a velocity task. The Python engine runs the same function uncompiled (``py_func``), so the
engines agree to rounding.
"""

from __future__ import annotations

import math

from ipmj.loop.native.compiling import njit
from ipmj.trajectory.layout import HEADER, ROW

__all__ = ["trajectory_step", "TWO_PI"]

TWO_PI = 2.0 * math.pi


@njit
def trajectory_step(parameters, memory, state, t, reference, signals):
    """One tick (module docstring): the force, N. Writes ``signals``: the plan's force (N),
    the feedback (N, before saturation) and the tick (the plan's, or -1 after it)."""
    n = int(parameters[0])
    dt = parameters[1]
    limit = parameters[2]
    k = int(t / dt + 0.5)
    if k < n:
        r0 = HEADER + ROW * k
        ff = parameters[r0]
        fb = 0.0
        d = state[0] - parameters[r0 + 1]  # the angle's error modulo whole turns (the swing-up's
        d -= TWO_PI * math.floor(d / TWO_PI + 0.5)  # plan is unwrapped, the measured angle wrapped)
        fb = -parameters[r0 + 5] * d
        for j in range(1, 4):
            fb -= parameters[r0 + 5 + j] * (state[j] - parameters[r0 + 1 + j])
        signals[2] = k
    else:  # the hold: from the plan's end to the reference along a smoothstep over the ramp
        e = t - n * dt
        ramp = parameters[6]
        r = parameters[5]
        xg = parameters[9]
        vg = 0.0
        if parameters[3] > 0.5:  # a velocity: the speed ramps, the cart position is its integral
            v0 = parameters[10]
            dv = r - v0
            if e < ramp:
                s = e / ramp
                vg = v0 + dv * (s * s * (3.0 - 2.0 * s))
                xg = xg + v0 * e + dv * ramp * (s * s * s - 0.5 * s * s * s * s)
            else:
                vg = r
                xg = xg + v0 * e + dv * (0.5 * ramp + (e - ramp))
        elif e < ramp:
            s = e / ramp
            xg = xg + (r - xg) * (s * s * (3.0 - 2.0 * s))
        else:
            xg = r
        ff = parameters[4] * vg
        fb = -(parameters[11] * (state[0] - parameters[7]) + parameters[12] * (state[1] - parameters[8])
               + parameters[13] * (state[2] - xg) + parameters[14] * (state[3] - vg))
        signals[2] = -1.0
    force = ff + fb
    if force > limit:
        force = limit
    elif force < -limit:
        force = -limit
    signals[0] = ff
    signals[1] = fb
    return force
