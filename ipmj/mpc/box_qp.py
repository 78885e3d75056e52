"""A box-constrained convex QP, solved exactly by a primal active-set method (compiled).

The problem is the condensed MPC's (``ipmj.mpc.formulation``)::

    minimise 1/2 u' H u + g' u   subject to   lo <= u <= hi

with ``H`` (n, n) symmetric positive definite (given flat, row by row: (n*n,)). From a feasible
start (the warm start, clipped), each iteration solves the equality-constrained problem on the
free coordinates (by a Cholesky factor of ``H`` restricted to them) and steps towards its
solution, stopping at the first bound it meets, which joins the working set; at a point optimal
on its face, the bound with the most negative multiplier leaves it. The factor is made once and
then updated as one coordinate leaves or joins the free set (a row deleted by Givens
rotations, or appended): O(n^2) an iteration, not a new O(n^3) factorisation. For a positive
definite ``H`` this ends in finitely many iterations at the exact minimiser (to rounding).

When is a bound's multiplier (the gradient ``(H u + g)_i`` there, signed) negative, not
rounding? Each coordinate's gradient is a sum of terms, ``g_i`` and ``H_ij u_j``, and its
rounding is relative to their magnitudes, ``size_i = |g_i| + sum_j |H_ij u_j|``: a bound is
released only where its multiplier is below ``-tolerance * size_i``. The tolerance is relative
and per coordinate (``TOLERANCE``, a few dozen float64 epsilons), so it is as tight on a
coordinate whose terms are small as on the largest, whatever the Hessian's scale; an absolute
one (the largest term's rounding for all) keeps bounds that should leave on ill-conditioned
designs. A released bound whose direction then points out of the box at once (its
multiplier's sign was below rounding after all) is put back, and the point is the answer.
``kkt_residual`` measures a point against the same conditions, scaled the same way.

``solve_box_qp`` is compiled by numba (no fastmath, nothing allocated: the workspace is given)
so that the native engine can call it from MuJoCo's control callback; it also runs from Python.
It returns the iterations it took (at least 1) when solved, else one of the failure codes
``CAP`` (the iteration cap reached, or a cap below 1) or ``NOT_POSITIVE_DEFINITE``.
"""

from __future__ import annotations

import numpy as np

from ipmj.mpc.layout import workspace_size
from ipmj.loop.native.compiling import njit

__all__ = ["solve_box_qp", "workspace_size", "kkt_residual", "iteration_cap", "failure_reason", "TOLERANCE",
           "CAP", "NOT_POSITIVE_DEFINITE"]

#: The multipliers' relative tolerance (module docstring): 64 float64 epsilons, about 1.4e-14.
TOLERANCE = 64 * 2.0**-52
#: Failure codes of ``solve_box_qp`` (a solve's return is its iterations, at least 1).
CAP = -1
NOT_POSITIVE_DEFINITE = -2


def iteration_cap(n: int) -> int:
    """The iteration cap for ``n`` variables: ``max(200, 6 n)``. Each iteration moves one bound
    into or out of the working set; from a cold start each of the ``n`` coordinates may join its
    bound and leave it again (2n), and a warm start from the last plan may first have to undo
    its bounds (another n or so); the rest is margin. A cap is a failure detector, not a
    budget: a solve that reaches it is a failure, never a force."""
    return max(200, 6 * int(n))


def failure_reason(code: int, cap: int) -> str:
    """A failure code of ``solve_box_qp`` in words."""
    if code == NOT_POSITIVE_DEFINITE:
        return "the Hessian is not positive definite on a face (its Cholesky factor failed)"
    if code == CAP:
        return f"the iteration cap of {cap} was reached" if cap >= 1 else f"the iteration cap {cap} is below 1"
    return f"unknown failure code {code}"


