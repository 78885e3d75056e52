import json
import math

import pytest

from ipmj.plant.parameters import TABLE_I, VARIATIONS, CartPoleParams, Variation


def test_table_i_values():
    assert (TABLE_I.M, TABLE_I.m, TABLE_I.l, TABLE_I.g) == (1.2, 0.2, 0.36, 9.8)
    assert TABLE_I.pendulum_inertia == pytest.approx(0.2 * 0.36**2 + TABLE_I.bob_inertia, rel=1e-15)


@pytest.mark.parametrize("field", ["M", "m", "l", "g", "bob_inertia"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf, -math.inf])
def test_bad_values_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=rf"{field} must be positive and finite, got {value!r}"):
        CartPoleParams(**{field: value})


def test_non_numbers_are_refused():
    with pytest.raises(ValueError, match="M must be a real number, got '1.2'"):
        CartPoleParams(M="1.2")
    with pytest.raises(ValueError, match="m must be a real number, got True"):
        CartPoleParams(m=True)


def test_unknown_fields_are_refused():
    with pytest.raises(ValueError, match=r"unknown parameter 'mass' \(value 1.0\); allowed: M, bob_inertia, cart_coulomb, cart_damping, force_limit, g, l, m, pivot_damping"):
        CartPoleParams.from_mapping({"mass": 1.0})
    with pytest.raises(ValueError, match=r"unknown parameter 'length' \(factor 1.05\)"):
        TABLE_I.scaled(length=1.05)
    with pytest.raises(ValueError, match="factor for M must be positive and finite, got -1.2"):
        TABLE_I.scaled(M=-1.2)
    with pytest.raises(ValueError, match="unknown parameter 'x'"):
        Variation("bad", {"x": 2.0}, "not a field")


def test_variations():
    assert VARIATIONS["mass_variation"].apply().M == pytest.approx(1.44, rel=1e-15)
    v = VARIATIONS["mass_length_variation"].apply()
    assert (v.M, v.l, v.m, v.g) == pytest.approx((1.38, 0.378, 0.2, 9.8), rel=1e-15)
    assert VARIATIONS["none"].apply() == TABLE_I


# --- plant options (issue 12): damping, dry friction, force limit --------------------------------


def test_plant_options_default_to_the_frictionless_unlimited_plant():
    assert (TABLE_I.cart_damping, TABLE_I.pivot_damping, TABLE_I.cart_coulomb) == (0.0, 0.0, 0.0)
    assert TABLE_I.force_limit == math.inf
    p = CartPoleParams(cart_damping=0.5, pivot_damping=2, cart_coulomb=1.5, force_limit=10)
    assert (p.cart_damping, p.pivot_damping, p.cart_coulomb, p.force_limit) == (0.5, 2.0, 1.5, 10.0)
    assert isinstance(p.pivot_damping, float) and isinstance(p.force_limit, float)
    assert math.copysign(1.0, CartPoleParams(cart_damping=-0.0).cart_damping) == 1.0  # -0.0 stored as 0.0


@pytest.mark.parametrize("field", ["cart_damping", "pivot_damping", "cart_coulomb"])
@pytest.mark.parametrize("value", [-1.0, -1e-300, math.nan, math.inf, -math.inf])
def test_bad_damping_and_friction_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=rf"{field} must be non-negative and finite, got {value!r}"):
        CartPoleParams(**{field: value})


@pytest.mark.parametrize("value", [0.0, -0.0, -5.0, math.nan, -math.inf])
def test_bad_force_limits_are_refused(value):
    with pytest.raises(ValueError, match=rf"force_limit must be positive \(math.inf for no limit\), got {value!r}"):
        CartPoleParams(force_limit=value)
    with pytest.raises(ValueError, match="force_limit must be a real number, got '10'"):
        CartPoleParams(force_limit="10")
    with pytest.raises(ValueError, match="cart_damping must be a real number, got None"):
        CartPoleParams(cart_damping=None)


def test_scaling_and_replacing_the_options():
    assert TABLE_I.scaled(cart_damping=2.0, force_limit=3.0) == TABLE_I  # 0 and inf stay so
    p = TABLE_I.replace(cart_damping=0.5, force_limit=10.0)
    q = p.scaled(cart_damping=1.5, force_limit=0.5, M=1.2)
    assert (q.cart_damping, q.force_limit, q.M) == pytest.approx((0.75, 5.0, 1.44), rel=1e-15)
    assert p.replace(force_limit=None).force_limit == math.inf  # None (JSON's) is no limit
    assert VARIATIONS["mass_variation"].apply(p).cart_damping == 0.5  # variations keep the options
    with pytest.raises(ValueError, match="pivot_damping must be non-negative and finite, got -0.1"):
        p.replace(pivot_damping=-0.1)


@pytest.mark.parametrize("force_limit", [math.inf, 12.5])
def test_as_dict_is_strict_json_and_reads_back_exactly(force_limit):
    p = TABLE_I.scaled(M=1.15, l=1.05).replace(cart_damping=0.1 / 3, pivot_damping=2e-3, cart_coulomb=0.7,
                                               force_limit=force_limit)
    d = p.as_dict()
    assert d["force_limit"] == (None if math.isinf(force_limit) else force_limit)
    text = json.dumps(d, allow_nan=False)
    assert CartPoleParams.from_mapping(json.loads(text)) == p
    assert list(d) == ["M", "m", "l", "g", "bob_inertia", "cart_damping", "pivot_damping", "cart_coulomb",
                       "force_limit"]


def test_mappings_without_the_options_take_the_defaults():
    # Run logs written before the options existed carry only the first five fields.
    old = {"M": 1.44, "m": 0.2, "l": 0.36, "g": 9.8, "bob_inertia": 1e-9}
    assert CartPoleParams.from_mapping(old) == VARIATIONS["mass_variation"].apply()
    assert CartPoleParams.from_mapping({}) == TABLE_I
