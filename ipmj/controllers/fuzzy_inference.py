"""A closed-form, exact reproduction of what scikit-fuzzy computes for the rule base, in plain
Python floats (``benchmarks/bench_fuzzy.py`` times it); ``ipmj.loop.native.fuzzy`` is its compiled twin.
"""

from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np
from numpy.typing import ArrayLike

from ipmj.controllers.fuzzy_rules import LinguisticVariable, RuleBase, default_rule_base

__all__ = ["CompiledFuzzyInference"]

class _Partition:
    """A linguistic variable checked to be a linear Ruspini partition, in plain floats.

    Term ``k`` is 1 on its core ``[b_k, c_k]``; terms ``k`` and ``k + 1`` overlap on
    ``[c_k, d_k]`` with ``d_k == b_(k+1)`` and ``c_k == a_(k+1)``; the first core starts and the
    last ends at the universe's ends; nothing else overlaps.
    """

    def __init__(self, var: LinguisticVariable, grid: np.ndarray) -> None:
        lo, hi = var.universe
        corners = [t.corners for t in var.terms]
        n = len(corners)
        ok = n >= 2 and corners[0][1] == lo and corners[-1][2] == hi
        for k in range(n - 1):
            _, _, c, d = corners[k]
            a1, b1, _, _ = corners[k + 1]
            ok = ok and c < d and c == a1 and d == b1
        if not ok:
            raise ValueError(
                f"CompiledFuzzyInference needs {var.name!r} to be a Ruspini partition of "
                f"{var.universe!r} (shoulders at the ends, neighbours crossing at 1/2, adjacent "
                f"overlaps only), got {[t.breakpoints for t in var.terms]!r}")
        tol = 1e-12 * (hi - lo)
        knots = {v for cs in corners for v in cs if lo <= v <= hi}
        off = [v for v in sorted(knots) if np.min(np.abs(grid - v)) > tol]
        if off:
            # skfuzzy interpolates the sampled functions: only knots on the grid are exact.
            raise ValueError(f"breakpoints {off!r} of {var.name!r} are not on the "
                             f"{len(grid)}-point universe grid; choose universe_points so they are")
        self.lo, self.hi, self.n = lo, hi, n
        self.core_lo = [cs[1] for cs in corners]
        self.core_hi = [cs[2] for cs in corners]
        self.ov_lo = [corners[k][2] for k in range(n - 1)]   # c_k
        self.ov_hi = [corners[k][3] for k in range(n - 1)]   # d_k
        self.ov_w = [h - l for l, h in zip(self.ov_lo, self.ov_hi)]