@njit
def _join(H, n, chol, free, nf, i):
    """Coordinate ``i`` joins the free set as its last member: the Cholesky factor of ``H`` on
    the free coordinates (``chol``, rows of stride ``n``) gains a row, O(nf^2). False where the
    grown block is not positive definite."""
    for a in range(nf):
        s = H[int(free[a]) * n + i]
        for k in range(a):
            s -= chol[nf * n + k] * chol[a * n + k]
        chol[nf * n + a] = s / chol[a * n + a]
    s = H[i * n + i]
    for k in range(nf):
        s -= chol[nf * n + k] * chol[nf * n + k]
    if not s > 0.0:
        return False
    chol[nf * n + nf] = np.sqrt(s)
    free[nf] = i
    return True


@njit
def _leave(chol, free, nf, n, p):
    """The free coordinate at position ``p`` leaves: its row goes, the rows below move up, and
    Givens rotations of neighbouring columns restore the factor's triangle, O((nf - p)^2)."""
    for r in range(p, nf - 1):
        free[r] = free[r + 1]
        for c in range(r + 2):
            chol[r * n + c] = chol[(r + 1) * n + c]
    for c in range(p, nf - 1):  # row c holds the old diagonal at column c + 1 (> 0)
        a, b = chol[c * n + c], chol[c * n + c + 1]
        r = np.sqrt(a * a + b * b)
        cs, sn = a / r, b / r
        chol[c * n + c], chol[c * n + c + 1] = r, 0.0
        for k in range(c + 1, nf - 1):
            x, y = chol[k * n + c], chol[k * n + c + 1]
            chol[k * n + c] = cs * x + sn * y
            chol[k * n + c + 1] = cs * y - sn * x


@njit
def solve_box_qp(H, g, lo, hi, u, work, max_iterations, tolerance=TOLERANCE):
    """Minimise ``1/2 u'Hu + g'u`` over ``lo <= u <= hi`` in place of ``u`` (its value on entry
    is the warm start); ``H`` flat (n*n,), ``g``, ``lo``, ``hi``, ``u`` (n,). ``work``:
    (``workspace_size(n)``,) float64. ``tolerance``: the multipliers' relative tolerance
    (module docstring). Returns the iterations it took (>= 1), or a failure code (< 0):
    ``CAP`` at ``max_iterations`` (or a cap below 1), ``NOT_POSITIVE_DEFINITE``."""
    n = g.shape[0]
    if max_iterations < 1:
        return CAP
    chol = work[: n * n]  # the free block's Cholesky factor, row a at a * n
    d = work[n * n: n * n + n]
    grad = work[n * n + n: n * n + 2 * n]
    state = work[n * n + 2 * n: n * n + 3 * n]  # 0 free, -1 at lo, +1 at hi
    free = work[n * n + 3 * n: n * n + 4 * n]  # the free coordinates' indices, in the factor's order
    nf = 0
    for i in range(n):
        if u[i] <= lo[i]:
            u[i] = lo[i]
            state[i] = -1.0
        elif u[i] >= hi[i]:
            u[i] = hi[i]
            state[i] = 1.0
        else:
            state[i] = 0.0
            if not _join(H, n, chol, free, nf, i):
                return NOT_POSITIVE_DEFINITE
            nf += 1
    scale = 1.0
    for i in range(n):
        a = abs(lo[i]) if abs(lo[i]) > abs(hi[i]) else abs(hi[i])
        scale = a if a > scale else scale
    step_tol = 1e-12 * scale
    stationary = False  # after a full Newton step: optimal on the face (to rounding)
    released = -1  # the bound released last, until the step after its release is taken
    for it in range(max_iterations):
        for i in range(n):
            s = g[i]
            for j in range(n):
                s += H[i * n + j] * u[j]
            grad[i] = s
        if not stationary:
            # d_F = -H_FF^-1 grad_F by the factor's two triangular solves.
            for a in range(nf):
                s = -grad[int(free[a])]
                for k in range(a):
                    s -= chol[a * n + k] * d[k]
                d[a] = s / chol[a * n + a]
            for a in range(nf - 1, -1, -1):
                s = d[a]
                for k in range(a + 1, nf):
                    s -= chol[k * n + a] * d[k]
                d[a] = s / chol[a * n + a]
            step = 0.0
            for a in range(nf):
                step = abs(d[a]) if abs(d[a]) > step else step
            stationary = step <= step_tol
        if stationary:
            # Optimal on this face: release the bound whose multiplier is the most negative
            # relative to its rounding (module docstring).
            worst, release = 0.0, -1
            for i in range(n):
                if state[i] != 0.0:
                    multiplier = grad[i] if state[i] < 0.0 else -grad[i]
                    size = abs(g[i])
                    for j in range(n):
                        size += abs(H[i * n + j] * u[j])
                    if multiplier < -tolerance * size:
                        ratio = multiplier
                        if ratio < worst:
                            worst, release = ratio, i
            if release < 0:
                return it + 1
            side = state[release]
            state[release] = 0.0
            if not _join(H, n, chol, free, nf, release):
                return NOT_POSITIVE_DEFINITE
            nf += 1
            stationary = False
            released = release
            continue
        alpha, block, side, at = 1.0, -1, 0.0, -1
        for a in range(nf):
            i = int(free[a])
            if d[a] < 0.0:
                r = (lo[i] - u[i]) / d[a]
                if r < alpha:
                    alpha, block, side, at = r, i, -1.0, a
            elif d[a] > 0.0:
                r = (hi[i] - u[i]) / d[a]
                if r < alpha:
                    alpha, block, side, at = r, i, 1.0, a
        if block >= 0 and block == released and not alpha > 0.0:
            # The bound just released blocks at once: its direction points out of the box, so
            # its multiplier's sign was rounding (module docstring). It goes back; done.
            state[block] = side
            _leave(chol, free, nf, n, at)
            return it + 1
        released = -1
        for a in range(nf):
            i = int(free[a])
            u[i] += alpha * d[a]
        if block >= 0:
            u[block] = lo[block] if side < 0.0 else hi[block]
            state[block] = side
            _leave(chol, free, nf, n, at)
            nf -= 1
        else:
            stationary = True  # the face's minimiser: its gradient vanishes on the free coordinates
    return CAP


