"""The fuzzy PI+D's rule base as plain, frozen data, and every default the paper leaves open.

Section V.B of the paper gives seven terms (NB NM NS Z PS PM PB) per variable, triangles inside
and trapezoids at the ends (Fig. 5), and nothing else: the breakpoints, the rule table and the
scaling factors are chosen here (:class:`FuzzyDefaults`), in one place.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["TERM_LABELS", "FuzzyTerm", "LinguisticVariable", "RuleBase", "FuzzyDefaults", "DEFAULTS",
           "evenly_spaced_terms", "diagonal_rule_table", "default_rule_base"]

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
