"""A control tick of several physics steps: exactly that many ``mj_step``, force held across them.

``simulate(..., control_period=P)`` on a plant with timestep ``h`` evaluates the controller
once every ``k = P / h`` physics steps and holds its force over the ``k`` steps. Checked
against an explicit loop (set ``ctrl``, ``mj_step`` k times) bit for bit, through the time
MuJoCo itself has reached, and on the analytic plant against explicit RK4 steps.
"""

import mujoco
import numpy as np
import pytest

from ipmj.paper import printed as paper
from ipmj.controllers.base import ControllerBase
from ipmj.controllers.lqr import LQRController, lqr_design, reference_gain
from ipmj.plant.disturbances import InputNoise
from ipmj.plant.equations import linearise, rk4_step
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import CartPolePlant
from ipmj.problem.tasks import Step
from ipmj.loop.simulation import simulate, simulate_analytic

NOISE = InputNoise(std=0.5, hold=0.01)


def lqr(configuration):
    lin = linearise(TABLE_I, configuration)
    k = lqr_design(lin, paper.LQR_Q_DIAG, paper.LQR_R).K
    return LQRController(k, N=reference_gain(lin, k, 2))


class ClockReading(ControllerBase):
    """Wraps a controller and notes MuJoCo's own clock (``data.time``) at every evaluation."""

    name = "clock_reading"

    def __init__(self, inner, data):
        self.inner, self.data, self.clock = inner, data, []

    def reset(self):
        self.inner.reset()
        self.clock = []

    def __call__(self, t, state, reference):
        self.clock.append(float(self.data.time))
        return self.inner(t, state, reference)


@pytest.mark.parametrize("configuration", ["upright", "hanging"])
@pytest.mark.parametrize("period, duration", [(0.005, 1.0), (0.003, 0.9), (0.002, 0.5)])
def test_multi_step_tick_equals_explicit_loop(configuration, period, duration):
    steps = int(round(period / 0.001))
    ticks = int(round(duration / period))
    plant = CartPolePlant(configuration=configuration)
    controller = ClockReading(lqr(configuration), plant.data)
    run = simulate(plant, controller, reference=Step(0.3), duration=duration, control_period=period,
                   disturbance=NOISE, seed=5)
    assert run.status == "completed" and len(run) == ticks
    assert np.array_equal(run.time, np.arange(ticks) * period)
    # MuJoCo's clock: every tick starts exactly `steps` physics steps after the previous one.
    assert len(controller.clock) == ticks
    assert np.allclose(controller.clock, np.arange(ticks) * period, rtol=0, atol=1e-12)
    assert plant.data.time == pytest.approx(duration, abs=1e-12)

    explicit = CartPolePlant(configuration=configuration)
    law = lqr(configuration)
    dist = NOISE.sample(np.arange(ticks) * period, np.random.default_rng(5))
    states, forces = [], []
    for k in range(ticks):
        s = explicit.state()
        states.append(s)
        u = law(k * period, s, 0.3) + dist[k]
        forces.append(u)
        explicit.data.ctrl[0] = u  # held over the whole tick
        for _ in range(steps):
            mujoco.mj_step(explicit.model, explicit.data)
    assert np.array_equal(run.state, np.array(states))
    assert np.array_equal(run.force_applied, np.array(forces))
    assert np.array_equal(run.final_state, explicit.state())
    assert plant.data.time == explicit.data.time


def test_force_is_held_across_the_steps_of_a_tick():
    # A force that changes every tick: within a tick the cart's acceleration is constant
    # (no pendulum mass to couple, so x'' = F / M exactly between ticks).
    class Alternating(ControllerBase):
        name = "alternating"

        def __init__(self):
            self.n = 0

        def reset(self):
            self.n = 0

        def __call__(self, t, state, reference):
            self.n += 1
            return 2.0 if self.n % 2 else -1.0

    params = TABLE_I.replace(m=1e-9)
    plant = CartPolePlant(params, configuration="hanging")
    run = simulate(plant, Alternating(), reference=Step(0.0), duration=0.1, control_period=0.005)
    assert np.array_equal(run.force_applied, np.where(np.arange(20) % 2 == 0, 2.0, -1.0))
    # Velocity gain over each tick = F * period / (M + m), i.e. the force acted for the whole tick.
    dv = np.diff(np.r_[run.state[:, 3], run.final_state[3]])
    expected = run.force_applied * 0.005 / (params.M + params.m)
    assert np.allclose(dv, expected, rtol=1e-6, atol=0)


def test_period_that_is_not_a_round_float_multiple_of_the_timestep():
    # 0.0006 / 0.0002 is 2.9999999999999996 in floating point: still 3 physics steps per tick.
    plant = CartPolePlant(configuration="hanging", timestep=0.0002)
    run = simulate(plant, lqr("hanging"), reference=Step(0.3), duration=0.06, control_period=0.0006)
    assert run.status == "completed" and len(run) == 100
    assert plant.data.time == pytest.approx(0.06, abs=1e-12)


@pytest.mark.parametrize("duration", [0.7, 2.3])
def test_number_of_ticks_is_rounded(duration):
    # 0.7 / 0.001 is 699.999...: still 700 ticks (and 2.3 / 0.005 is 459.999...: 460).
    for period in (0.001, 0.005):
        run = simulate(CartPolePlant(configuration="hanging"), lqr("hanging"), reference=Step(0.3),
                       duration=duration, control_period=period)
        assert len(run) == round(duration / period)
        assert run.end_time == pytest.approx(duration, abs=1e-12)


@pytest.mark.parametrize("configuration", ["upright", "hanging"])
def test_analytic_multi_step_tick_equals_explicit_rk4(configuration):
    period, h = 0.005, 0.001
    run = simulate_analytic(TABLE_I, lqr(configuration), configuration=configuration, reference=Step(0.3),
                            duration=1.0, control_period=period, timestep=h)
    law = lqr(configuration)
    state = np.zeros(4)
    states = []
    for k in range(200):
        states.append(state.copy())
        u = law(k * period, state, 0.3)
        for _ in range(5):
            state = rk4_step(state, u, h, TABLE_I, configuration)
    assert np.array_equal(run.state, np.array(states))
    assert np.array_equal(run.final_state, state)
    # And the MuJoCo plant with the same 5 ms tick agrees to rounding.
    mj = simulate(CartPolePlant(configuration=configuration), lqr(configuration), reference=Step(0.3),
                  duration=1.0, control_period=period)
    assert np.max(np.abs(mj.state - run.state)) < 1e-9
