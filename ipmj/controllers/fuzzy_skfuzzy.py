"""The fuzzy rule base evaluated by scikit-fuzzy's ``control`` module: the reference that the
compiled evaluator (``ipmj.controllers.fuzzy_inference``) is tested against. Its object graph
is rebuilt on every call, which makes it far too slow for a 1 kHz loop
(``benchmarks/bench_fuzzy.py`` times it).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ipmj.controllers.fuzzy_rules import LinguisticVariable, RuleBase, default_rule_base

__all__ = ["SkfuzzyEvaluator"]

def _quiet_skfuzzy() -> None:
    """Silence two harmless skfuzzy 0.5.0 warnings inside a ``catch_warnings`` block."""
    # np.maximum(a, b, out) positional: deprecated by numpy 2, still correct.
    warnings.filterwarnings("ignore", category=DeprecationWarning, module="skfuzzy")
    # A new array shape on a reused simulation: harmless, every input is replaced together.
    warnings.filterwarnings("ignore", message="Input array is shape", category=UserWarning)


class SkfuzzyEvaluator:
    """The rule base evaluated by ``skfuzzy.control`` (reference for tests; too slow for the loop).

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
            the arrays; skfuzzy then defuzzifies element by element, one centroid at a time.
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
