"""The native control callbacks: ``void callback(int64_t *slot, mjData *d)`` (one run) and
``batch_callback`` (the runs of a batch, each on its own copy of the cart-pole in one model:
``ipmj.loop.native.batch``; it calls the same tick for each run's context).

``slot[0]`` holds the address of the run's context (``ipmj.loop.native.layout``, ``CTX_*``); a
per-process trampoline (``ipmj.loop.native.engine``) with the slot's address baked in gives
MuJoCo the ``void (*)(const mjModel*, mjData*)`` it calls. Every call:

1. returns at once unless ``d`` is the run's own ``mjData``, the run has not stopped, and a
   tick is due: tick ``k`` is due at the first call where MuJoCo's count of completed
   ``mj_step`` calls (``d->timer[mjTIMER_STEP].number``) is ``k * steps_per_tick`` past its
   value at the start, and tick ``k`` has not been evaluated. That count is the same for the
   four calls of an RK4 step and for any extra ``mj_forward``: the controller advances exactly
   once per tick, and ``ctrl`` is held in between (zero-order hold);
2. otherwise does what ``ipmj.loop.simulation``'s Python engine does at a tick (``_Recorder.tick``):
   records the state and what the sensor model measures (``ipmj.plant.sensors``), stops the run at a non-finite state, a pendulum past the angle limit or
   a cart past the track limit (the true state), evaluates the compiled law (``evaluate``) on
   the measured state, records the
   internal signals, stops at a non-finite force, adds the pre-sampled disturbance,
   saturates, records the forces and writes the applied force into ``ctrl``.
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
from numba import types

from ipmj.loop.native import layout as L
from ipmj.loop.native.compiling import OPTIONS, cached, njit
from ipmj.loop.native.fuzzy import fuzzy_update
from ipmj.loop.native.laws import adaptive_step, lqr_position, lqr_velocity, pid_update
from ipmj.loop.native.pointers import address_of, call_step, f64_ptr, i32_ptr, i64_ptr, void_to_i64_ptr

__all__ = ["callback", "batch_callback", "evaluate", "evaluate_arrays", "COMPILE_SECONDS", "COMPILED_NOW"]

_PI = math.pi
_TWO_PI = 2.0 * math.pi


@njit
def _wrap(a):
    """``ipmj.plant.equations.wrap_angle`` for an angle outside (-pi, pi]."""
    w = np.fmod(a + _PI, _TWO_PI)  # LLVM frem: C fmod, exact like math.fmod
    if w <= 0.0:
        w += _TWO_PI
    return w - _PI


@njit
def _loop(prog, par, mem, fz, sig, q, state, reference):
    """One loop's output (N) at this tick; its signals go into ``sig``."""
    kind = prog[q + L.F_KIND]
    y = state[prog[q + L.F_OUTPUT]]
    r = reference if prog[q + L.F_TRACKS] != 0 else 0.0
    p = prog[q + L.F_PARAMETERS] + 1  # after the loop's sign
    m = prog[q + L.F_MEMORY]
    g = prog[q + L.F_SIGNALS]
    direct = prog[q + L.F_DIRECT] != 0
    if kind == L.LOOP_PID:
        u = pid_update(par, p, mem, m, r - y)
        sig[g] = mem[m + L.PID_E]
        sig[g + 1] = mem[m + L.PID_INTEGRAL]
        sig[g + 2] = mem[m + L.PID_DERIVATIVE]
        return u
    if kind == L.LOOP_ADAPTIVE:
        u = adaptive_step(par, p, mem, m, r, y)
        _adaptive_signals(mem, m, sig, g)
        return u
    if kind == L.LOOP_FUZZY:
        # FuzzyPIDController.__call__ applies its sign to the measurement; .step does not.
        e = r - par[p + L.FZ_SIGN] * y if direct else r - y
        u, pi_in, de_in = fuzzy_update(par, p, mem, m, fz, e)
        sig[g] = pi_in
        sig[g + 1] = de_in
        sig[g + 2] = u
        return u
    # LOOP_HYBRID: the fuzzy block, then the adaptive block right after it.
    uf, pi_in, de_in = fuzzy_update(par, p, mem, m, fz, r - y)
    sig[g] = pi_in
    sig[g + 1] = de_in
    sig[g + 2] = uf
    pa = p + L.FZ_PARAMETERS
    ma = m + _fuzzy_memory(fz, int(par[p + L.FZ_BLOCK]))
    ua = adaptive_step(par, pa, mem, ma, r, y)
    _adaptive_signals(mem, ma, sig, g + L.FZ_SIGNALS)
    return uf + ua


