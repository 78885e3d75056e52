"""The 1 kHz closed loop: callback discipline, faults, determinism (issue 3)."""

import math
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from ipmj.paper import printed as paper
from ipmj.controllers.base import ControllerBase
from ipmj.controllers.lqr import LQRController, lqr_design, reference_gain
from ipmj.plant.disturbances import Impulse, InputNoise, StepDisturbance
from ipmj.plant.equations import linearise
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import CartPolePlant
from ipmj.problem.tasks import Step
from ipmj.loop.simulation import control_callback, simulate, simulate_analytic, ticks_per_step


def lqr_for(configuration, params=TABLE_I):
    lin = linearise(params, configuration)
    design = lqr_design(lin, paper.LQR_Q_DIAG, paper.LQR_R)
    return LQRController(design.K, N=reference_gain(lin, design.K, 2))


class Counting(ControllerBase):
    """Wraps a controller and counts its evaluations."""

    name = "counting"

    def __init__(self, inner):
        self.inner, self.calls = inner, 0

    def reset(self):
        self.inner.reset()
        self.calls = 0

    def __call__(self, t, state, reference):
        self.calls += 1
        return self.inner(t, state, reference)


@pytest.mark.parametrize("configuration", ["upright", "hanging"])
def test_controller_runs_once_per_tick_and_equals_explicit_loop(configuration):
    plant = CartPolePlant(configuration=configuration)
    assert plant.integrator == "RK4"
    controller = Counting(lqr_for(configuration))
    noise = InputNoise(std=0.5, hold=0.01)
    run = simulate(plant, controller, reference=Step(0.3), duration=1.0, disturbance=noise, seed=3)
    assert run.status == "completed" and controller.calls == 1000 and len(run) == 1000

    # The same thing by hand: no callback, the controller called before each mj_step.
    explicit = CartPolePlant(configuration=configuration)
    ctrl = lqr_for(configuration)
    dist = noise.sample(np.arange(1000) * 0.001, np.random.default_rng(3))
    states, forces = [], []
    for k in range(1000):
        s = explicit.state()
        states.append(s)
        u = ctrl(k * 0.001, s, 0.3) + dist[k]
        forces.append(u)
        explicit.data.ctrl[0] = u
        mujoco.mj_step(explicit.model, explicit.data)
    assert np.array_equal(run.state, np.array(states))
    assert np.array_equal(run.force_applied, np.array(forces))
    assert np.array_equal(run.final_state, explicit.state())


def test_extra_mj_forward_calls_do_not_evaluate_the_controller():
    plant = CartPolePlant()
    controller = Counting(lqr_for("upright"))

    class Forwarding(ControllerBase):
        name = "forwarding"

        def __call__(self, t, state, reference):
            mujoco.mj_forward(plant.model, plant.data)  # re-enters the callback
            return controller(t, state, reference)

        def reset(self):
            controller.reset()

    run = simulate(plant, Forwarding(), reference=Step(0.3), duration=0.2)
    assert run.status == "completed" and controller.calls == 200


def test_previous_callback_restored_after_normal_end_and_exception():
    seen = []

    def previous(m, d):
        seen.append(id(d))

    plant, other = CartPolePlant(), CartPolePlant()  # compiled before any callback is set
    mujoco.set_mjcb_control(previous)
    try:
        simulate(plant, lqr_for("upright"), reference=Step(0.1), duration=0.05)
        assert mujoco.get_mjcb_control() is previous

        class Raising(ControllerBase):
            name = "raising"

            def __call__(self, t, state, reference):
                raise RuntimeError("controller bug")

        run = simulate(plant, Raising(), reference=Step(0.1), duration=0.05)
        assert run.status == "error"
        assert mujoco.get_mjcb_control() is previous
        with pytest.raises(RuntimeError):
            with control_callback(plant.data, lambda m, d: None):
                raise RuntimeError("boom")
        assert mujoco.get_mjcb_control() is previous
        # Another MjData stepped meanwhile still reaches the previous callback.
        seen.clear()
        with control_callback(plant.data, lambda m, d: None):
            mujoco.mj_step(other.model, other.data)
        assert seen and set(seen) == {id(other.data)}
    finally:
        mujoco.set_mjcb_control(None)
    assert mujoco.get_mjcb_control() is None


