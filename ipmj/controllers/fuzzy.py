"""Fuzzy PI+D controller of section V.B of the paper (Mamdani, 7x7 rules).

The paper's fuzzy block takes two inputs, ``(P+I)(k)`` and the change of error ``Δe(k)``, and
one output ``u(k)``, each with the seven terms NB NM NS Z PS PM PB, triangles inside and
trapezoids at the ends (Fig. 5). It gives neither breakpoints, nor the rule table, nor the
scaling factors: this module picks them (see :class:`FuzzyDefaults`) and keeps them in one place.

Pieces, from data to control loop:

* :class:`FuzzyTerm`, :class:`LinguisticVariable`, :class:`RuleBase`: the rule base as plain,
  frozen data; :func:`default_rule_base` builds the one used here.
* :class:`SkfuzzyReference`: the same rule base evaluated by ``skfuzzy.control``. It is the
  reference the tests compare against; at ~19 ms per call it is far too slow for 1 kHz.
* :class:`CompiledFuzzyInference`: an exact, closed-form reproduction of what the reference
  computes (to rounding), in plain Python floats, a few microseconds per call.
* :class:`FuzzyPIDController`: the controller protocol of the testbed around the compiled
  evaluator.

Everything lives on normalised universes: the controller multiplies its raw signals by the
input scaling factors, the evaluator saturates them to the universe, and the crisp output is
multiplied by the output scaling factor to give a force in N.
"""

from __future__ import annotations

import math
import warnings
from bisect import bisect_right
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ipmj.controllers.base import check_finite, check_output_index, check_positive

__all__ = [
    "TERM_LABELS",
    "FuzzyTerm",
    "LinguisticVariable",
    "RuleBase",
    "FuzzyDefaults",
    "DEFAULTS",
    "evenly_spaced_terms",
    "diagonal_rule_table",
    "default_rule_base",
    "SkfuzzyReference",
    "CompiledFuzzyInference",
    "FuzzyPIDController",
]

TERM_LABELS: tuple[str, ...] = ("NB", "NM", "NS", "Z", "PS", "PM", "PB")
"""The paper's seven linguistic terms, from negative big to positive big."""


# --------------------------------------------------------------------------- rule base data


@dataclass(frozen=True)
class FuzzyTerm:
    """One linguistic term: a triangle ``(a, b, c)`` or a trapezoid ``(a, b, c, d)``.

    Breakpoints are on the variable's (normalised, dimensionless) universe and must be
    non-decreasing. A triangle rises on ``[a, b]`` and falls on ``[b, c]``; a trapezoid rises on
    ``[a, b]``, is 1 on ``[b, c]`` and falls on ``[c, d]`` (skfuzzy's ``trimf`` / ``trapmf``).
    """

    label: str
    breakpoints: tuple[float, ...]

    def __post_init__(self) -> None:
        bp = tuple(float(v) for v in self.breakpoints)
        if len(bp) not in (3, 4):
            raise ValueError(f"breakpoints of term {self.label!r} must have 3 (triangle) or 4 "
                             f"(trapezoid) values, got {self.breakpoints!r}")
        if not all(math.isfinite(v) for v in bp) or any(x > y for x, y in zip(bp, bp[1:])):
            raise ValueError(f"breakpoints of term {self.label!r} must be finite and "
                             f"non-decreasing, got {self.breakpoints!r}")
        object.__setattr__(self, "breakpoints", bp)

    @property
    def shape(self) -> str:
        """``"triangle"`` or ``"trapezoid"``."""
        return "triangle" if len(self.breakpoints) == 3 else "trapezoid"

    @property
    def corners(self) -> tuple[float, float, float, float]:
        """The term as a trapezoid ``(a, b, c, d)``; a triangle has ``b == c``."""
        bp = self.breakpoints
        return (bp[0], bp[1], bp[1], bp[2]) if len(bp) == 3 else (bp[0], bp[1], bp[2], bp[3])

    def membership(self, x: float) -> float:
        """Exact membership degree in [0, 1] of the scalar ``x`` (no sampling)."""
        a, b, c, d = self.corners
        if x < a or x > d:
            return 0.0
        if x < b:
            return (x - a) / (b - a)
        if x <= c:
            return 1.0
        return (d - x) / (d - c)


