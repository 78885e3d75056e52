"""The MPC's tick as a function of float64 arrays: its compiled step for the native engine.

``mpc_step(parameters, memory, state, t, reference, signals) -> force`` follows the plug-in
contract (``ipmj.gains.plugins``: a compiled step), so the native engine calls it from MuJoCo's
control callback. Every ``period_ticks`` ticks it forms ``z_0`` from the measured state and
the unconstrained plan ``L z_0``: inside the force box, that is the condensed QP's solution
(``ipmj.mpc.formulation``); else it solves the QP by the active-set method (``ipmj.mpc.box_qp``),
warm-started from the last solution shifted by one step. It holds the first force until the
next solve. ``layout`` gives the two arrays' layouts.
"""

from __future__ import annotations

import numpy as np

from ipmj.mpc.box_qp import solve_box_qp
from ipmj.mpc.layout import HEADER, MEMORY_HEADER
from ipmj.loop.native.compiling import njit

__all__ = ["mpc_step"]

@njit
def mpc_step(parameters, memory, state, t, reference, signals):
    """One tick (module docstring): the force, N. Writes ``signals``: the reference position
    (m), the integral state (m s) and the last solve's iterations (0: the unconstrained plan,
    inside the box; negative: the solver's failure code, ``ipmj.mpc.box_qp``). An unsolved QP
    gives NaN, which ends the run as ``error``."""
    n = int(parameters[0])
    period = int(parameters[1])
    nz = int(parameters[2])
    h0 = HEADER
    g0 = h0 + n * n
    l0 = g0 + n * nz
    lo0 = l0 + n * nz
    hi0 = lo0 + n
    u0 = MEMORY_HEADER
    q0 = u0 + n
    z0 = q0 + n
    w0 = z0 + nz
    if parameters[3] > 0.5:  # a velocity reference: track [0, 0, integral of r, r]
        x_ref = memory[3]
        v_ref = reference
        memory[3] = x_ref + reference * parameters[5]
    else:
        x_ref = reference
        v_ref = 0.0
    if memory[0] == 0.0:
        memory[z0] = state[0]
        memory[z0 + 1] = state[1]
        memory[z0 + 2] = state[2] - x_ref
        memory[z0 + 3] = state[3] - v_ref
        if nz == 5:
            memory[z0 + 4] = memory[2]
        inside = True  # the unconstrained plan L z_0, formed in the workspace: inside the box?
        for i in range(n):
            s = 0.0
            for j in range(nz):
                s += parameters[l0 + i * nz + j] * memory[z0 + j]
            memory[w0 + i] = s
            if s < parameters[lo0 + i] or s > parameters[hi0 + i]:
                inside = False
                break
        if inside:  # the QP's solution: its gradient vanishes and no bound acts
            for i in range(n):
                memory[u0 + i] = memory[w0 + i]
            iterations = 0
        else:
            for i in range(n):
                s = 0.0
                for j in range(nz):
                    s += parameters[g0 + i * nz + j] * memory[z0 + j]
                memory[q0 + i] = s
            for i in range(n - 1):  # the warm start: the last plan, one step on
                memory[u0 + i] = memory[u0 + i + 1]
            iterations = solve_box_qp(parameters[h0:g0], memory[q0:z0], parameters[lo0:hi0],
                                      parameters[hi0:hi0 + n], memory[u0:q0], memory[w0:], int(parameters[4]),
                                      parameters[6])
        memory[4] = iterations
        memory[1] = memory[u0] if iterations > 0 or inside else np.nan
        if nz == 5:
            memory[2] = memory[2] + (period * parameters[5]) * (state[2] - x_ref)
    memory[0] = memory[0] + 1.0
    if memory[0] >= period:
        memory[0] = 0.0
    signals[0] = x_ref
    signals[1] = memory[2]
    signals[2] = memory[4]
    return memory[1]
