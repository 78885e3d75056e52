"""The native engine (issue 10): compiled laws in MuJoCo's native callback equal the Python engine.

Every comparison here is bit for bit (``np.array_equal``, NaN where NaN), which is stronger
than the 1e-12 relative the issue asks: the compiled laws repeat the Python classes'
arithmetic operation for operation (ipmj/loop/native/laws.py, fuzzy.py).
"""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
import warnings

import mujoco
import numpy as np
import pytest

from ipmj.problem.conditions import CONDITIONS
from ipmj.gains.build import build_controller
from ipmj.gains.sets import FAMILIES
from ipmj.controllers.lqr import LQRController
from ipmj.controllers.mrac import AdaptivePID
from ipmj.controllers.pid import PID, LoopSum
from ipmj.plant.disturbances import Impulse, InputNoise, StepDisturbance
from ipmj.plant.mjcf import CartPolePlant
from ipmj.problem.tasks import TASKS, Step
from ipmj.loop.record import Run
from ipmj.gains.sets import resolve_gains
from ipmj.paper.readings import DEFAULT_READING, READINGS, reading
from ipmj.runs.scenario import Scenario, run_scenario
from ipmj.loop.simulation import PythonEngineFallback, control_callback, simulate

CONFIGURATIONS = ("upright", "hanging")
GAINS = ("paper", "tuned")
DURATION = 1.0  # s: long enough for the paper's upright gain sets to fall (a status test)


def assert_same_run(a: Run, b: Run) -> None:
    """Every array bit for bit, status, reason, end time, names, metadata and model."""
    for f in Run.ARRAY_FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), f
    assert (a.status, a.reason, a.end_time) == (b.status, b.reason, b.end_time)
    assert a.internal_names == b.internal_names
    assert a.metadata == b.metadata
    assert a.model_xml_source == b.model_xml_source  # the parameters the MJCF is built from


def both(scenario: Scenario) -> tuple[Run, Run]:
    return run_scenario(scenario, engine="python"), run_scenario(scenario, engine="native")


# --- equality over the whole grid -------------------------------------------------------------


@pytest.mark.parametrize("family", FAMILIES)
def test_engines_equal_for_every_task_configuration_condition_and_gain_set(family):
    statuses = set()
    for task, conf, cond, gains in itertools.product(TASKS, CONFIGURATIONS, CONDITIONS, GAINS):
        for seed in ((1, 2) if cond == "disturbance" else (0,)):
            s = Scenario(controller=family, task=task, condition=cond, configuration=conf, gains=gains, seed=seed,
                         duration=DURATION)
            py, nat = both(s)
            assert_same_run(py, nat)
            statuses.add(py.status)
            if cond == "disturbance":
                assert np.any(nat.disturbance != 0.0)
    # The paper's upright gains fall within the second: statuses, reasons and times compared too.
    assert {"completed", "fell"} <= statuses


@pytest.mark.parametrize("name", [n for n in READINGS if n != DEFAULT_READING])
def test_engines_equal_under_every_reading_of_the_paper(name):
    # Every family, task, configuration and condition the reading applies to (paper gains).
    r = reading(name)
    count = 0
    for family, task, conf, cond in itertools.product(r.families, r.tasks, CONFIGURATIONS, CONDITIONS):
        for seed in ((1,) if cond == "disturbance" else (0,)):
            s = Scenario(controller=family, task=task, condition=cond, configuration=conf, gains="paper", seed=seed,
                         duration=DURATION, reading=name)
            py, nat = both(s)
            assert_same_run(py, nat)
            assert nat.metadata["scenario"]["reading"] == name
            count += 1
    assert count == len(r.families) * len(r.tasks) * len(CONFIGURATIONS) * len(CONDITIONS)


def test_a_fallen_paper_run_has_its_reason_and_time():
    py, nat = both(Scenario(controller="hybrid", task="balance", configuration="upright", gains="paper",
                            duration=2.0))
    assert nat.status == "fell" and "pendulum angle" in nat.reason and 0.1 < nat.end_time < 2.0
    assert nat.time[-1] == nat.end_time and np.isnan(nat.force_commanded[-1])
    assert np.all(np.isnan(nat.internals[-1])) and np.all(np.isfinite(nat.internals[:-1]))
    assert_same_run(py, nat)