@dataclass(frozen=True)
class LinguisticVariable:
    """A fuzzy variable: a name, a universe ``(low, high)`` (normalised) and its terms."""

    name: str
    universe: tuple[float, float]
    terms: tuple[FuzzyTerm, ...]

    def __post_init__(self) -> None:
        lo, hi = (float(v) for v in self.universe)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"universe of {self.name!r} must be finite with low < high, "
                             f"got {self.universe!r}")
        object.__setattr__(self, "universe", (lo, hi))
        object.__setattr__(self, "terms", tuple(self.terms))
        labels = [t.label for t in self.terms]
        if not labels or len(set(labels)) != len(labels):
            raise ValueError(f"terms of {self.name!r} must be non-empty with unique labels, "
                             f"got {labels!r}")

    @property
    def labels(self) -> tuple[str, ...]:
        """Term labels in order."""
        return tuple(t.label for t in self.terms)


@dataclass(frozen=True)
class RuleBase:
    """Two-input, one-output Mamdani rule base as plain data.

    ``table[i][j]`` is the index (into ``output.terms``) of the consequent of the rule
    "IF pi_error is term i AND error_change is term j". ``universe_points`` is how many evenly
    spaced samples skfuzzy uses for every universe; it matters for the output, because
    skfuzzy's centroid works on that grid (see :class:`CompiledFuzzyInference`).
    """

    pi_error: LinguisticVariable
    error_change: LinguisticVariable
    output: LinguisticVariable
    table: tuple[tuple[int, ...], ...]
    universe_points: int

    def __post_init__(self) -> None:
        table = tuple(tuple(int(m) for m in row) for row in self.table)
        n_pi, n_de, n_out = (len(self.pi_error.terms), len(self.error_change.terms),
                             len(self.output.terms))
        if len(table) != n_pi or any(len(row) != n_de for row in table):
            raise ValueError(f"table must be {n_pi}x{n_de} (pi_error x error_change terms), "
                             f"got {[len(r) for r in table]!r}")
        if any(not 0 <= m < n_out for row in table for m in row):
            raise ValueError(f"table entries must be output term indices 0..{n_out - 1}, "
                             f"got {table!r}")
        if isinstance(self.universe_points, bool) or int(self.universe_points) < 2:
            raise ValueError(f"universe_points must be an integer >= 2, "
                             f"got {self.universe_points!r}")
        object.__setattr__(self, "table", table)
        object.__setattr__(self, "universe_points", int(self.universe_points))

    def grid(self, variable: LinguisticVariable) -> np.ndarray:
        """skfuzzy's sampling of ``variable``'s universe, shape ``(universe_points,)``."""
        return np.linspace(*variable.universe, self.universe_points)

    def rules(self) -> tuple[tuple[int, int, int], ...]:
        """All rules as ``(pi term index, error_change term index, output term index)``."""
        return tuple((i, j, m) for i, row in enumerate(self.table) for j, m in enumerate(row))


