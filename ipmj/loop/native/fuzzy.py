"""Compiled twin of the fuzzy PI+D: ``CompiledFuzzyInference.__call__`` and
``FuzzyPIDController.update``, operation for operation (bit for bit with the Python floats).
Arrays are raw pointers (``ipmj.loop.native.pointers``), as in the callback.

A rule base is a block of the ``fuzzy`` array (``ipmj.loop.native.layout``, ``FB_*``): three
Ruspini partitions, the output terms' cores, the rule table and skfuzzy's output grid. The
clip levels ("cuts") of the output terms go in a scratch area of the loop's memory.
"""

from __future__ import annotations

import math

import numpy as np

from ipmj.loop.native import layout as L
from ipmj.loop.native.compiling import njit
from ipmj.loop.native.pointers import f64_ptr

__all__ = ["infer", "fuzzy_update", "evaluate_grid", "evaluate"]


@njit
def _partition_size(n):
    return 2 + 3 * (n - 1)


@njit
def _bisect_right(a, start, length, x):
    """``bisect.bisect_right`` on ``a[start:start + length]``."""
    lo = 0
    hi = length
    while lo < hi:
        mid = (lo + hi) // 2
        if x < a[start + mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit
def _grid_right(fz, grid, n_grid, scale, x):
    """``bisect_right`` on the sorted output grid, from a guess for an even grid (exact for any)."""
    guess = (x - fz[grid]) * scale
    j = int(guess) if guess > 0.0 else 0
    if j > n_grid:
        j = n_grid
    while j < n_grid and fz[grid + j] <= x:
        j += 1
    while j > 0 and fz[grid + j - 1] > x:
        j -= 1
    return j


@njit
def _fuzzify(fz, q, n, x):
    """Non-zero memberships of the clipped ``x``: ``(count, term0, degree0, term1, degree1)``."""
    j = _bisect_right(fz, q + 2, n - 1, x) - 1
    if j < 0:
        return 1, 0, 1.0, 0, 0.0
    ov_lo = fz[q + 2 + j]
    hi = fz[q + 2 + (n - 1) + j]
    if x < hi:
        w = fz[q + 2 + 2 * (n - 1) + j]
        return 2, j, (hi - x) / w, j + 1, (x - ov_lo) / w
    return 1, j + 1, 1.0, 0, 0.0


@njit
def _fire(fz, table, n_de, i, mi, j, mj, cuts, c):
    w = mi if mi < mj else mj
    m = int(fz[table + i * n_de + j])
    if w > cuts[c + m]:
        cuts[c + m] = w


@njit
def infer(fz, b, pi_input, de_input, cuts, c):
    """Crisp normalised output of the rule base at ``fz[b:]`` (``cuts[c:]``: scratch)."""
    if pi_input != pi_input or de_input != de_input:
        return math.nan
    n_pi = int(fz[b + L.FB_N_PI])
    n_de = int(fz[b + L.FB_N_DE])
    n_out = int(fz[b + L.FB_N_OUT])
    n_cores = int(fz[b + L.FB_N_CORES])
    n_grid = int(fz[b + L.FB_N_GRID])
    qp = b + L.FB_HEADER
    qd = qp + _partition_size(n_pi)
    qo = qd + _partition_size(n_de)
    cores = qo + _partition_size(n_out)
    table = cores + 3 * n_cores
    grid = table + n_pi * n_de
    scale = fz[b + L.FB_GRID_SCALE]
    lo = fz[qp]
    hi = fz[qp + 1]
    x = lo if pi_input < lo else (hi if pi_input > hi else pi_input)
    lo = fz[qd]
    hi = fz[qd + 1]
    y = lo if de_input < lo else (hi if de_input > hi else de_input)
    nx, i0, mi0, i1, mi1 = _fuzzify(fz, qp, n_pi, x)
    ny, j0, mj0, j1, mj1 = _fuzzify(fz, qd, n_de, y)

    for k in range(n_out):
        cuts[c + k] = 0.0
    _fire(fz, table, n_de, i0, mi0, j0, mj0, cuts, c)
    if ny == 2:
        _fire(fz, table, n_de, i0, mi0, j1, mj1, cuts, c)
    if nx == 2:
        _fire(fz, table, n_de, i1, mi1, j0, mj0, cuts, c)
        if ny == 2:
            _fire(fz, table, n_de, i1, mi1, j1, mj1, cuts, c)

    # s1 = 2 * area, s6 = 6 * first moment, summed over linear pieces.
    s1 = 0.0
    s6 = 0.0
    for q in range(n_cores):
        h = cuts[c + int(fz[cores + 3 * q])]
        if h > 0.0:
            clo = fz[cores + 3 * q + 1]
            chi = fz[cores + 3 * q + 2]
            d = chi - clo
            s1 += 2.0 * d * h
            s6 += 3.0 * d * h * (clo + chi)
    n1 = n_out - 1
    for k in range(n1):
        A = cuts[c + k]
        B = cuts[c + k + 1]
        if A == 0.0 and B == 0.0:
            continue
        Lk = fz[qo + 2 + k]
        R = fz[qo + 2 + n1 + k]
        W = fz[qo + 2 + 2 * n1 + k]
        # Kink where min(A, falling) meets min(B, rising), at height min(A, B, 1/2).
        if A <= B and A <= 0.5:
            xs = Lk + A * W
        elif B <= 0.5 and B <= A:
            xs = R - B * W
        else:
            xs = Lk + 0.5 * W
        xa = R - A * W
        xb = Lk + B * W
        i = _grid_right(fz, grid, n_grid, scale, xs)
        a = fz[grid + (i - 1 if i > 0 else n_grid - 1)]
        if a < Lk:
            a = Lk
        if a < xa <= xs:
            a = xa
        if a < xb <= xs:
            a = xb
        if a == xs:
            bb = xs
        else:
            bb = fz[grid + i] if i < n_grid else R
            if bb > R:
                bb = R
            if xs <= xa < bb:
                bb = xa
            if xs <= xb < bb:
                bb = xb
        fa = (R - a) / W
        if fa > A:
            fa = A
        fb = (bb - Lk) / W
        if fb > B:
            fb = B
        x1 = Lk
        y1 = A
        if Lk < xa < a:
            d = xa - Lk
            s1 += 2.0 * d * A
            s6 += 3.0 * d * A * (Lk + xa)
            x1 = xa
        # As the Python evaluator: the pieces to a, bb, xb (if inside) and R.
        for x2, y2 in ((a, fa), (bb, fb), (xb if xb < R else x1, B), (R, B)):
            if x2 > x1:
                d = x2 - x1
                s1 += d * (y1 + y2)
                s6 += d * (y1 * (2.0 * x1 + x2) + y2 * (x1 + 2.0 * x2))
                x1 = x2
                y1 = y2
    if s1 <= 0.0:
        return 0.0
    return s6 / (3.0 * s1)


@njit
def fuzzy_update(par, p, mem, m, fz, e):
    """``FuzzyPIDController.update(e)``: the force, N; returns ``(u, pi_input, de_input)``."""
    T = par[p + L.FZ_T]
    integral = mem[m + L.FZ_INTEGRAL] + e * T
    mem[m + L.FZ_INTEGRAL] = integral
    if mem[m + L.FZ_HAS_PREVIOUS] != 0.0:
        de = (e - mem[m + L.FZ_PREVIOUS]) / T
    else:
        de = 0.0
    mem[m + L.FZ_PREVIOUS] = e
    mem[m + L.FZ_HAS_PREVIOUS] = 1.0
    pi_in = (par[p + L.FZ_KP] * e + par[p + L.FZ_KI] * integral) * par[p + L.FZ_PI_SCALE]
    de_in = par[p + L.FZ_KD] * de * par[p + L.FZ_DE_SCALE]
    u = par[p + L.FZ_OUTPUT_SCALE] * infer(fz, int(par[p + L.FZ_BLOCK]), pi_in, de_in, mem, m + L.FZ_SCRATCH)
    return u, pi_in, de_in


@njit
def evaluate_grid(fuzzy, b, pi_inputs, de_inputs, out, cuts):
    """``out[k] = infer(..., pi_inputs[k], de_inputs[k], ...)`` on numpy arrays (for tests and
    benchmarks); ``cuts``: scratch of one float per output term."""
    fz = f64_ptr(fuzzy.ctypes.data)
    scratch = f64_ptr(cuts.ctypes.data)
    for k in range(len(pi_inputs)):
        out[k] = infer(fz, b, pi_inputs[k], de_inputs[k], scratch, 0)


def evaluate(inference, pi_inputs, de_inputs) -> np.ndarray:
    """The compiled ``infer`` of ``inference``'s rule base (a ``CompiledFuzzyInference``)
    element-wise over broadcast arrays; the result has the broadcast shape."""
    from ipmj.loop.native.lower import fuzzy_block

    a, b = np.broadcast_arrays(np.asarray(pi_inputs, dtype=float), np.asarray(de_inputs, dtype=float))
    block = np.array(fuzzy_block(inference), dtype=np.float64)
    n_out = len(inference.rule_base.output.terms)
    out = np.empty(a.size)
    evaluate_grid(block, 0, np.ascontiguousarray(a.ravel()), np.ascontiguousarray(b.ravel()), out, np.zeros(n_out))
    return out.reshape(a.shape)