def test_two_plants_stepped_alternately_get_their_own_force():
    a, b = CartPolePlant(configuration="hanging"), CartPolePlant(configuration="hanging")
    ha = lambda m, d: d.ctrl.__setitem__(0, 1.0)  # noqa: E731
    hb = lambda m, d: d.ctrl.__setitem__(0, -2.0)  # noqa: E731
    with control_callback(a.data, ha), control_callback(b.data, hb):
        for _ in range(100):
            mujoco.mj_step(a.model, a.data)
            mujoco.mj_step(b.model, b.data)
    assert a.data.ctrl[0] == 1.0 and b.data.ctrl[0] == -2.0
    assert a.state()[3] > 0 > b.state()[3]
    # Each equals the same plant stepped alone under its own constant force, bit for bit.
    for plant, force in ((a, 1.0), (b, -2.0)):
        alone = CartPolePlant(configuration="hanging")
        alone.data.ctrl[0] = force
        for _ in range(100):
            mujoco.mj_step(alone.model, alone.data)
        assert np.array_equal(alone.state(), plant.state())
    assert mujoco.get_mjcb_control() is None


def test_control_period_must_be_a_multiple_of_the_timestep():
    assert ticks_per_step(0.002, 0.001) == 2
    with pytest.raises(ValueError, match="not an integer multiple of the timestep"):
        ticks_per_step(0.0015, 0.001)
    with pytest.raises(ValueError, match="not an integer multiple"):
        simulate(CartPolePlant(), lqr_for("upright"), reference=Step(0.1), duration=0.1, control_period=0.0025)


def test_slower_control_period_holds_the_force():
    plant = CartPolePlant(configuration="hanging")
    controller = Counting(lqr_for("hanging"))
    run = simulate(plant, controller, reference=Step(0.3), duration=1.0, control_period=0.005)
    assert controller.calls == 200 and len(run) == 200 and run.status == "completed"


class NaNForce(ControllerBase):
    name = "nan_force"

    def __call__(self, t, state, reference):
        return math.nan if t >= 0.5 else 0.0


def test_nan_force_is_an_error_not_zero_force():
    run = simulate(CartPolePlant(configuration="hanging"), NaNForce(), reference=Step(0.0), duration=1.0)
    assert run.status == "error"
    assert "non-finite force nan" in run.reason
    assert run.end_time == pytest.approx(0.5, abs=1e-12)
    assert len(run) == 501 and np.all(run.force_commanded[:500] == 0.0)
    assert math.isnan(run.force_commanded[-1])
    with pytest.raises(RuntimeError, match="run error at t = 0.500 s"):
        run.raise_for_status()


def test_nan_state_is_diverged():
    plant = CartPolePlant(configuration="hanging")

    class Poison(ControllerBase):
        name = "poison"

        def __call__(self, t, state, reference):
            if t >= 0.3:
                plant.data.qvel[1] = math.nan  # fault injection into the physics
            return 0.0

    run = simulate(plant, Poison(), reference=Step(0.0), duration=1.0)
    assert run.status == "diverged" and "non-finite state" in run.reason
    assert run.end_time == pytest.approx(0.301, abs=1e-12)
    assert len(run) == 302 and np.all(np.isfinite(run.state[:-1]))


def test_pushed_over_pendulum_falls_with_time_and_samples():
    push = Impulse(magnitude=300.0, start=0.2, duration=0.05)
    run = simulate(CartPolePlant(), lqr_for("upright"), reference=Step(0.0), duration=3.0,
                   disturbance=push, angle_limit=0.5)
    assert run.status == "fell" and "pendulum angle" in run.reason
    assert 0.2 < run.end_time < 1.0
    k = len(run) - 1
    assert abs(run.state[k, 0]) > 0.5 and np.all(np.abs(run.state[:k, 0]) <= 0.5)
    assert run.time[k] == pytest.approx(run.end_time, abs=1e-12)