def evenly_spaced_terms(universe: tuple[float, float] = (-1.0, 1.0),
                        labels: tuple[str, ...] = TERM_LABELS) -> tuple[FuzzyTerm, ...]:
    """A Ruspini partition of ``universe``: shoulders at the ends, triangles inside.

    With ``n`` labels the ``n + 2`` knots ``low + k (high - low) / (n + 1)`` are evenly spaced;
    term 0 is the trapezoid ``(k0, k0, k1, k2)``, term ``i`` the triangle ``(k_i, k_i+1, k_i+2)``
    and the last term the trapezoid ``(k_n-1, k_n, k_n+1, k_n+1)``. For seven terms on [-1, 1]
    the knots are multiples of 0.25: NB is 1 on [-1, -0.75], Z peaks at 0, PB is 1 on [0.75, 1].
    Adjacent terms overlap on exactly one knot interval and the memberships sum to 1 everywhere.
    """
    n = len(labels)
    if n < 2:
        raise ValueError(f"labels must name at least 2 terms, got {labels!r}")
    lo, hi = universe
    k = [lo + (hi - lo) * i / (n + 1) for i in range(n + 2)]
    k[-1] = hi  # exact end, whatever the rounding
    terms = [FuzzyTerm(labels[0], (k[0], k[0], k[1], k[2]))]
    terms += [FuzzyTerm(labels[i], (k[i], k[i + 1], k[i + 2])) for i in range(1, n - 1)]
    terms.append(FuzzyTerm(labels[-1], (k[n - 1], k[n], k[n + 1], k[n + 1])))
    return tuple(terms)


def diagonal_rule_table(n: int = 7) -> tuple[tuple[int, ...], ...]:
    """The MacVicar-Whelan (diagonal, PI-type) table: ``table[i][j] = clip(i + j - c, 0, n-1)``.

    ``c = (n - 1) // 2`` is the index of Z. Each anti-diagonal of equal ``i + j`` gives one
    output term, so the crisp output grows with ``(P+I) + Δe``: the fuzzy block is a saturating,
    mildly nonlinear sum of its inputs, which is what a fuzzy PI+D must reduce to near zero.

    With the default partitions and min clipping the output is non-decreasing in each input
    while ``|(P+I) + Δe| <= 0.75`` (normalised). Beyond, only a shoulder (NB or PB) fires, at
    a level that dips to 1/2 where its two antecedent terms cross, and the centroid of a
    clipped shoulder moves inwards: the saturated output wobbles between 131/168 and 29/36
    (0.780-0.806), a 3 % ripple of full scale, a known trait of clipped Mamdani shoulders.
    """
    c = (n - 1) // 2
    return tuple(tuple(min(max(i + j - c, 0), n - 1) for j in range(n)) for i in range(n))


# --------------------------------------------------------------------------- defaults


@dataclass(frozen=True)
class FuzzyDefaults:
    """Every default of the fuzzy PI+D in one place (the paper is silent on all but Fig. 5)."""

    universe: tuple[float, float] = (-1.0, 1.0)
    """Normalised universe of both inputs and of the output: scaling factors carry the units."""

    term_labels: tuple[str, ...] = TERM_LABELS
    """The paper's seven terms (section V.B)."""

    universe_points: int = 201
    """skfuzzy samples per universe: a 0.01 step, so every knot (multiples of 0.25) is a grid
    point (skfuzzy's linear interpolation then reproduces the membership functions exactly) and
    the chords skfuzzy draws across the crossings of clipped terms stay small. (The paper's
    centroid formula sums 50 output samples; skfuzzy integrates the piecewise-linear shape.)"""

    pi_scale: float = 0.05
    """Input scaling factor of ``(P+I)(k)``, 1/N: the universe edge is a 20 N PI action, about
    1.5 (M + m) g = 1.5 * 13.7 N for Table I, the force scale of holding the pendulum, so a
    working loop stays inside the universe and only large errors saturate."""

    de_scale: float = 0.05
    """Input scaling factor of ``Δe(k)`` (already multiplied by kd, so in N), 1/N: same span."""

    output_scale: float = 20.0
    """Output scaling factor, N: the crisp output in [-1, 1] becomes a force in N. It is
    1/pi_scale because the default normalised map has a secant slope of about 1 (0.95-1.07
    for one input in [0.1, 0.8], both inputs adding): the fuzzy PI+D then acts roughly like
    the PID with the same gains, a little stiffer near zero (slope 1.52 at the origin), and
    saturates at 0.806 * 20 = 16.1 N, the centroid of the PB shoulder alone."""

    kp: float = 0.6
    """Proportional gain on the error (N per unit of error): Table II, cart position. The paper
    gives no separate fuzzy gains, so the PID's are reused; the tuned set replaces them."""

    ki: float = 16.0
    """Integral gain (N per unit of error and second): Table II, cart position."""

    kd: float = 10.0
    """Derivative gain (N s per unit of error): Table II, cart position."""

    sample_time: float = 0.001
    """Controller period, s: the testbed's 1 kHz loop."""

    output_index: int = 2
    """Measured output, index into ``[theta, theta_dot, x, x_dot]``: cart position (Table II)."""

    rule_table: tuple[tuple[int, ...], ...] = field(default_factory=diagonal_rule_table)
    """MacVicar-Whelan diagonal table, see :func:`diagonal_rule_table`."""


