"""Plant options (issue 12) through the engines: the recorded applied force is the plant's.

With a finite ``force_limit`` the plant (MuJoCo's ``ctrlrange``) clamps the force. Both
engines clamp the force they write into ``ctrl`` and record to ``min(simulate's force_limit,
plant.params.force_limit)``, which MuJoCo's own clamp then leaves as it is: a run on a limited
plant equals, bit for bit, a run on the unlimited plant with ``simulate(force_limit=...)``, and
the native engine equals the Python engine on a damped, dry-friction, limited plant.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from ipmj.gains.build import build_controller
from ipmj.plant.disturbances import InputNoise
from ipmj.gains.sets import FAMILIES, resolve_gains
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import CartPolePlant
from ipmj.problem.tasks import Step
from ipmj.loop.record import Run
from ipmj.runs.scenario import Scenario, run_scenario
from ipmj.loop.simulation import simulate, simulate_analytic

LIMIT = 10.0  # N: below the forces the tuned gains command at the start of a step
OPTIONS = dict(cart_damping=0.5, pivot_damping=0.01, cart_coulomb=1.0, force_limit=LIMIT)
TRAJECTORY = ("time", "state", "reference", "force_commanded", "force_applied", "disturbance", "internals",
              "final_state")


def assert_same_trajectory(a: Run, b: Run) -> None:
    """Every array bit for bit (NaN where NaN), status, reason and end time."""
    for f in TRAJECTORY:
        x, y = getattr(a, f), getattr(b, f)
        assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), f
    assert (a.status, a.reason, a.end_time) == (b.status, b.reason, b.end_time)


def assert_saturated(run: Run) -> None:
    """The limit mattered: the command went beyond it, the applied force never did."""
    applied, commanded = run.force_applied[:-1], run.force_commanded[:-1]  # the last may be NaN
    assert np.nanmax(np.abs(commanded + run.disturbance[:-1])) > LIMIT
    assert np.nanmax(np.abs(applied)) == LIMIT
    inside = np.abs(commanded + run.disturbance[:-1]) <= LIMIT
    assert np.array_equal(applied[inside], (commanded + run.disturbance[:-1])[inside])


@pytest.mark.parametrize("family", FAMILIES)
def test_native_equals_python_on_a_damped_limited_plant(family):
    saturated, statuses = 0, set()
    for conf, task, cond, gains in itertools.product(("upright", "hanging"), ("position", "velocity"),
                                                     ("nominal", "disturbance"), ("tuned", "paper")):
        s = Scenario(family, task, cond, conf, gains, 1, duration=1.0, **OPTIONS)
        py, nat = run_scenario(s, engine="python"), run_scenario(s, engine="native")
        assert_same_trajectory(py, nat)
        statuses.add(nat.status)
        assert py.metadata == nat.metadata and py.model_xml_source == nat.model_xml_source
        assert nat.metadata["params"]["force_limit"] == LIMIT and nat.metadata["params"]["cart_damping"] == 0.5
        assert np.nanmax(np.abs(nat.force_applied)) <= LIMIT
        if np.nanmax(np.abs(nat.force_commanded + nat.disturbance)) > LIMIT:
            assert_saturated(nat)
            saturated += 1
    assert saturated >= 2  # the limit was reached in some runs of every family
    assert statuses == {"completed", "fell"}  # the paper's upright gains fall: reasons and times compared


@pytest.mark.parametrize("engine", ["python", "native"])
@pytest.mark.parametrize("configuration", ["upright", "hanging"])
@pytest.mark.parametrize("family", ["lqr", "hybrid"])
def test_a_plant_limit_is_the_same_run_as_the_loops_limit(family, configuration, engine):
    damped = TABLE_I.replace(cart_damping=0.5, pivot_damping=0.01, cart_coulomb=1.0)
    s = Scenario(family, "position", configuration=configuration)
    controller = build_controller(family, resolve_gains(s), task_name="position", configuration=configuration)
    kw = dict(reference=Step(1.0, start=0.1), duration=1.5, disturbance=InputNoise(std=4.0, hold=0.01), seed=3,
              engine=engine)
    limited = simulate(CartPolePlant(damped.replace(force_limit=LIMIT), configuration=configuration), controller,
                       **kw)
    by_loop = simulate(CartPolePlant(damped, configuration=configuration), controller, force_limit=LIMIT, **kw)
    both = simulate(CartPolePlant(damped.replace(force_limit=LIMIT), configuration=configuration), controller,
                    force_limit=2 * LIMIT, **kw)  # the smaller of the two limits applies
    assert_same_trajectory(limited, by_loop)
    assert_same_trajectory(limited, both)
    assert_saturated(limited)  # (a 1 m step is too much for the upright pendulum at 10 N: it falls)


def test_the_analytic_plant_records_its_limit_too():
    damped = TABLE_I.replace(cart_damping=0.5, pivot_damping=0.01)
    s = Scenario("lqr", "position", configuration="hanging")
    controller = build_controller("lqr", resolve_gains(s), task_name="position", configuration="hanging")
    kw = dict(configuration="hanging", reference=Step(1.0), duration=1.0,
              disturbance=InputNoise(std=4.0, hold=0.01), seed=5)
    limited = simulate_analytic(damped.replace(force_limit=LIMIT), controller, **kw)
    by_loop = simulate_analytic(damped, controller, force_limit=LIMIT, **kw)
    assert_same_trajectory(limited, by_loop)
    assert_saturated(limited)


def test_without_a_limit_the_applied_force_is_commanded_plus_disturbance():
    s = Scenario("pid", "position", "disturbance", "hanging", "tuned", 2, duration=1.0, cart_damping=0.5,
                 force_limit=math.inf)
    run = run_scenario(s)
    assert math.isinf(run.metadata["params"]["force_limit"] or math.inf)
    total = run.force_commanded + run.disturbance
    assert np.array_equal(run.force_applied, total, equal_nan=True)
