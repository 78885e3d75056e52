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
definite ``H`` this ends in finitely many iterations at the exact minimiser (to rounding): the
answer OSQP converges to, which ``kkt_residual`` checks.

``solve_box_qp`` is compiled by numba (no fastmath, nothing allocated: the workspace is given)
so that the native engine can call it from MuJoCo's control callback; it also runs from Python.
"""

from __future__ import annotations

import numpy as np

from ipmj.mpc.layout import workspace_size
from ipmj.native.compiling import njit

__all__ = ["solve_box_qp", "workspace_size", "kkt_residual"]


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
def solve_box_qp(H, g, lo, hi, u, work, max_iterations):
    """Minimise ``1/2 u'Hu + g'u`` over ``lo <= u <= hi`` in place of ``u`` (its value on entry
    is the warm start); ``H`` flat (n*n,), ``g``, ``lo``, ``hi``, ``u`` (n,). ``work``:
    (``workspace_size(n)``,) float64. Returns the iterations it took, or minus them where it
    stopped unsolved: at ``max_iterations``, or on an ``H`` that is not positive definite."""
    n = g.shape[0]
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
                return -1
            nf += 1
    scale = 1.0
    for i in range(n):
        a = abs(lo[i]) if abs(lo[i]) > abs(hi[i]) else abs(hi[i])
        scale = a if a > scale else scale
    tol = 1e-12 * scale
    # A multiplier is the gradient at a bound: its rounding is relative to the gradient's terms.
    size = 0.0
    for i in range(n):
        size = abs(g[i]) if abs(g[i]) > size else size
        for j in range(n):
            a = abs(H[i * n + j]) * scale
            size = a if a > size else size
    multiplier_tol = 1e-12 * (1.0 + size) * n
    stationary = False  # after a full Newton step: optimal on the face (to rounding)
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
            stationary = step <= tol
        if stationary:
            # Optimal on this face: release the bound with the most negative multiplier.
            worst, release = -multiplier_tol, -1
            for i in range(n):
                if state[i] != 0.0:
                    multiplier = grad[i] if state[i] < 0.0 else -grad[i]
                    if multiplier < worst:
                        worst, release = multiplier, i
            if release < 0:
                return it + 1
            state[release] = 0.0
            if not _join(H, n, chol, free, nf, release):
                return -(it + 1)
            nf += 1
            stationary = False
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
    return -max_iterations


def kkt_residual(H: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray, u: np.ndarray) -> float:
    """The largest violation of the box QP's optimality conditions at ``u``: the distance of
    ``u`` outside the box, and of the gradient ``H u + g`` from the normal cone there (zero on a
    free coordinate, >= 0 at ``lo``, <= 0 at ``hi``): 0 at the exact minimiser. ``H`` (n, n)
    or flat."""
    u = np.asarray(u, dtype=float)
    grad = np.asarray(H, dtype=float).reshape(u.size, u.size) @ u + g
    projected = np.clip(u - grad, lo, hi) - u  # zero exactly at a KKT point
    outside = np.maximum(np.maximum(lo - u, u - hi), 0.0)
    return float(max(np.max(np.abs(projected)), np.max(outside)))