class CompiledFuzzyInference:
    """Exact fast reproduction of :class:`SkfuzzyEvaluator` for scalar inputs.

    What ``skfuzzy.control`` 0.5.0 computes, and what this class does in closed form:

    1. Inputs are clipped to the universe, then fuzzified by ``np.interp`` on the sampled
       membership functions. With every breakpoint on the grid that is the exact
       piecewise-linear membership, so here: at most two adjacent terms, by bisection.
    2. Rule strength = min of the two memberships; each output term's clip level ("cut") =
       max over its rules. Only the (at most 2 x 2) rules with non-zero inputs can fire.
    3. Aggregation: skfuzzy adds to the output grid the points where each term's sampled
       function crosses its own cut, evaluates ``max_k min(cut_k, mf_k)`` on that union, and
       ``centroid`` integrates the piecewise-linear interpolant through those nodes exactly
       (trapezoids). It does *not* add the points where two clipped neighbours cross, so
       across each such kink it integrates the chord between the two nodes around it instead
       of the true "V" (a small, grid-dependent overestimate, invisible only on infinitely
       fine grids). Here each overlap of neighbours ``[c_k, d_k]`` is integrated piece by
       piece: flat at cut_k, falling edge, chord over the node interval that holds the
       kink, rising edge, flat at cut_(k+1); the cores are flat. Area and first moment are
       summed in plain floats; the result is moment / area.
    4. No rule firing (zero area) cannot happen for Ruspini partitions: at the clipped input
       the two memberships of each input sum to 1, so some rule fires at >= 0.5. skfuzzy would
       then raise inside ``defuzz`` and, being lenient, leave the output unset; this returns 0.

    Args:
        rule_base: the rule base; its three variables must be linear Ruspini partitions
            (trapezoid shoulders, triangles inside, like :func:`evenly_spaced_terms`) whose
            breakpoints lie on the ``universe_points`` grid. Default :func:`default_rule_base`.
    Raises:
        ValueError: if the rule base is not of that form.
    """

    def __init__(self, rule_base: RuleBase | None = None) -> None:
        rb = default_rule_base() if rule_base is None else rule_base
        self.rule_base = rb
        self._pi = _Partition(rb.pi_error, rb.grid(rb.pi_error))
        self._de = _Partition(rb.error_change, rb.grid(rb.error_change))
        self._out = _Partition(rb.output, rb.grid(rb.output))
        self._table = [list(row) for row in rb.table]
        self._grid = rb.grid(rb.output).tolist()  # Python floats: bisect on a list is fastest
        o = self._out
        self._cores = [(k, lo, hi) for k, (lo, hi) in enumerate(zip(o.core_lo, o.core_hi))
                       if hi > lo]  # only shoulders (trapezoid tops) have width

    @staticmethod
    def _fuzzify(x: float, p: _Partition) -> tuple[tuple[int, float], ...]:
        """Non-zero memberships ``((term, degree), ...)`` of the clipped scalar ``x``."""
        j = bisect_right(p.ov_lo, x) - 1
        if j < 0:
            return ((0, 1.0),)
        hi = p.ov_hi[j]
        if x < hi:
            w = p.ov_w[j]
            return ((j, (hi - x) / w), (j + 1, (x - p.ov_lo[j]) / w))
        return ((j + 1, 1.0),)

    def __call__(self, pi_input: float, de_input: float) -> float:
        """Crisp output on the normalised output universe.

        Args:
            pi_input: normalised ``(P+I)(k)`` (already times its scaling factor), before
                saturation: values beyond the universe are clipped to its ends.
            de_input: normalised ``Δe(k)``, likewise.
        Returns:
            The centroid, a float in the output universe; NaN if an input is NaN.
        """
        if pi_input != pi_input or de_input != de_input:
            return math.nan
        p, q, o = self._pi, self._de, self._out
        x = p.lo if pi_input < p.lo else (p.hi if pi_input > p.hi else float(pi_input))
        y = q.lo if de_input < q.lo else (q.hi if de_input > q.hi else float(de_input))
        fx = self._fuzzify(x, p)
        fy = self._fuzzify(y, q)

        # Rule firing (min) and accumulation per output term (max).
        cuts = [0.0] * o.n
        table = self._table
        for i, mi in fx:
            row = table[i]
            for j, mj in fy:
                w = mi if mi < mj else mj
                m = row[j]
                if w > cuts[m]:
                    cuts[m] = w

        # s1 = 2 * area, s6 = 6 * first moment, summed over linear pieces.
        s1 = 0.0
        s6 = 0.0
        for k, lo, hi in self._cores:
            h = cuts[k]
            if h > 0.0:
                d = hi - lo
                s1 += 2.0 * d * h
                s6 += 3.0 * d * h * (lo + hi)
        grid = self._grid
        ov_lo, ov_hi, ov_w = o.ov_lo, o.ov_hi, o.ov_w
        for k in range(o.n - 1):
            A = cuts[k]
            B = cuts[k + 1]
            if A == 0.0 and B == 0.0:
                continue
            L = ov_lo[k]
            R = ov_hi[k]
            W = ov_w[k]
            # Kink where min(A, falling) meets min(B, rising), at height min(A, B, 1/2).
            if A <= B and A <= 0.5:
                xs = L + A * W
            elif B <= 0.5 and B <= A:
                xs = R - B * W
            else:
                xs = L + 0.5 * W
            xa = R - A * W  # node: falling edge of term k meets its cut
            xb = L + B * W  # node: rising edge of term k+1 meets its cut
            # Nodes of skfuzzy's upsampled grid either side of the kink.
            i = bisect_right(grid, xs)
            a = grid[i - 1]
            if a < L:
                a = L
            if a < xa <= xs:
                a = xa
            if a < xb <= xs:
                a = xb
            if a == xs:
                b = xs
            else:
                b = grid[i] if i < len(grid) else R
                if b > R:
                    b = R
                if xs <= xa < b:
                    b = xa
                if xs <= xb < b:
                    b = xb
            fa = (R - a) / W
            if fa > A:
                fa = A
            fb = (b - L) / W
            if fb > B:
                fb = B
            # Vertices L, (xa), a, b, (xb), R; trapezoid sums of 2*area and 6*moment.
            x1 = L
            y1 = A
            if L < xa < a:
                d = xa - L
                s1 += 2.0 * d * A
                s6 += 3.0 * d * A * (L + xa)
                x1 = xa
            # The pieces to a, b, xb (if inside) and R, each where it goes right of the last.
            for x2, y2 in ((a, fa), (b, fb), (xb if xb < R else x1, B), (R, B)):
                if x2 > x1:
                    d = x2 - x1
                    s1 += d * (y1 + y2)
                    s6 += d * (y1 * (2.0 * x1 + x2) + y2 * (x1 + 2.0 * x2))
                    x1 = x2
                    y1 = y2
        if s1 <= 0.0:
            return 0.0  # unreachable for Ruspini partitions, see the class docstring
        return s6 / (3.0 * s1)

    def evaluate(self, pi_inputs: ArrayLike, de_inputs: ArrayLike) -> np.ndarray:
        """Element-wise ``__call__`` over broadcast arrays; returns shape of the broadcast."""
        a, b = np.broadcast_arrays(np.asarray(pi_inputs, dtype=float),
                                   np.asarray(de_inputs, dtype=float))
        out = np.array([self(x, y) for x, y in zip(a.ravel().tolist(), b.ravel().tolist())])
        return out.reshape(a.shape)

    def small_signal_gain(self, step: float = 1e-6) -> float:
        """Slope of the crisp output along one input at the origin (1.52 for the defaults)."""
        return (self(step, 0.0) - self(-step, 0.0)) / (2.0 * step)
