"""The loop's API refuses what would silently change a run (issue 11, item 5): limits that are
not positive numbers, and controller outputs that are not real numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ipmj.controllers.base import ControllerBase
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import CartPolePlant
from ipmj.problem.tasks import Step
from ipmj.loop.simulation import simulate, simulate_analytic


class Constant(ControllerBase):
    """Returns ``value`` on every tick (whatever its type)."""

    name = "constant"

    def __init__(self, value):
        self.value = value

    def __call__(self, t, state, reference):
        return self.value


@pytest.fixture(scope="module")
def plant():
    return CartPolePlant(TABLE_I, configuration="hanging")


@pytest.mark.parametrize("limit", ["angle_limit", "track_limit", "force_limit"])
@pytest.mark.parametrize("value", [-5.0, 0.0, math.nan, -math.inf, True, "10"])
def test_limits_must_be_positive_numbers(plant, limit, value):
    for run in (lambda: simulate(plant, Constant(0.0), reference=Step(0.0), duration=0.01, **{limit: value}),
                lambda: simulate_analytic(TABLE_I, Constant(0.0), configuration="hanging", reference=Step(0.0),
                                          duration=0.01, **{limit: value})):
        with pytest.raises(ValueError, match=f"{limit} must be a positive number"):
            run()


def test_infinite_limits_mean_none(plant):
    run = simulate(plant, Constant(1.0), reference=Step(0.0), duration=0.05, angle_limit=math.inf,
                   track_limit=math.inf, force_limit=math.inf)
    assert run.status == "completed" and np.all(run.force_applied == 1.0)


@pytest.mark.parametrize("output", [True, False, "0.5", b"1", None, 1 + 2j, [0.5], np.array([0.5])])
def test_an_output_that_is_not_a_real_number_ends_the_run_as_error(plant, output):
    for simulate_it in (lambda c: simulate(plant, c, reference=Step(0.0), duration=0.05),
                        lambda c: simulate_analytic(TABLE_I, c, configuration="hanging", reference=Step(0.0),
                                                    duration=0.05)):
        run = simulate_it(Constant(output))
        assert run.status == "error" and run.end_time == 0.0 and len(run) == 1
        assert run.reason == (f"controller returned {output!r} ({type(output).__name__}), "
                              "not a real number of newtons")
        assert np.isnan(run.force_applied[0])


@pytest.mark.parametrize("output", [np.float64(0.75), np.float32(0.75), 3, np.int64(3), np.array(0.75)])
def test_real_numbers_of_any_numeric_type_are_forces(plant, output):
    as_float = simulate(plant, Constant(float(output)), reference=Step(0.0), duration=0.05)
    run = simulate(plant, Constant(output), reference=Step(0.0), duration=0.05)
    assert run.status == "completed" and np.array_equal(run.state, as_float.state)
    assert np.all(run.force_commanded == float(output))