def kkt_residual(H: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray, u: np.ndarray) -> float:
    """The largest violation of the box QP's optimality conditions at ``u``, scaled so that it
    reads as a relative error (dimensionless; 0 at the exact minimiser, 1 or more where a
    coordinate is plainly wrong). Per coordinate, the largest of: the distance outside the box
    over the box's width; at a bound, the multiplier's wrong-signed part over the gradient's
    terms' size ``|g_i| + sum_j |H_ij u_j|``; strictly inside, the smaller of the gradient over
    that size (stationarity) and the distance to the bound the gradient pushes towards over the
    box's width (complementarity). ``H`` (n, n) or flat; the others (n,)."""
    u = np.asarray(u, dtype=float)
    lo, hi, g = (np.broadcast_to(np.asarray(a, dtype=float), u.shape) for a in (lo, hi, g))
    h = np.asarray(H, dtype=float).reshape(u.size, u.size)
    grad = h @ u + g
    size = np.abs(g) + np.abs(h) @ np.abs(u)
    size = np.where(size > 0.0, size, np.finfo(float).tiny)
    width = np.where(hi > lo, hi - lo, 1.0)
    outside = np.maximum(np.maximum(lo - u, u - hi), 0.0) / width
    scaled = grad / size
    at_lo, at_hi = u <= lo, u >= hi
    to_bound = np.where(grad > 0.0, u - lo, hi - u) / width  # towards the bound the gradient pushes to
    inside = np.minimum(np.abs(scaled), np.maximum(to_bound, 0.0))
    violation = np.where(at_lo, np.maximum(-scaled, 0.0), np.where(at_hi, np.maximum(scaled, 0.0), inside))
    return float(np.max(np.maximum(violation, outside), initial=0.0))