DEFAULTS = FuzzyDefaults()
"""The defaults used wherever an argument is left out."""


def default_rule_base(defaults: FuzzyDefaults = DEFAULTS) -> RuleBase:
    """The rule base of this module: evenly spaced 7-term partitions and the diagonal table.

    Inputs ``pi_error`` (the normalised ``(P+I)(k)``) and ``error_change`` (the normalised
    ``Δe(k)``), output ``u`` (the normalised ``u(k)``).
    """
    terms = evenly_spaced_terms(defaults.universe, defaults.term_labels)
    return RuleBase(
        pi_error=LinguisticVariable("pi_error", defaults.universe, terms),
        error_change=LinguisticVariable("error_change", defaults.universe, terms),
        output=LinguisticVariable("u", defaults.universe, terms),
        table=defaults.rule_table,
        universe_points=defaults.universe_points,
    )


# --------------------------------------------------------------------------- skfuzzy reference


def _quiet_skfuzzy() -> None:
    """Silence two harmless skfuzzy 0.5.0 warnings inside a ``catch_warnings`` block."""
    # np.maximum(a, b, out) positional: deprecated by numpy 2, still correct.
    warnings.filterwarnings("ignore", category=DeprecationWarning, module="skfuzzy")
    # A new array shape on a reused simulation: harmless, every input is replaced together.
    warnings.filterwarnings("ignore", message="Input array is shape", category=UserWarning)


class SkfuzzyReference:
    """The rule base evaluated by ``skfuzzy.control`` (reference for tests; ~19 ms per call).

    Mamdani: AND = min (``np.fmin``), aggregation = max (``np.fmax``), clipping implication,
    centroid defuzzification, inputs outside the universe clipped to it (``clip_to_bounds``).
    The ``ControlSystem`` is built once; scalar and array evaluations each reuse one simulation
    (two, because skfuzzy resets a simulation that switches between array and scalar inputs).
    """

    def __init__(self, rule_base: RuleBase | None = None) -> None:
        # Imported here: skfuzzy.control pulls in networkx, which the control loop never needs.
        import skfuzzy as fuzz
        from skfuzzy import control as ctrl

        rb = default_rule_base() if rule_base is None else rule_base
        self.rule_base = rb

        def build(kind: Any, var: LinguisticVariable) -> Any:
            fv = kind(rb.grid(var), var.name)
            for term in var.terms:
                mf = fuzz.trimf if term.shape == "triangle" else fuzz.trapmf
                fv[term.label] = mf(fv.universe, list(term.breakpoints))
            return fv

        pi = build(ctrl.Antecedent, rb.pi_error)
        de = build(ctrl.Antecedent, rb.error_change)
        out = build(ctrl.Consequent, rb.output)  # centroid and max accumulation are defaults
        rules = [ctrl.Rule(pi[rb.pi_error.terms[i].label] & de[rb.error_change.terms[j].label],
                           out[rb.output.terms[m].label], label=f"r{i}_{j}")
                 for i, j, m in rb.rules()]
        self.system = ctrl.ControlSystem(rules)
        # skfuzzy's defaults: a repeated input is looked up, a new one computed (cache=False
        # would be twice as slow: it clears every rule's state after each run).
        self.simulation = ctrl.ControlSystemSimulation(self.system)
        self._array_simulation = ctrl.ControlSystemSimulation(self.system)  # never caches
        self._names = (rb.pi_error.name, rb.error_change.name, rb.output.name)

    def __call__(self, pi_input: float, de_input: float) -> float:
        """Crisp normalised output for normalised scalar inputs (clipped to the universes).

        Raises ``KeyError`` if skfuzzy produced no output (no rule fired); the default
        partitions always fire at least one rule at strength >= 0.5.
        """
        sim = self.simulation
        with warnings.catch_warnings():
            _quiet_skfuzzy()
            sim.input[self._names[0]] = float(pi_input)
            sim.input[self._names[1]] = float(de_input)
            sim.compute()
        return float(sim.output[self._names[2]])

    def evaluate(self, pi_inputs: ArrayLike, de_inputs: ArrayLike) -> np.ndarray:
        """Vectorised evaluation through skfuzzy's array-input path.

        Args:
            pi_inputs, de_inputs: normalised inputs, broadcastable to a common shape ``S``.
        Returns:
            Crisp normalised outputs, shape ``S``. Fuzzification and rule firing run once on
            the arrays; skfuzzy then defuzzifies element by element (~0.3 ms each).
        """
        a, b = np.broadcast_arrays(np.asarray(pi_inputs, dtype=float),
                                   np.asarray(de_inputs, dtype=float))
        sim = self._array_simulation
        with warnings.catch_warnings():
            _quiet_skfuzzy()
            sim.input[self._names[0]] = np.array(a)
            sim.input[self._names[1]] = np.array(b)
            sim.compute()
        return np.asarray(sim.output[self._names[2]], dtype=float)