def test_every_family_runs_natively_and_other_controllers_do_not():
    from ipmj.loop.native.lower import supports

    for family in FAMILIES:
        for task, conf in itertools.product(TASKS, CONFIGURATIONS):
            s = Scenario(controller=family, task=task, configuration=conf, gains="tuned")
            assert supports(build_controller(family, resolve_gains(s), task_name=task, configuration=conf))

    class MyPID(PID):  # a subclass may change the law: it is not lowered
        pass

    assert not supports(MyPID(kp=1, ki=0, kd=0, output_index=2))
    assert not supports(LoopSum([(MyPID(kp=1, ki=0, kd=0, output_index=2), 1.0, True)], name="mine"))
    assert not supports(object())


# --- single loops as whole controllers, saturation, a slower control period ------------------


def _loops(period=0.001):
    """The loops, built for ``period`` s (a run refuses a controller built for another)."""
    return {
        "pid_limited": PID(kp=40.0, ki=5.0, kd=2.0, output_index=2, output_limit=3.0, sample_time=period),
        "adaptive": AdaptivePID(kp=5.0, ki=1.0, kd=2.0, output_index=2, gamma_p=0.5, gamma_i=0.5, gamma_d=0.5,
                                gamma_feedback=0.5, feedback_sensitivity="output", normalised=False,
                                sample_time=period),
        # Distinct adaptation gains, so that no two of theta_1..3 move alike (the gain sets give
        # them equal gammas, which would hide a law that mixes up lambda_2 and lambda_3).
        "adaptive_distinct": AdaptivePID(kp=5.0, ki=1.0, kd=2.0, output_index=2, gamma_p=0.3, gamma_i=0.9,
                                         gamma_d=2.0, gamma_feedback=0.5, sample_time=period),
        "lqr_velocity": build_controller("lqr", {"family": "lqr", "K": [-40.0, -8.0, -3.0, -6.0]},
                                         task_name="velocity", configuration="hanging", sample_time=period),
    }


@pytest.mark.parametrize("name", ["pid_limited", "adaptive", "adaptive_distinct", "lqr_velocity", "fuzzy", "hybrid"])
def test_a_loop_alone_and_a_force_limit_and_a_slower_period(name):
    plant = CartPolePlant(configuration="hanging")
    for period in (0.001, 0.003):
        if name in ("fuzzy", "hybrid"):
            s = Scenario(controller=name, task="position", configuration="hanging", gains="tuned")
            controller = build_controller(name, resolve_gains(s), task_name="position", configuration="hanging",
                                          sample_time=period)
            controller = controller.loops[0][0]  # the loop itself as the controller (its __call__)
        else:
            controller = _loops(period)[name]
        kw = dict(reference=Step(0.3, start=0.1), duration=1.5, disturbance=InputNoise(std=2.0, hold=0.01), seed=4,
                  force_limit=8.0, control_period=period, initial_state=np.array([0.2, -0.5, 0.1, 0.05]))
        py = simulate(plant, controller, engine="python", **kw)
        nat = simulate(plant, controller, engine="native", **kw)
        assert_same_run(py, nat)
        assert np.max(np.abs(nat.force_applied)) <= 8.0
        assert len(nat) == round(1.5 / period)


# --- the tick rules, driven by hand -----------------------------------------------------------


def _native_loop(plant, controller, ticks, steps_per_tick=1):
    from ipmj.loop.native.engine import NativeLoop
    from ipmj.loop.native.lower import lower

    plant.reset()
    ref = np.full(ticks, 0.3)
    dist = InputNoise(std=0.5, hold=0.01).sample(np.arange(ticks) * 0.001 * steps_per_tick, np.random.default_rng(2))
    return NativeLoop(plant, lower(controller), ref, dist, steps_per_tick=steps_per_tick, angle_limit=math.pi / 2,
                      track_limit=math.inf, force_limit=math.inf)


