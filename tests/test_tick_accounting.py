"""Runs account for every tick (issue 40, findings 10 and 11).

A run whose control callback was removed or replaced mid-run ends as ``error`` (it used to be
``completed`` with no tick evaluated), on both engines; the callback registry is locked; a
controller built for one sample time is refused on a run at another, in one line.
"""

from __future__ import annotations

import threading

import mujoco
import numpy as np
import pytest

from ipmj.loop import callbacks
from ipmj.gains.build import build_controller
from ipmj.controllers.base import ControllerBase
from ipmj.controllers.lqr import LQRController
from ipmj.controllers.mrac import AdaptivePID, ReferenceModel
from ipmj.controllers.pid import PID
from ipmj.plant.mjcf import CartPolePlant
from ipmj.problem.tasks import Step
from ipmj.loop.simulation import RunSpec, check_sample_times, simulate, simulate_analytic, simulate_batch

HANGING_K = np.array([0.0, 0.0, 10.0, 5.0])


class Remover(ControllerBase):
    """A PD law that removes (or replaces) MuJoCo's control callback at tick ``at``."""

    name = "remover"

    def __init__(self, at: int, replacement=None) -> None:
        self.at, self.replacement, self.n = at, replacement, 0

    def reset(self) -> None:
        self.n = 0

    def __call__(self, t, state, reference):
        self.n += 1
        if self.n == self.at + 1:
            mujoco.set_mjcb_control(self.replacement)
        return 10.0 * (reference - state[2]) - 5.0 * state[3]


@pytest.mark.parametrize("at, replacement", [(0, None), (10, None), (10, lambda m, d: None)])
def test_a_run_whose_callback_is_replaced_mid_run_is_an_error(at, replacement):
    plant = CartPolePlant(configuration="hanging")
    before = mujoco.get_mjcb_control()
    run = simulate(plant, Remover(at, replacement), reference=Step(0.1), duration=1.0, engine="python")
    assert run.status == "error"
    assert run.reason == f"the control callback ran {at + 1} of 1000 ticks (was it replaced?)"
    assert len(run) == at + 1 and run.end_time == pytest.approx((at + 1) * 1e-3)
    assert np.isfinite(run.final_state).all()
    assert mujoco.get_mjcb_control() is before  # restored all the same


def test_a_native_run_whose_callback_is_removed_is_an_error(monkeypatch):
    """The native engine counts its ticks too: removed before the first step, 0 of 1000 ran."""
    plant = CartPolePlant(configuration="hanging")
    step = mujoco.mj_step

    def removing_step(m, d, *args, **kwargs):
        mujoco.set_mjcb_control(None)
        return step(m, d, *args, **kwargs)

    monkeypatch.setattr(mujoco, "mj_step", removing_step)
    run = simulate(plant, LQRController(HANGING_K), reference=Step(0.1), duration=1.0, engine="native")
    monkeypatch.undo()
    assert run.status == "error"
    assert run.reason == "the control callback ran 0 of 1000 ticks (was it replaced?)"
    assert len(run) == 0 and run.end_time == 0.0


def test_runs_that_keep_their_callback_still_complete():
    plant = CartPolePlant(configuration="hanging")
    for engine in ("python", "native"):
        run = simulate(plant, LQRController(HANGING_K), reference=Step(0.1), duration=0.2, engine=engine)
        assert run.status == "completed" and len(run) == 200, (engine, run.reason)


def test_the_callback_registry_is_locked():
    """Threads entering and leaving control_callback at once leave no handler and restore
    the callback that was there before."""
    assert isinstance(callbacks._lock, type(threading.RLock()))
    model = CartPolePlant(configuration="hanging").model
    datas = [mujoco.MjData(model) for _ in range(8)]
    before = mujoco.get_mjcb_control()
    errors = []

    def churn(data):
        try:
            for _ in range(200):
                with callbacks.control_callback(data, lambda m, d: None):
                    pass
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=churn, args=(d,)) for d in datas]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and not callbacks._handlers and not callbacks._previous
    assert mujoco.get_mjcb_control() is before


# --- sample time against control period ------------------------------------------------------


def mrac(sample_time):
    return AdaptivePID(kp=20.0, ki=1.0, kd=5.0, output_index=2, sample_time=sample_time, gamma_p=0.1, gamma_i=0.1,
                       gamma_d=0.1, gamma_feedback=0.1,
                       reference_model=ReferenceModel(1.0, 4.0))


@pytest.mark.parametrize("make", [mrac, lambda dt: PID(kp=20.0, ki=1.0, kd=5.0, output_index=2, sample_time=dt)],
                         ids=["mrac", "pid"])
def test_a_controller_built_for_1ms_is_refused_at_2ms(make):
    plant = CartPolePlant(configuration="hanging")
    with pytest.raises(ValueError) as err:
        simulate(plant, make(0.001), reference=Step(0.1), duration=0.1, control_period=0.002)
    message = str(err.value)
    assert "\n" not in message
    assert "sample time 0.001 s" in message and "control period is 0.002 s" in message
    assert "control_period=0.002" in message
    with pytest.raises(ValueError, match="sample time 0.001 s"):
        simulate_analytic(plant.params, make(0.001), configuration="hanging", reference=Step(0.1), duration=0.1,
                          control_period=0.002)
    with pytest.raises(ValueError, match="sample time 0.001 s"):
        simulate_batch([RunSpec(plant.params, make(0.001), Step(0.1), 0.1, control_period=0.002)] * 2,
                       configuration="hanging")
    run = simulate(plant, make(0.002), reference=Step(0.1), duration=0.1, control_period=0.002)
    assert run.status == "completed" and len(run) == 50


def test_every_loop_of_a_built_controller_is_checked():
    """build_controller's sample_time reaches every loop (hybrid: fuzzy and adaptive parts)."""
    for family in ("pid", "mrac", "fuzzy", "hybrid"):
        controller = build_controller(family, _gains(family), task_name="position", configuration="upright",
                                      sample_time=0.002)
        times = controller.sample_times()
        assert times and all(t == 0.002 for t in times), family
        check_sample_times(controller, 0.002)
        with pytest.raises(ValueError, match="control_period=0.001"):
            check_sample_times(controller, 0.001)


def _gains(family):
    from ipmj.gains.sets import paper_gain_set

    return paper_gain_set(family, "position", "upright")


def test_a_plug_in_declaring_a_control_period_is_checked():
    class Plugin:
        name, signal_names, control_period = "plug", (), 0.001

    check_sample_times(Plugin(), 0.001)
    with pytest.raises(ValueError, match="'plug' has sample time 0.001 s"):
        check_sample_times(Plugin(), 0.002)
    check_sample_times(object(), 0.002)  # declares nothing: not checked