# --------------------------------------------------------------------------- compiled evaluator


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
    """Exact fast reproduction of :class:`SkfuzzyReference` for scalar inputs.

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
            if a > x1:
                d = a - x1
                s1 += d * (y1 + fa)
                s6 += d * (y1 * (2.0 * x1 + a) + fa * (x1 + 2.0 * a))
                x1 = a
                y1 = fa
            if b > x1:
                d = b - x1
                s1 += d * (y1 + fb)
                s6 += d * (y1 * (2.0 * x1 + b) + fb * (x1 + 2.0 * b))
                x1 = b
                y1 = fb
            if x1 < xb < R:
                d = xb - x1
                s1 += d * (y1 + B)
                s6 += d * (y1 * (2.0 * x1 + xb) + B * (x1 + 2.0 * xb))
                x1 = xb
                y1 = B
            if R > x1:
                d = R - x1
                s1 += d * (y1 + B)
                s6 += d * (y1 * (2.0 * x1 + R) + B * (x1 + 2.0 * R))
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


# --------------------------------------------------------------------------- controller


class FuzzyPIDController:
    """The paper's fuzzy PI+D (section V.B) on one measured output.

    Per call (one per sample, period ``sample_time``):

    * ``e(k) = reference - sign * state[output_index]``
    * ``I(k) = I(k-1) + e(k) T``  (advances exactly once per call; ``I = 0`` after reset)
    * ``(P+I)(k) = kp e(k) + ki I(k)``, in N
    * ``Δe(k) = kd (e(k) - e(k-1)) / T``, in N; 0 on the first call after reset (no kick)
    * ``u(k) = output_scale * F(pi_scale (P+I)(k), de_scale Δe(k))``, in N, where ``F`` is
      the compiled Mamdani evaluator, which saturates its inputs to the universe.

    Args (keyword-only):
        output_index: index into the state ``[theta (rad), theta_dot (rad/s), x (m),
            x_dot (m/s)]`` of the measured output: 2 cart position, 3 cart velocity,
            0 pendulum angle, 1 pendulum rate.
        sign: +1 or -1, multiplies the measurement (flips the loop's sense).
        kp, ki, kd: gains; the force units come out as N through the scaling factors.
        sample_time: T, s, > 0.
        pi_scale, de_scale: input scaling factors, 1/N, > 0.
        output_scale: output scaling factor, N, > 0.
        rule_base: rule base; default :func:`default_rule_base`.
        inference: a prebuilt :class:`CompiledFuzzyInference` to share (overrides rule_base).
        name: the controller's name for logs.
    Raises:
        ValueError: naming the parameter and the value, for a bad argument.
    """

    signal_names: tuple[str, ...] = ("fuzzy_pid_pi_input", "fuzzy_pid_de_input", "fuzzy_pid_u")
    """Logged signals: normalised (P+I) and Δe inputs before saturation (dimensionless),
    and the fuzzy force u (N)."""

    def __init__(self, *, output_index: int = DEFAULTS.output_index, sign: float = 1.0,
                 kp: float = DEFAULTS.kp, ki: float = DEFAULTS.ki, kd: float = DEFAULTS.kd,
                 sample_time: float = DEFAULTS.sample_time,
                 pi_scale: float = DEFAULTS.pi_scale, de_scale: float = DEFAULTS.de_scale,
                 output_scale: float = DEFAULTS.output_scale,
                 rule_base: RuleBase | None = None,
                 inference: CompiledFuzzyInference | None = None,
                 name: str = "fuzzy_pid") -> None:
        if sign not in (1, -1) or isinstance(sign, bool):
            raise ValueError(f"sign must be +1 or -1, got {sign!r}")
        if not isinstance(name, str) or not name:
            raise ValueError(f"name must be a non-empty string, got {name!r}")
        self.name = name
        self.signal_names = (f"{name}_pi_input", f"{name}_de_input", f"{name}_u")
        self.output_index = check_output_index(output_index)
        self.sign = float(sign)
        self.kp = check_finite("kp", kp)
        self.ki = check_finite("ki", ki)
        self.kd = check_finite("kd", kd)
        self.sample_time = check_positive("sample_time", sample_time)
        self.pi_scale = check_positive("pi_scale", pi_scale)
        self.de_scale = check_positive("de_scale", de_scale)
        self.output_scale = check_positive("output_scale", output_scale)
        self.inference = inference if inference is not None else CompiledFuzzyInference(rule_base)
        self.reset()

    def reset(self) -> None:
        """Forget the integral and the previous error; signals back to zero."""
        self.integral = 0.0  # ∫e dt, error units times s
        self._prev_error: float | None = None
        self._signals = (0.0, 0.0, 0.0)

    def update(self, e: float) -> float:
        """Advance one sample with the error ``e`` (output units) and return the force (N)."""
        T = self.sample_time
        self.integral += e * T
        prev = self._prev_error
        de = 0.0 if prev is None else (e - prev) / T
        self._prev_error = e
        pi_in = (self.kp * e + self.ki * self.integral) * self.pi_scale
        de_in = self.kd * de * self.de_scale
        u = self.output_scale * self.inference(pi_in, de_in)
        self._signals = (pi_in, de_in, u)
        return u

    def step(self, reference: float, measured: float) -> float:
        """One sample as a loop of a multi-loop controller: error ``reference - measured``."""
        return self.update(reference - measured)

    def __call__(self, t: float, state: np.ndarray, reference: float) -> float:
        """One sample of the controller.

        Args:
            t: time, s (unused: the controller is sampled, one call per period).
            state: shape (4,), ``[theta (rad), theta_dot (rad/s), x (m), x_dot (m/s)]``.
            reference: set point of the measured output, in its unit.
        Returns:
            The force on the cart, N.
        """
        return self.update(reference - self.sign * float(state[self.output_index]))

    def describe(self) -> dict:
        """Gains and scaling factors (JSON-friendly)."""
        return {"name": self.name, "output_index": self.output_index, "sign": self.sign,
                "kp": self.kp, "ki": self.ki, "kd": self.kd, "pi_scale": self.pi_scale,
                "de_scale": self.de_scale, "output_scale": self.output_scale}

    def signals(self) -> tuple[float, ...]:
        """Current values of ``signal_names``, same order."""
        return self._signals