@pytest.mark.parametrize("steps_per_tick", [1, 2])
def test_controller_advances_once_per_tick_under_rk4_with_extra_mj_forward_calls(steps_per_tick):
    ticks = 300
    controller = build_controller("hybrid", resolve_gains(Scenario("hybrid", "balance")), task_name="balance",
                                  configuration="upright")
    plant = CartPolePlant()
    assert plant.integrator == "RK4"
    with _native_loop(plant, controller, ticks, steps_per_tick) as loop:
        reference = loop.run()
    assert reference.evaluations == reference.count == ticks
    calls = []
    with _native_loop(plant, controller, ticks, steps_per_tick) as loop:
        for _ in range(ticks * steps_per_tick):
            mujoco.mj_forward(plant.model, plant.data)  # MuJoCo calls back: no tick evaluated twice
            calls.append(loop.evaluations)
            loop.step(1)
            mujoco.mj_forward(plant.model, plant.data)
        interrupted = loop.result()
    assert interrupted.evaluations == ticks
    # Each tick is evaluated at its first callback: that of the extra mj_forward just before
    # the tick's first step (the same state as the step's own first callback: the same force).
    assert calls == [k // steps_per_tick + 1 for k in range(ticks * steps_per_tick)]
    for f in ("state", "commanded", "applied", "internals"):
        assert np.array_equal(getattr(interrupted, f), getattr(reference, f)), f


def test_batches_of_any_size_give_the_same_run_and_leave_the_plant_as_the_python_engine_does():
    # A run that falls mid-batch: the batch is rewound and stepped to the end of the stop tick.
    s = Scenario(controller="pid", task="balance", configuration="upright", gains="paper", duration=2.0)
    controller = build_controller("pid", resolve_gains(s), task_name="balance", configuration="upright")
    results = []
    for batch in (1, 7, 1000, 5000):
        plant = CartPolePlant()
        with _native_loop(plant, controller, 2000) as loop:
            res = loop.run(batch_ticks=batch)
        results.append((res, plant.data.qpos.copy(), plant.data.qvel.copy(), plant.data.time))
    first = results[0]
    assert first[0].stop != 0 and first[0].count < 2000
    for res, qpos, qvel, t in results[1:]:
        assert np.array_equal(res.state, first[0].state) and res.count == first[0].count
        assert np.array_equal(qpos, first[1]) and np.array_equal(qvel, first[2]) and t == first[3]
    py_plant, nat_plant = CartPolePlant(), CartPolePlant()
    py = run_scenario(s, plant=py_plant, engine="python")
    nat = run_scenario(s, plant=nat_plant, engine="native")
    assert_same_run(py, nat)
    assert py.status == "fell"
    assert np.array_equal(py_plant.data.qpos, nat_plant.data.qpos) and py_plant.data.time == nat_plant.data.time


# --- the process-wide callback ----------------------------------------------------------------


def _lqr():
    return build_controller("lqr", resolve_gains(Scenario("lqr", "balance")), task_name="balance",
                            configuration="upright")


def test_native_callback_goes_in_directly_alone_and_is_removed_after():
    plant = CartPolePlant()
    assert mujoco.get_mjcb_control() is None
    with _native_loop(plant, _lqr(), 50) as loop:
        installed = mujoco.get_mjcb_control()
        assert installed is loop._trampoline.pointer  # MuJoCo calls the compiled code directly
        other = CartPolePlant()
        mujoco.mj_step(other.model, other.data, nstep=20)  # another plant is never steered
        assert other.data.ctrl[0] == 0.0 and loop.evaluations == 0
        loop.run()
    assert mujoco.get_mjcb_control() is None
    with pytest.raises(RuntimeError, match="boom"):
        with _native_loop(plant, _lqr(), 50):
            raise RuntimeError("boom")
    assert mujoco.get_mjcb_control() is None


def test_previous_callback_restored_and_still_served_beside_a_native_run():
    seen = []

    def previous(m, d):
        seen.append(id(d))

    plant, other = CartPolePlant(), CartPolePlant()
    alone = simulate(plant, _lqr(), reference=Step(0.3), duration=0.5, disturbance=InputNoise(0.5, 0.01), seed=3)
    mujoco.set_mjcb_control(previous)
    try:
        with _native_loop(plant, _lqr(), 100) as loop:
            assert mujoco.get_mjcb_control() is not loop._trampoline.pointer  # through the dispatcher
            seen.clear()  # (the plant's reset, before, went to the previous callback too)
            mujoco.mj_step(other.model, other.data)  # reaches the previous callback, not ours
            assert seen and set(seen) == {id(other.data)} and loop.evaluations == 0
            loop.run()
            assert loop.evaluations == 100
        assert mujoco.get_mjcb_control() is previous
        beside = simulate(plant, _lqr(), reference=Step(0.3), duration=0.5, disturbance=InputNoise(0.5, 0.01), seed=3)
        assert mujoco.get_mjcb_control() is previous
    finally:
        mujoco.set_mjcb_control(None)
    assert_same_run(alone, beside)  # the compiled code through a Python handler: the same run


def test_two_native_runs_stepped_alternately_steer_only_their_own_plant():
    a, b = CartPolePlant(), CartPolePlant()
    ca = _lqr()
    cb = build_controller("hybrid", resolve_gains(Scenario("hybrid", "balance")), task_name="balance",
                          configuration="upright")
    with _native_loop(a, ca, 200) as la, _native_loop(b, cb, 200) as lb:
        for _ in range(200):
            la.step(1)
            lb.step(1)
        ra, rb = la.result(), lb.result()
    assert mujoco.get_mjcb_control() is None
    for plant, controller, together in ((a, ca, ra), (b, cb, rb)):
        with _native_loop(plant, controller, 200) as loop:
            single = loop.run()
        assert np.array_equal(together.state, single.state) and np.array_equal(together.applied, single.applied)
    assert not np.array_equal(ra.applied, rb.applied)
    # And beside a Python handler of another plant.
    c = CartPolePlant()
    with control_callback(c.data, lambda m, d: d.ctrl.__setitem__(0, 1.0)), _native_loop(a, ca, 200) as la:
        for _ in range(200):
            la.step(1)
            mujoco.mj_step(c.model, c.data)
        assert np.array_equal(la.result().state, ra.state) and c.data.ctrl[0] == 1.0


# --- faults ---------------------------------------------------------------------------------


class _NaNAfter:
    """A disturbance that is NaN from ``start`` on (a broken sensor of the force)."""

    def __init__(self, start):
        self.start = start

    def sample(self, times, rng):
        return np.where(times >= self.start, np.nan, 0.0)

    def describe(self):
        return {"kind": "nan", "start": self.start}


FAULTS = {
    # PID with a gain that overflows: +inf at the step, then inf - inf = NaN.
    "inf_force": (PID(kp=1e308, ki=0.0, kd=0.0, output_index=2), dict(reference=Step(10.0, start=0.5))),
    "nan_force": (PID(kp=1e308, ki=0.0, kd=-1e308, output_index=2), dict(reference=Step(10.0, start=0.25))),
    # NaN injected into the physics at 0.3 s (a passive force, below).
    "nan_state": (PID(kp=1.0, ki=0.0, kd=0.0, output_index=2), dict(reference=Step(0.0))),
    # A NaN force reaches MuJoCo, which zeroes it and warns: diverged at the end.
    "nan_ctrl": (PID(kp=1.0, ki=0.0, kd=0.0, output_index=2), dict(reference=Step(0.0), disturbance=_NaNAfter(0.4))),
    "push": (None, dict(reference=Step(0.0), disturbance=Impulse(magnitude=300.0, start=0.2, duration=0.05),
                        angle_limit=0.5, configuration="upright")),
    "track": (None, dict(reference=Step(0.0), disturbance=StepDisturbance(magnitude=30.0, start=0.0),
                         track_limit=0.5, configuration="hanging")),
}
EXPECTED = {
    "inf_force": ("error", "controller returned a non-finite force inf", 0.5),
    "nan_force": ("error", "controller returned a non-finite force nan", 0.25),
    "nan_state": ("diverged", "non-finite state", None),
    "nan_ctrl": ("diverged", "MuJoCo warnings", 1.0),
    "push": ("fell", "pendulum angle", None),
    "track": ("fell", "track limit", None),
}


@pytest.mark.parametrize("fault", list(FAULTS))
def test_faults_end_native_runs_with_the_python_engines_status_reason_and_time(fault):
    controller, kw = FAULTS[fault]
    kw = dict(kw)
    configuration = kw.pop("configuration", "hanging")
    if controller is None:
        # The design LQR (the paper's procedure: fixed, whatever a re-tuning ships).
        s = Scenario("lqr", "balance", configuration=configuration, gains="design")
        controller = build_controller("lqr", resolve_gains(s), task_name="balance", configuration=configuration)
    plants = [CartPolePlant(configuration=configuration) for _ in range(2)]
    if fault == "nan_state":
        def poison(m, d):  # fault injection into the physics, at every RK4 stage from 0.3 s on
            if d.time >= 0.3 - 1e-9:
                d.qfrc_passive[1] = np.nan

        mujoco.set_mjcb_passive(poison)
    try:
        py, nat = (simulate(p, controller, duration=1.0, engine=e, **kw) for p, e in zip(plants, ("python", "native")))
    finally:
        mujoco.set_mjcb_passive(None)
    assert_same_run(py, nat)
    status, words, end = EXPECTED[fault]
    assert nat.status == status and words in nat.reason
    if end is not None:
        assert nat.end_time == pytest.approx(end, abs=1e-12)
    if status == "error":
        assert len(nat) == round(end / 0.001) + 1 and math.isnan(nat.force_commanded[-1])
    if fault == "nan_state":
        # (RK4's last stage of the step from 0.299 s is at 0.3 s: the state at the 0.3 s tick is NaN)
        assert nat.end_time == pytest.approx(0.3, abs=1e-12) and not np.all(np.isfinite(nat.state[-1]))
        assert len(nat) == 301 and np.all(np.isfinite(nat.state[:-1]))
        assert nat.metadata["mujoco_warnings"]  # the same warning counts: the batch was rewound
    if fault == "push":
        assert 0.2 < nat.end_time < 1.0 and abs(nat.state[-1, 0]) > 0.5


def test_a_non_finite_reference_falls_back_to_the_python_engine():
    class NaNStep(Step):
        def sample(self, times):
            return np.where(np.asarray(times) >= 0.2, np.nan, 0.0)

    controller = AdaptivePID(kp=1.0, ki=0.0, kd=0.0, output_index=2, gamma_p=0.1, gamma_i=0.0, gamma_d=0.0,
                             gamma_feedback=0.0)
    run = simulate(CartPolePlant(configuration="hanging"), controller, reference=NaNStep(0.0), duration=0.5)
    assert run.status == "error" and "ValueError: reference and measured must be finite" in run.reason
    assert run.end_time == pytest.approx(0.2, abs=1e-12)


def test_own_controllers_fall_back_once_per_class_with_a_warning():
    class Mine:
        name = "mine"
        signal_names = ()

        def reset(self):
            pass

        def __call__(self, t, state, reference):
            return -10.0 * state[2]

        def signals(self):
            return ()

    plant = CartPolePlant(configuration="hanging")
    with pytest.warns(PythonEngineFallback, match="Mine has no compiled twin"):
        first = simulate(plant, Mine(), reference=Step(0.1), duration=0.2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        second = simulate(plant, Mine(), reference=Step(0.1), duration=0.2)  # no second note
        forced = simulate(plant, Mine(), reference=Step(0.1), duration=0.2, engine="python")
    assert first.status == "completed" and first.equals(second) and first.equals(forced)
    with pytest.raises(ValueError, match="engine must be one of native, python; got 'c'"):
        simulate(plant, Mine(), reference=Step(0.1), duration=0.2, engine="c")


# --- determinism, the compile note ---------------------------------------------------------------

SUBPROCESS = """
import sys
from ipmj.runs.scenario import Scenario, run_scenario
run = run_scenario(Scenario("hybrid", "balance", condition="disturbance", seed=5, duration=1.0))
sys.stdout.write(run.state.tobytes().hex() + " " + run.internals.tobytes().hex())
"""


def test_native_runs_are_bit_identical_across_repeats_and_processes():
    s = Scenario("hybrid", "balance", condition="disturbance", seed=5, duration=1.0)
    a, b = run_scenario(s), run_scenario(s, plant=CartPolePlant())
    assert_same_run(a, b)
    out = subprocess.run([sys.executable, "-c", SUBPROCESS], capture_output=True, text=True, check=True).stdout
    state, internals = out.split()
    assert bytes.fromhex(state) == a.state.tobytes() and bytes.fromhex(internals) == a.internals.tobytes()


def test_compile_note_is_printed_once_by_a_process_that_compiled(monkeypatch, capsys):
    from ipmj.loop.native import engine, kernel

    monkeypatch.setattr(kernel, "COMPILED_NOW", True)
    monkeypatch.setattr(engine, "_noted", False)
    note = engine.compile_note()
    assert note.startswith("ipmj: compiled the native engine in ") and str(engine.cache_directory()) in note
    assert engine.compile_note() is None
    assert capsys.readouterr().err.count("compiled the native engine") == 1


def test_lqr_position_law_is_the_python_expression():
    from ipmj.loop.native.kernel import evaluate_arrays
    from ipmj.loop.native.lower import lower

    rng = np.random.default_rng(0)
    c = LQRController(rng.normal(size=4) * 10, N=3.7)
    p = lower(c)
    for _ in range(200):
        x = rng.normal(size=4)
        r = float(rng.normal())
        assert evaluate_arrays(p.program, p.parameters, p.memory.copy(), p.fuzzy, np.zeros(1), x, r) == float(c(0.0, x, r))


def test_one_shared_plant_per_configuration_and_thread():
    import threading

    from ipmj.plant.mjcf import shared_plant

    a, b = shared_plant("upright"), shared_plant("hanging")
    assert a is shared_plant("upright") and b is shared_plant("hanging") and a is not b
    assert (a.configuration, b.configuration) == ("upright", "hanging")
    other = []
    t = threading.Thread(target=lambda: other.append(shared_plant("upright")))
    t.start()
    t.join()
    assert other[0] is not a and other[0].configuration == "upright"
    with pytest.raises(ValueError, match="configuration must be one of"):
        shared_plant("sideways")
    # run_scenario's default plant is the shared one: a run there equals one on a fresh plant.
    s = Scenario("mrac", "position", condition="mass_variation", configuration="hanging", gains="paper", duration=0.5)
    assert_same_run(run_scenario(s), run_scenario(s, plant=CartPolePlant(configuration="hanging")))
