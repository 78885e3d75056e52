"""Saturation of the applied force (``force_limit``): clamped, exactly, and what the plant gets.

The force on the cart is ``clip(commanded + disturbance, -limit, +limit)``. A large input noise
on a hanging-pendulum LQR run drives the sum past the limit on both sides many times, and
leaves many ticks inside it.
"""

import mujoco
import numpy as np

from ipmj.paper import printed as paper
from ipmj.controllers.lqr import LQRController, lqr_design, reference_gain
from ipmj.plant.disturbances import InputNoise
from ipmj.plant.equations import linearise
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import CartPolePlant
from ipmj.problem.tasks import Step
from ipmj.loop.simulation import simulate, simulate_analytic

LIMIT = 3.0  # N
NOISE = InputNoise(std=4.0, hold=0.01)  # N, s: often beyond the limit, often inside it
SEED = 11
DURATION = 2.0  # s


def lqr(configuration="hanging"):
    lin = linearise(TABLE_I, configuration)
    k = lqr_design(lin, paper.LQR_Q_DIAG, paper.LQR_R).K
    return LQRController(k, N=reference_gain(lin, k, 2))


def saturated_run(**kw):
    return simulate(CartPolePlant(configuration="hanging"), lqr(), reference=Step(1.0), duration=DURATION,
                    disturbance=NOISE, seed=SEED, force_limit=LIMIT, **kw)


def test_applied_force_is_the_clipped_sum_of_command_and_disturbance():
    run = saturated_run()
    assert run.status == "completed"
    total = run.force_commanded + run.disturbance
    above, below = total > LIMIT, total < -LIMIT
    inside = ~(above | below)
    # Both sides and the inside are exercised, also where the command alone is inside the limit.
    assert above.sum() > 50 and below.sum() > 50 and inside.sum() > 50
    assert np.sum(above & (np.abs(run.force_commanded) <= LIMIT)) > 10
    assert np.sum(below & (np.abs(run.force_commanded) <= LIMIT)) > 10
    assert np.all(np.abs(run.force_applied) <= LIMIT)
    assert np.all(run.force_applied[above] == LIMIT)
    assert np.all(run.force_applied[below] == -LIMIT)
    assert np.array_equal(run.force_applied[inside], total[inside])


def test_saturation_changes_the_run():
    limited = saturated_run()
    free = simulate(CartPolePlant(configuration="hanging"), lqr(), reference=Step(1.0), duration=DURATION,
                    disturbance=NOISE, seed=SEED)
    assert np.array_equal(limited.disturbance, free.disturbance)
    assert np.max(np.abs(free.force_applied)) > 2 * LIMIT
    assert np.max(np.abs(limited.state - free.state)) > 1e-3


def test_the_plant_receives_the_saturated_force():
    run = saturated_run()
    # Open loop: the logged applied forces, held one tick each, reproduce the run bit for bit.
    plant = CartPolePlant(configuration="hanging")
    states = []
    for f in run.force_applied:
        states.append(plant.state())
        plant.data.ctrl[0] = f
        mujoco.mj_step(plant.model, plant.data)
    assert np.array_equal(run.state, np.array(states))
    assert np.array_equal(run.final_state, plant.state())


def test_analytic_plant_saturates_the_same_way():
    run = saturated_run()
    analytic = simulate_analytic(TABLE_I, lqr(), configuration="hanging", reference=Step(1.0),
                                 duration=DURATION, disturbance=NOISE, seed=SEED, force_limit=LIMIT)
    assert analytic.status == "completed"
    assert np.all(np.abs(analytic.force_applied) <= LIMIT)
    # Same law, same noise, same clipping: RK4 on both sides, so they differ by rounding only.
    assert np.max(np.abs(analytic.state - run.state)) < 1e-9
    assert np.max(np.abs(analytic.force_applied - run.force_applied)) < 1e-8
