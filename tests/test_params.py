import math

import pytest

from ipmj.params import TABLE_I, VARIATIONS, CartPoleParams, Variation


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
    with pytest.raises(ValueError, match=r"unknown parameter 'mass' \(value 1.0\); allowed: M, bob_inertia, g, l, m"):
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