@njit
def _fuzzy_memory(fz, b):
    return L.FZ_MEMORY_BASE + int(fz[b + L.FB_N_OUT])


@njit
def _adaptive_signals(mem, m, sig, g):
    sig[g] = mem[m + L.AD_THETA1]
    sig[g + 1] = mem[m + L.AD_THETA2]
    sig[g + 2] = mem[m + L.AD_THETA3]
    sig[g + 3] = mem[m + L.AD_THETA_FB]
    sig[g + 4] = mem[m + L.AD_MODEL_OUTPUT]
    sig[g + 5] = mem[m + L.AD_MODEL_ERROR]
    sig[g + 6] = mem[m + L.AD_FEEDBACK]


@njit
def evaluate(prog, par, mem, fz, sig, state, reference):
    """The controller's force (N) for one tick; ``state`` is ``[theta, theta_dot, x, x_dot]``.
    Every argument but ``reference`` is a pointer (``layout``: program, parameters, memory,
    fuzzy rule bases, the tick's row of internal signals, the state)."""
    top = prog[0]
    if top == L.TOP_PLUGIN:
        k = mem[0]
        mem[0] = k + 1.0
        return call_step(prog[L.PLUGIN_ADDRESS], par, prog[L.PLUGIN_PARAMETERS], mem, prog[L.PLUGIN_MEMORY], state,
                         k * par[0], reference, sig, prog[L.PLUGIN_SIGNALS])
    if top == L.TOP_LQR_POSITION:
        return lqr_position(par, 0, state[0], state[1], state[2], state[3], reference)
    if top == L.TOP_LQR_VELOCITY:
        u = lqr_velocity(par, 0, mem, 0, state[0], state[1], state[2], state[3], reference)
        sig[0] = mem[0]
        return u
    loops = prog[1]
    if loops == 1 and prog[L.HEADER + L.F_DIRECT] != 0:
        return _loop(prog, par, mem, fz, sig, L.HEADER, state, reference)
    u = 0.0
    for i in range(loops):
        q = L.HEADER + i * L.LOOP_FIELDS
        u += par[prog[q + L.F_PARAMETERS]] * _loop(prog, par, mem, fz, sig, q, state, reference)
    return u


@njit
def _measure(ci, cf, k):
    """Row ``k`` of the measured records, written: ``ipmj.plant.sensors.SensorModel.measure``,
    operation for operation."""
    j = k - ci[L.CTX_DELAY]
    if j < 0:
        j = 0
    src = f64_ptr(ci[L.CTX_STATE] + 32 * j)
    out = f64_ptr(ci[L.CTX_MEASURED] + 32 * k)
    noise = ci[L.CTX_NOISE]
    for i in range(4):
        v = src[i]
        if noise != 0:
            v = v + f64_ptr(noise + 32 * k)[i]
        q = cf[L.CTXF_QUANTIZATION + i]
        if q > 0.0:
            v = q * np.floor(v / q + 0.5)
        out[i] = v
    return out