def test_cart_past_the_track_end_falls():
    run = simulate(CartPolePlant(configuration="hanging"), lqr_for("hanging"), reference=Step(0.0),
                   duration=5.0, disturbance=StepDisturbance(magnitude=30.0, start=0.0), track_limit=0.5)
    assert run.status == "fell" and "track limit" in run.reason


def test_raising_controller_is_error_with_the_exception_kept():
    class Raising(ControllerBase):
        name = "raising"

        def __call__(self, t, state, reference):
            if t >= 0.25:
                raise ZeroDivisionError("gain schedule broke")
            return 0.0

    run = simulate(CartPolePlant(), Raising(), reference=Step(0.0), duration=1.0)
    assert run.status == "error" and "ZeroDivisionError: gain schedule broke" in run.reason
    assert isinstance(run.error, ZeroDivisionError)
    assert run.end_time == pytest.approx(0.25, abs=1e-12) and len(run) == 251
    with pytest.raises(RuntimeError) as info:
        run.raise_for_status()
    assert isinstance(info.value.__cause__, ZeroDivisionError)


def test_autoreset_is_disabled():
    plant = CartPolePlant()
    assert plant.model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)


SUBPROCESS = """
import numpy as np, sys
sys.path.insert(0, {tests!r})
from test_sim import lqr_for
from ipmj.plant.mjcf import CartPolePlant
from ipmj.loop.simulation import simulate
from ipmj.problem.tasks import Step
from ipmj.plant.disturbances import InputNoise
run = simulate(CartPolePlant(), lqr_for("upright"), reference=Step(0.3), duration=1.0,
               disturbance=InputNoise(std=0.5, hold=0.01), seed=42)
sys.stdout.write(run.state.tobytes().hex())
"""


def test_same_seed_is_bit_identical_also_in_a_subprocess():
    noise = InputNoise(std=0.5, hold=0.01)
    runs = [simulate(CartPolePlant(), lqr_for("upright"), reference=Step(0.3), duration=1.0,
                     disturbance=noise, seed=s) for s in (42, 42, 7)]
    assert runs[0].equals(runs[1])
    assert not np.array_equal(runs[0].disturbance, runs[2].disturbance)
    import pathlib
    code = SUBPROCESS.format(tests=str(pathlib.Path(__file__).parent))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert bytes.fromhex(out) == runs[0].state.tobytes()


def test_in_place_condition_equals_recompiled_model_run():
    params = TABLE_I.scaled(l=1.05, M=1.15)
    edited = CartPolePlant()
    edited.set_params(params)
    fresh = CartPolePlant(params)
    a = simulate(edited, lqr_for("upright"), reference=Step(0.3), duration=3.0)
    b = simulate(fresh, lqr_for("upright"), reference=Step(0.3), duration=3.0)
    assert a.status == b.status == "completed"
    assert np.max(np.abs(a.state - b.state)) <= 1e-12
    assert np.max(np.abs(a.force_applied - b.force_applied)) <= 1e-12


@pytest.mark.parametrize("configuration", ["upright", "hanging"])
def test_mujoco_and_analytic_plants_agree(configuration):
    controller = lqr_for(configuration)
    mj = simulate(CartPolePlant(configuration=configuration), controller, reference=Step(0.3), duration=10.0)
    an = simulate_analytic(TABLE_I, controller, configuration=configuration, reference=Step(0.3), duration=10.0)
    assert mj.status == an.status == "completed"
    assert np.max(np.abs(mj.state - an.state)) < 1e-6
    assert np.max(np.abs(mj.final_state - an.final_state)) < 1e-6
    assert abs(mj.state[-1, 2] - 0.3) < 1e-3  # and both reach the reference


def test_bad_run_arguments():
    with pytest.raises(ValueError, match="duration must be positive and finite, got -1"):
        simulate(CartPolePlant(), lqr_for("upright"), reference=Step(0.3), duration=-1)
    with pytest.raises(TypeError, match="Controller protocol"):
        simulate(CartPolePlant(), object(), reference=Step(0.3), duration=1)
    with pytest.raises(ValueError, match="noise std must be >= 0"):
        InputNoise(std=-1.0, hold=0.01)
