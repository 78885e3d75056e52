"""Tests for ipmj.controllers.fuzzy: compiled evaluator vs skfuzzy, shape of the map, controller."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest

from ipmj.controllers.fuzzy import (
    DEFAULTS,
    CompiledFuzzyInference,
    FuzzyPIDController,
    FuzzyTerm,
    LinguisticVariable,
    RuleBase,
    SkfuzzyEvaluator,
    default_rule_base,
    diagonal_rule_table,
)

TOL = 1e-9  # required agreement with skfuzzy, on the normalised output universe
GRID = np.linspace(-1.5, 1.5, 101)  # beyond the [-1, 1] universes on purpose


@pytest.fixture(scope="module")
def compiled() -> CompiledFuzzyInference:
    return CompiledFuzzyInference()


@pytest.fixture(scope="module")
def reference() -> SkfuzzyEvaluator:
    return SkfuzzyEvaluator()


@pytest.fixture(scope="module")
def grid_values(reference, compiled):
    """(reference, compiled) on the 101 x 101 grid; reference through skfuzzy's array path."""
    a, b = np.meshgrid(GRID, GRID, indexing="ij")
    return reference.evaluate(a, b), compiled.evaluate(a, b)


# --------------------------------------------------------------------------- against skfuzzy


def test_compiled_equals_skfuzzy_on_full_grid(grid_values):
    ref, comp = grid_values
    assert ref.shape == comp.shape == (101, 101)
    assert np.all(np.isfinite(ref))
    assert np.max(np.abs(comp - ref)) <= TOL


def test_array_path_equals_scalar_compute(reference, compiled, grid_values):
    # The grid reference used skfuzzy's array inputs; check a random subsample against the
    # plain scalar ControlSystemSimulation.compute() (~20 ms a call, hence the subsample).
    ref_grid, _ = grid_values
    rng = np.random.default_rng(7)
    idx = rng.choice(GRID.size**2, size=40, replace=False)
    for k in idx:
        i, j = divmod(int(k), GRID.size)
        scalar = reference(GRID[i], GRID[j])
        assert abs(scalar - ref_grid[i, j]) <= 1e-12
        assert abs(compiled(GRID[i], GRID[j]) - scalar) <= TOL


@pytest.mark.parametrize("points", [9, 17, 41])
def test_compiled_equals_skfuzzy_on_coarse_universes(points):
    # Coarse output grids make skfuzzy's chords across the crossings of clipped terms large;
    # the compiled evaluator must follow them exactly, not the true centroid.
    rb = dataclasses.replace(default_rule_base(), universe_points=points)
    g = np.linspace(-1.2, 1.2, 31)
    a, b = np.meshgrid(g, g, indexing="ij")
    ref = SkfuzzyEvaluator(rb).evaluate(a, b)
    comp = CompiledFuzzyInference(rb).evaluate(a, b)
    assert np.max(np.abs(comp - ref)) <= TOL


def test_compiled_equals_skfuzzy_on_uneven_partitions():
    # Knots anywhere on the 0.01 grid, shoulders of unequal width: not just the default.
    k = [-1.0, -0.76, -0.65, -0.49, 0.58, 0.68, 0.76, 0.89, 1.0]
    terms = ((FuzzyTerm("NB", (k[0], k[0], k[1], k[2])),)
             + tuple(FuzzyTerm(f"T{i}", (k[i], k[i + 1], k[i + 2])) for i in range(1, 6))
             + (FuzzyTerm("PB", (k[6], k[7], k[8], k[8])),))
    base = default_rule_base()
    rb = dataclasses.replace(base, output=LinguisticVariable("u", (-1.0, 1.0), terms),
                             pi_error=LinguisticVariable("pi_error", (-1.0, 1.0), terms))
    g = np.linspace(-1.3, 1.3, 41)
    a, b = np.meshgrid(g, g, indexing="ij")
    ref = SkfuzzyEvaluator(rb).evaluate(a, b)
    assert np.max(np.abs(CompiledFuzzyInference(rb).evaluate(a, b) - ref)) <= TOL