@njit
def _tick(address, data):
    """One call of MuJoCo's callback for the run whose context is at ``address`` (the module
    docstring); ``data`` is the integer address of the ``mjData`` MuJoCo calls with."""
    ci = i64_ptr(address)
    if ci[L.CTX_DATA] != data or ci[L.CTX_STOP] != L.STOP_NONE:
        return
    k = ci[L.CTX_NEXT]
    if k >= ci[L.CTX_TICKS]:
        return
    steps_done = i32_ptr(ci[L.CTX_STEP_COUNTER])[0] - ci[L.CTX_START]
    if steps_done != k * ci[L.CTX_STEPS]:
        return  # not a tick, or this tick's force is already held
    cf = f64_ptr(ci[L.CTX_FLOATS])
    qpos = f64_ptr(ci[L.CTX_QPOS])
    qvel = f64_ptr(ci[L.CTX_QVEL])
    theta = qpos[ci[L.CTX_IQ]] - cf[L.CTXF_OFFSET]
    if theta > _PI or theta <= -_PI:
        theta = _wrap(theta)
    theta_dot = qvel[ci[L.CTX_DQ]]
    x = qpos[ci[L.CTX_IX]]
    x_dot = qvel[ci[L.CTX_DX]]
    row = f64_ptr(ci[L.CTX_STATE] + 32 * k)  # row k of the (ticks, 4) float64 records
    row[0] = theta
    row[1] = theta_dot
    row[2] = x
    row[3] = x_dot
    seen = row
    if ci[L.CTX_SENSING] != 0:
        seen = _measure(ci, cf, k)
    if not math.isfinite(theta + theta_dot + x + x_dot):
        ci[L.CTX_STOP] = L.STOP_NONFINITE_STATE
        return
    if abs(theta) > cf[L.CTXF_ANGLE_LIMIT]:
        ci[L.CTX_STOP] = L.STOP_ANGLE
        return
    if abs(x) > cf[L.CTXF_TRACK_LIMIT]:
        ci[L.CTX_STOP] = L.STOP_TRACK
        return
    sig = f64_ptr(ci[L.CTX_INTERNALS] + 8 * ci[L.CTX_WIDTH] * k)
    u = evaluate(i64_ptr(ci[L.CTX_PROGRAM]), f64_ptr(ci[L.CTX_PARAMETERS]), f64_ptr(ci[L.CTX_MEMORY]),
                 f64_ptr(ci[L.CTX_FUZZY]), sig, seen, f64_ptr(ci[L.CTX_REFERENCE])[k])
    ci[L.CTX_EVALUATIONS] += 1
    if not math.isfinite(u):
        cf[L.CTXF_STOP_FORCE] = u
        ci[L.CTX_STOP] = L.STOP_NONFINITE_FORCE
        return
    f64_ptr(ci[L.CTX_COMMANDED])[k] = u
    applied = u + f64_ptr(ci[L.CTX_DISTURBANCE])[k]
    if ci[L.CTX_SATURATES] != 0:
        lim = cf[L.CTXF_FORCE_LIMIT]
        applied = lim if applied > lim else (-lim if applied < -lim else applied)
    f64_ptr(ci[L.CTX_APPLIED])[k] = applied
    ci[L.CTX_NEXT] = k + 1
    f64_ptr(ci[L.CTX_CTRL])[0] = applied


def _callback(slot, dp):
    address = void_to_i64_ptr(slot)[0]
    if address != 0:
        _tick(address, address_of(dp))


def _batch_callback(slot, dp):
    # slot[0]: the address of an int64 table [count, context address, ...] (ipmj.loop.native.batch):
    # the runs of one batch, each on its own copy of the cart-pole in the same mjData.
    table = void_to_i64_ptr(slot)[0]
    if table == 0:
        return
    t = i64_ptr(table)
    data = address_of(dp)
    for i in range(1, t[0] + 1):
        ci = i64_ptr(t[i])
        if ci[L.CTX_STOP] == L.STOP_NONE:
            _tick(t[i], data)
            if ci[L.CTX_STOP] != L.STOP_NONE and ci[L.CTX_DATA] == data:
                # A run that stopped leaves its copy unforced: the records end at its stop tick,
                # and the copy only has to stay quiet while the others go on.
                f64_ptr(ci[L.CTX_CTRL])[0] = 0.0


@njit
def evaluate_arrays(program, parameters, memory, fuzzy, signals, state, reference):
    """``evaluate`` on numpy arrays (for tests): ``memory`` advances, ``signals`` is written."""
    return evaluate(i64_ptr(program.ctypes.data), f64_ptr(parameters.ctypes.data), f64_ptr(memory.ctypes.data),
                    f64_ptr(fuzzy.ctypes.data), f64_ptr(signals.ctypes.data), f64_ptr(state.ctypes.data),
                    reference)


_SIGNATURE = types.void(types.voidptr, types.voidptr)
_start = time.perf_counter()
with cached():
    callback = numba.cfunc(_SIGNATURE, cache=True, nopython=True, **OPTIONS)(_callback)
    #: The callback of a batch of runs in one model (``ipmj.loop.native.batch``).
    batch_callback = numba.cfunc(_SIGNATURE, cache=True, nopython=True, **OPTIONS)(_batch_callback)
#: Seconds this process spent compiling (or loading from the cache) the callback.
COMPILE_SECONDS = time.perf_counter() - _start
#: Whether it was compiled now (False: loaded from the on-disk cache).
COMPILED_NOW = callback.cache_hits == 0 or batch_callback.cache_hits == 0
