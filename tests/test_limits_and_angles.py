"""Both sides of the run's limits, and the angle wrap at its boundary.

A run ``fell`` when ``|x|`` passes the track limit or ``|theta|`` the angle limit: on either
side. Angles are wrapped to (-pi, pi]: -pi itself (and every odd multiple of pi) maps to +pi.
"""

import math

import numpy as np
import pytest

from ipmj.paper import printed as paper
from ipmj.controllers.lqr import LQRController, lqr_design, reference_gain
from ipmj.plant.disturbances import Impulse, StepDisturbance
from ipmj.plant.equations import controller_angle, linearise, wrap_angle
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import CartPolePlant
from ipmj.problem.tasks import Step
from ipmj.loop.simulation import simulate, simulate_analytic


def lqr(configuration):
    lin = linearise(TABLE_I, configuration)
    k = lqr_design(lin, paper.LQR_Q_DIAG, paper.LQR_R).K
    return LQRController(k, N=reference_gain(lin, k, 2))


@pytest.mark.parametrize("engine", ["native", "python"])
@pytest.mark.parametrize("push", [30.0, -30.0])
def test_cart_past_either_track_end_falls(push, engine):
    for run in (
        simulate(CartPolePlant(configuration="hanging"), lqr("hanging"), reference=Step(0.0), duration=5.0,
                 disturbance=StepDisturbance(magnitude=push, start=0.0), track_limit=0.5, engine=engine),
        simulate_analytic(TABLE_I, lqr("hanging"), configuration="hanging", reference=Step(0.0), duration=5.0,
                          disturbance=StepDisturbance(magnitude=push, start=0.0), track_limit=0.5),
    ):
        assert run.status == "fell" and "track limit" in run.reason
        x = run.state[:, 2]
        assert math.copysign(1.0, x[-1]) == math.copysign(1.0, push) and abs(x[-1]) > 0.5
        assert np.all(np.abs(x[:-1]) <= 0.5)


@pytest.mark.parametrize("engine", ["native", "python"])
@pytest.mark.parametrize("push", [300.0, -300.0])
def test_pendulum_past_either_angle_limit_falls(push, engine):
    run = simulate(CartPolePlant(), lqr("upright"), reference=Step(0.0), duration=3.0,
                   disturbance=Impulse(magnitude=push, start=0.2, duration=0.05), angle_limit=0.5,
                   engine=engine)
    assert run.status == "fell" and "pendulum angle" in run.reason
    theta = run.state[:, 0]
    # Pushing the cart towards +x tips the bob back towards -x (theta < 0), and the reverse.
    assert math.copysign(1.0, theta[-1]) == -math.copysign(1.0, push) and abs(theta[-1]) > 0.5
    assert np.all(np.abs(theta[:-1]) <= 0.5)


def test_wrap_angle_boundary():
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi) == math.pi
    assert wrap_angle(-3 * math.pi) == math.pi
    assert wrap_angle(0.0) == 0.0 and wrap_angle(-0.5) == -0.5  # inside: unchanged
    # The array path of controller_angle follows the same rule.
    q = np.array([-math.pi, math.pi, 3 * math.pi, -3 * math.pi, 0.25])
    assert np.array_equal(controller_angle(q, "upright"), [math.pi, math.pi, math.pi, math.pi, 0.25])
    assert controller_angle(0.0, "hanging") == math.pi  # hinge 0 is the hanging pendulum upside down


def test_wrap_angle_is_a_whole_number_of_turns_into_the_interval(rng):
    a = np.r_[rng.uniform(-50, 50, 2000), np.arange(-9, 10) * math.pi]
    for v in a.tolist():
        w = wrap_angle(v)
        assert -math.pi < w <= math.pi
        turns = (v - w) / (2 * math.pi)
        assert abs(turns - round(turns)) < 1e-12 * max(1.0, abs(v))
    arr = controller_angle(a, "upright")
    assert np.array_equal(arr, [wrap_angle(v) for v in a.tolist()])