def test_skfuzzy_gives_no_output_when_no_rule_fires():
    # Why the partitions must cover the universe: skfuzzy then leaves the output unset.
    v = LinguisticVariable("a", (-1.0, 1.0), (FuzzyTerm("L", (-1.0, -0.9, -0.8)),
                                              FuzzyTerm("H", (0.8, 0.9, 1.0))))
    rb = RuleBase(v, dataclasses.replace(v, name="b"), dataclasses.replace(v, name="u"),
                  ((0, 1), (1, 0)), 21)
    with pytest.raises(KeyError):
        SkfuzzyEvaluator(rb)(0.0, 0.0)
    with pytest.raises(ValueError, match="Ruspini partition"):
        CompiledFuzzyInference(rb)


def test_compiled_rejects_breakpoints_off_the_grid():
    rb = dataclasses.replace(default_rule_base(), universe_points=100)  # step 2/99
    with pytest.raises(ValueError, match="not on the 100-point universe grid"):
        CompiledFuzzyInference(rb)


# --------------------------------------------------------------------------- shape of the map


def test_zero_at_origin(compiled):
    assert abs(compiled(0.0, 0.0)) <= 1e-15


def test_odd_symmetry(grid_values):
    _, comp = grid_values
    # GRID is symmetric, so (-a, -b) is the grid reversed along both axes.
    assert np.max(np.abs(comp + comp[::-1, ::-1])) <= 1e-12


def test_monotone_along_diagonal(compiled):
    x = np.linspace(-0.5, 0.5, 201)  # where (P+I) + Δe spans [-1, 1]
    assert np.all(np.diff(compiled.evaluate(x, x)) > 0.0)


def test_monotone_in_each_input_until_saturation(compiled):
    g = np.linspace(-1.0, 1.0, 201)
    a, b = np.meshgrid(g, g, indexing="ij")
    u, s = compiled.evaluate(a, b), np.abs(a + b)
    for axis in (0, 1):
        du = np.diff(u, axis=axis)
        reach = np.maximum(s[:-1] if axis == 0 else s[:, :-1], s[1:] if axis == 0 else s[:, 1:])
        assert np.all(du[reach <= 0.75] >= 0.0)


def test_saturated_corner_wobbles_by_the_clip_level(compiled):
    # Beyond |(P+I) + Δe| ~ 0.75 only the shoulder fires, clipped at max(mu_PM, mu_PB), which
    # dips to 1/2 on the PM-PB crossing: the centroid of a clipped shoulder moves inwards.
    x = np.linspace(0.5, 1.5, 201)
    u = compiled.evaluate(x, x)
    assert u.max() == pytest.approx(29.0 / 36.0, abs=1e-15)  # PB at full height
    assert u.min() == pytest.approx(131.0 / 168.0, abs=1e-15)  # PB clipped at 1/2
    assert x[np.argmin(u)] == pytest.approx(0.625)


def test_saturation_beyond_universe(compiled):
    for b in (-2.0, -0.3, 0.0, 0.55, 1.0, 7.0):
        assert compiled(5.0, b) == compiled(1.0, b)
        assert compiled(-3.0, b) == compiled(-1.0, b)
        assert compiled(b, 1e6) == compiled(b, 1.0)
    # PB alone fires: the centroid of the trapezoid (0.5, 0.75, 1, 1) is 29/36.
    assert compiled(9.0, 9.0) == pytest.approx(29.0 / 36.0, abs=1e-15)
    assert compiled(-9.0, -9.0) == pytest.approx(-29.0 / 36.0, abs=1e-15)


def test_nan_input_gives_nan(compiled):
    assert math.isnan(compiled(math.nan, 0.0))
    assert math.isnan(compiled(0.0, math.nan))


def test_rule_base_data():
    rb = default_rule_base()
    assert rb.table == diagonal_rule_table(7) == DEFAULTS.rule_table
    for i in range(7):
        for j in range(7):
            assert rb.table[i][j] == min(max(i + j - 3, 0), 6)
    assert [t.shape for t in rb.output.terms] == ["trapezoid"] + ["triangle"] * 5 + ["trapezoid"]
    x = np.linspace(-1.0, 1.0, 401)
    total = [sum(t.membership(v) for t in rb.pi_error.terms) for v in x]
    assert np.allclose(total, 1.0, atol=1e-12)  # Ruspini partition: some rule always fires
    with pytest.raises(dataclasses.FrozenInstanceError):
        rb.universe_points = 3  # type: ignore[misc]


# --------------------------------------------------------------------------- controller


