"""The compiled fuzzy evaluator (ipmj.loop.native.fuzzy) against skfuzzy and the Python evaluator."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ipmj.controllers.fuzzy import (CompiledFuzzyInference, FuzzyTerm, LinguisticVariable, SkfuzzyEvaluator,
                                    default_rule_base)
from ipmj.loop.native.fuzzy import evaluate

TOL = 1e-9  # agreement with skfuzzy on the normalised output universe (as tests/test_fuzzy.py)
GRID = np.linspace(-1.5, 1.5, 101)  # beyond the [-1, 1] universes on purpose


def _mesh(g):
    return np.meshgrid(g, g, indexing="ij")


def test_compiled_evaluator_equals_skfuzzy_and_the_python_evaluator_on_the_101_grid():
    a, b = _mesh(GRID)
    python = CompiledFuzzyInference()
    native = evaluate(python, a, b)
    assert native.shape == (101, 101) and np.all(np.isfinite(native))
    assert np.array_equal(native, python.evaluate(a, b))  # bit for bit
    assert np.max(np.abs(native - SkfuzzyEvaluator().evaluate(a, b))) <= TOL


@pytest.mark.parametrize("points", [9, 17, 41, 201])
def test_bit_for_bit_on_coarse_universes(points):
    rb = dataclasses.replace(default_rule_base(), universe_points=points)
    a, b = _mesh(np.linspace(-1.2, 1.2, 61))
    python = CompiledFuzzyInference(rb)
    assert np.array_equal(evaluate(python, a, b), python.evaluate(a, b))


def test_bit_for_bit_on_uneven_partitions_and_nan():
    k = [-1.0, -0.76, -0.65, -0.49, 0.58, 0.68, 0.76, 0.89, 1.0]
    terms = ((FuzzyTerm("NB", (k[0], k[0], k[1], k[2])),)
             + tuple(FuzzyTerm(f"T{i}", (k[i], k[i + 1], k[i + 2])) for i in range(1, 6))
             + (FuzzyTerm("PB", (k[6], k[7], k[8], k[8])),))
    rb = dataclasses.replace(default_rule_base(), output=LinguisticVariable("u", (-1.0, 1.0), terms),
                             pi_error=LinguisticVariable("pi_error", (-1.0, 1.0), terms))
    python = CompiledFuzzyInference(rb)
    rng = np.random.default_rng(3)
    x, y = rng.uniform(-1.4, 1.4, 5000), rng.uniform(-1.4, 1.4, 5000)
    x[:10] = k[:9] + [0.0]  # exactly on the knots
    assert np.array_equal(evaluate(python, x, y), python.evaluate(x, y))
    out = evaluate(python, np.array([np.nan, 0.2]), np.array([0.1, np.nan]))
    assert np.all(np.isnan(out))