def _state(theta=0.0, theta_dot=0.0, x=0.0, x_dot=0.0) -> np.ndarray:
    return np.array([theta, theta_dot, x, x_dot])


def test_integral_advances_once_per_call():
    T = 0.002
    c = FuzzyPIDController(kp=0.0, ki=3.0, kd=0.0, sample_time=T, pi_scale=0.1)
    e = 0.25  # reference 0.25, cart at 0
    for n in range(1, 6):
        c(0.0, _state(), e)  # same t every call: time does not drive the integral
        assert c.integral == pytest.approx(n * e * T, rel=1e-15)
        assert c.signals()[0] == pytest.approx(3.0 * n * e * T * 0.1, rel=1e-15)


def test_signals_and_output():
    T = DEFAULTS.sample_time
    c = FuzzyPIDController(kp=2.0, ki=1.0, kd=0.5)
    ev = CompiledFuzzyInference()
    u1 = c(0.0, _state(x=0.1), 0.3)
    e1 = 0.3 - 0.1
    pi1 = (2.0 * e1 + 1.0 * e1 * T) * DEFAULTS.pi_scale
    assert c.signals() == pytest.approx((pi1, 0.0, u1), rel=1e-15)  # no derivative kick
    assert u1 == DEFAULTS.output_scale * ev(pi1, 0.0)
    u2 = c(T, _state(x=0.1004), 0.3)
    e2 = 0.3 - 0.1004
    pi2 = (2.0 * e2 + 1.0 * (e1 + e2) * T) * DEFAULTS.pi_scale
    de2 = 0.5 * (e2 - e1) / T * DEFAULTS.de_scale
    assert c.signals()[:2] == pytest.approx((pi2, de2), rel=1e-12)
    assert u2 == pytest.approx(DEFAULTS.output_scale * ev(pi2, de2), rel=1e-15)
    assert len(c.signals()) == len(c.signal_names) == 3
    assert isinstance(c.name, str)


@pytest.mark.parametrize("index, sign", [(0, 1), (1, -1), (2, 1), (3, -1)])
def test_output_index_and_sign(index, sign):
    c = FuzzyPIDController(output_index=index, sign=sign, kp=1.0, ki=0.0, kd=0.0)
    state = np.array([0.01, 0.02, 0.03, 0.04])
    c(0.0, state, 0.5)
    assert c.signals()[0] == pytest.approx((0.5 - sign * state[index]) * DEFAULTS.pi_scale)


def test_reset_restores_initial_state():
    c = FuzzyPIDController()
    rng = np.random.default_rng(3)
    xs = rng.normal(0.0, 0.05, 50)
    first = [c(k * 1e-3, _state(x=x), 0.3) for k, x in enumerate(xs)]
    assert c.integral != 0.0
    c.reset()
    assert c.integral == 0.0 and c.signals() == (0.0, 0.0, 0.0)
    again = [c(k * 1e-3, _state(x=x), 0.3) for k, x in enumerate(xs)]
    assert again == first


@pytest.mark.parametrize("kwargs, name", [
    ({"sample_time": 0.0}, "sample_time"),
    ({"sample_time": -1e-3}, "sample_time"),
    ({"sample_time": math.nan}, "sample_time"),
    ({"sample_time": math.inf}, "sample_time"),
    ({"output_index": 4}, "output_index"),
    ({"output_index": -1}, "output_index"),
    ({"output_index": 2.0}, "output_index"),
    ({"output_index": True}, "output_index"),
    ({"sign": 0}, "sign"),
    ({"sign": 2.0}, "sign"),
    ({"kp": math.nan}, "kp"),
    ({"ki": math.inf}, "ki"),
    ({"kd": "fast"}, "kd"),
    ({"pi_scale": 0.0}, "pi_scale"),
    ({"de_scale": -0.1}, "de_scale"),
    ({"output_scale": math.nan}, "output_scale"),
])
def test_bad_arguments_raise_value_error(kwargs, name):
    (value,) = kwargs.values()
    with pytest.raises(ValueError) as info:
        FuzzyPIDController(**kwargs)
    msg = str(info.value)
    assert name in msg and repr(value) in msg


def test_controllers_import_neither_mujoco_nor_skfuzzy():
    code = ("import sys, ipmj.controllers.fuzzy as f; f.FuzzyPIDController(); "
            "print('mujoco' in sys.modules, 'skfuzzy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False", "False"]
