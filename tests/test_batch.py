"""Runs stepped together in one model (``ipmj.loop.simulation.simulate_batch``, ``ipmj.loop.native.batch``)
are the runs ``simulate`` gives one at a time, bit for bit: every array, status, reason,
end time, final state and metadata, whatever the batch holds."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from ipmj.loop.native.batch import BatchPlant, batch_plant
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import CartPolePlant
from ipmj.problem.tasks import Step
from ipmj.runs.scenario import Scenario, run_scenario, run_scenarios, scenario_run
from ipmj.loop.simulation import RunSpec, simulate, simulate_batch


def assert_same_run(a, b) -> None:
    for field in dataclasses.fields(a):
        if field.name == "error":
            continue
        x, y = getattr(a, field.name), getattr(b, field.name)
        if isinstance(x, np.ndarray):
            assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), field.name
        elif x is None or y is None:
            assert x is y, field.name
        else:
            assert x == y, field.name


def assert_batch_equals_single(scenarios, gains=None) -> list:
    single = [run_scenario(s, gains=None if gains is None else gains[i]) for i, s in enumerate(scenarios)]
    batched = run_scenarios(scenarios, gains=gains)
    assert len(batched) == len(single)
    for a, b in zip(single, batched):
        assert_same_run(a, b)
    return batched


def test_a_mixed_batch_equals_its_runs_one_at_a_time():
    # Every family, the paper's conditions (the mass variations edit each copy's model), noise
    # seeds, a force limit, plant damping, sensors, and the paper's upright PID, which falls:
    # one batch per configuration.
    scenarios = [
        Scenario(controller="lqr", task="balance", condition="nominal", configuration="upright", duration=3.0),
        Scenario(controller="hybrid", task="balance", condition="disturbance", configuration="upright", seed=4,
                 duration=3.0, force_limit=20.0),
        Scenario(controller="pid", task="balance", condition="mass_length_variation", configuration="upright",
                 duration=3.0, pivot_damping=0.01),
        Scenario(controller="pid", task="balance", condition="nominal", configuration="upright", gains="paper",
                 duration=3.0),
        Scenario(controller="mrac", task="position", condition="mass_variation", configuration="hanging",
                 gains="paper", duration=3.0, cart_damping=0.5),
        Scenario(controller="fuzzy", task="velocity", condition="disturbance", configuration="hanging", seed=2,
                 gains="paper", duration=3.0, sensor_noise=(1e-3, 1e-2, 1e-3, 1e-2),
                 quantization=(1e-3, 0.0, 1e-4, 0.0), delay=0.002),
        Scenario(controller="hybrid", task="position", condition="nominal", configuration="hanging", duration=3.0,
                 force_limit=5.0),
        Scenario(controller="lqr", task="velocity", condition="disturbance", configuration="upright", seed=9,
                 duration=3.0),
    ]
    runs = assert_batch_equals_single(scenarios)
    statuses = [r.status for r in runs]
    assert "fell" in statuses and statuses.count("completed") >= 6  # both kinds of run were in a batch


def test_runs_of_different_lengths_and_dry_friction_batch_apart_and_still_match():
    # Different horizons make different batches; dry friction adds constraint rows that the
    # solver treats jointly, so those runs are checked too.
    scenarios = [Scenario(controller="lqr", task="balance", condition=c, configuration="upright", duration=d,
                          cart_coulomb=f)
                 for c, d, f in (("nominal", 2.0, 0.0), ("disturbance", 2.0, 0.3), ("nominal", 1.5, 0.0),
                                 ("mass_length_variation", 1.5, 0.3), ("disturbance", 2.0, 0.0))]
    assert_batch_equals_single(scenarios)


def test_a_batch_in_which_mujoco_warned_runs_again_one_run_at_a_time():
    # An LQR of enormous positive feedback and no force limit blows up (MuJoCo's warnings
    # belong to the whole mjData): the batch is rerun alone, and every run is simulate's.
    base = Scenario(controller="lqr", task="balance", condition="disturbance", configuration="upright",
                    duration=2.0, gains="design", force_limit=math.inf)
    spec = scenario_run(base)
    specs = [spec, dataclasses.replace(spec, controller=_exploding(spec.controller)),
             dataclasses.replace(spec, seed=3)]
    single = []
    for s in specs:
        plant = CartPolePlant(s.params, configuration="upright")
        single.append(simulate(plant, s.controller, reference=s.reference, duration=s.duration,
                               disturbance=s.disturbance, seed=s.seed, angle_limit=s.angle_limit,
                               track_limit=s.track_limit, metadata=s.metadata))
    assert single[1].status in ("fell", "diverged") and single[1].metadata["mujoco_warnings"]
    batched = simulate_batch(specs, configuration="upright")
    assert batch_plant(3, "upright").warning_counts()  # the batch itself warned
    for a, b in zip(single, batched):
        assert_same_run(a, b)


def _exploding(controller):
    from ipmj.controllers.lqr import LQRController

    k = np.asarray(controller.K, dtype=float) * -1e9  # positive feedback, enormous: the state overflows
    return LQRController(k)


def test_the_tuners_batched_costs_equal_its_costs_one_run_at_a_time():
    from ipmj.tuning import cost as tc
    from ipmj.tuning.problems import problem

    runs = tc.tuning_runs("hybrid", "hanging", "position", horizon=1.0)
    prob = problem("hybrid", "hanging", "position", horizon=1.0)
    rng = np.random.default_rng(5)
    points = [prob.initial()] + [np.clip(prob.initial() + rng.standard_normal(prob.dimension), 0, 10) for _ in range(2)]
    items = [(s, prob.gains(u)) for u in points for s, _ in runs]
    assert tc.evaluate_batch(items) == tc.evaluate_singly(items)


def test_split_cuts_a_generation_into_even_consecutive_batches():
    from ipmj.tuning.driver import BATCH_RUNS, BATCHES_PER_WORKER, split

    items = list(range(61))
    for workers in (1, 2, 3):
        batches = split(items, workers)
        assert [x for b in batches for x in b] == items
        assert len(batches) == (1 if workers == 1 else BATCHES_PER_WORKER * workers)
        assert max(map(len, batches)) - min(map(len, batches)) <= 1
    assert max(map(len, split(list(range(3 * BATCH_RUNS + 1)), 1))) <= BATCH_RUNS
    assert split([], 2) == [] and split([7], 4) == [[7]]


def test_a_batch_plant_refuses_what_its_copies_cannot_share():
    with pytest.raises(ValueError, match="copies must be a positive integer"):
        BatchPlant(0)
    plant = BatchPlant(2, configuration="hanging")
    assert plant.model.nv == 4 and plant.model.nu == 2 and plant.timestep == 0.001
    with pytest.raises(ValueError, match="one entry per copy"):
        plant.set_params([TABLE_I])
    with pytest.raises(ValueError, match="share gravity"):
        plant.set_params([TABLE_I, TABLE_I.replace(g=9.81)])
    with pytest.raises(ValueError, match="4 finite numbers"):
        plant.reset([None, np.array([0.1, np.nan, 0.0, 0.0])])
    with pytest.raises(ValueError, match="one entry per copy"):
        plant.reset([None])
    plant.set_params([TABLE_I, TABLE_I.replace(M=2.0, l=0.5)])
    plant.reset([None, np.array([0.1, 0.0, 0.2, 0.0])])
    # (the angle goes through the hanging offset, pi, and back: one rounding)
    assert np.allclose(plant.state(1), [0.1, 0.0, 0.2, 0.0], rtol=0, atol=1e-15)
    assert np.allclose(plant.state(0), np.zeros(4), rtol=0, atol=1e-15)
    # Copy 1's edit is the single plant's edit: the same mass matrix block.
    single = CartPolePlant(TABLE_I.replace(M=2.0, l=0.5), configuration="hanging")
    single.set_state(np.array([0.1, 0.0, 0.2, 0.0]))
    full = np.zeros((4, 4))
    mujoco.mj_fullM(plant.model, plant.data, full)
    one = np.zeros((2, 2))
    mujoco.mj_fullM(single.model, single.data, one)
    assert np.array_equal(full[2:, 2:], one) and not full[:2, 2:].any()


def test_simulate_batch_takes_only_run_specs():
    with pytest.raises(TypeError, match="RunSpec"):
        simulate_batch([{"controller": None}], configuration="upright")
    with pytest.raises(ValueError, match="configuration"):
        simulate_batch([], configuration="sideways")
    assert simulate_batch([], configuration="upright") == []
    assert isinstance(RunSpec(params=TABLE_I, controller=None, reference=Step(0.0), duration=1.0), RunSpec)
    assert math.isinf(RunSpec(params=TABLE_I, controller=None, reference=Step(0.0), duration=1.0).force_limit)


def test_a_batch_runs_through_the_dispatcher_beside_another_plants_callback():
    # With another plant's handler installed, the batch's compiled callback is called through
    # ipmj.loop.callbacks' Python dispatcher (its _handler) instead of as MuJoCo's native pointer:
    # the same runs, and the other plant's handler never sees the batch's data.
    from ipmj.loop.callbacks import control_callback

    scenarios = [Scenario(controller=c, task="balance", condition="disturbance", configuration="upright", seed=k,
                          duration=1.0) for c, k in (("lqr", 1), ("hybrid", 2), ("pid", 3))]
    alone = [run_scenario(s) for s in scenarios]
    other = CartPolePlant(configuration="upright")
    seen = []
    with control_callback(other.data, lambda m, d: seen.append(d is other.data)):
        batched = run_scenarios(scenarios)
    for a, b in zip(alone, batched):
        assert_same_run(a, b)
    assert seen == []  # nothing stepped the other plant


def test_runs_from_their_own_initial_states_match_in_a_batch():
    base = scenario_run(Scenario(controller="lqr", task="balance", condition="nominal", configuration="upright",
                                 duration=1.0, gains="design"))
    specs = [dataclasses.replace(base, initial_state=np.array(x)) for x in
             ([0.05, 0.0, 0.0, 0.0], [-0.1, 0.2, 0.1, 0.0], [0.0, 0.0, -0.2, 0.3])]
    for s, b in zip(specs, simulate_batch(specs, configuration="upright")):
        a = simulate(CartPolePlant(s.params, configuration="upright"), s.controller, reference=s.reference,
                     duration=s.duration, seed=s.seed, initial_state=s.initial_state, angle_limit=s.angle_limit,
                     track_limit=s.track_limit, metadata=s.metadata)
        assert_same_run(a, b)


def test_run_scenarios_raises_or_returns_what_a_scenario_cannot_run(monkeypatch):
    import ipmj.gains.sets

    monkeypatch.setattr(ipmj.gains.sets, "tuned_gain_sets", lambda: {})  # no tuned gains: the second cannot be built
    good = Scenario(controller="lqr", task="balance", configuration="upright", gains="design", duration=0.5)
    bad = Scenario(controller="pid", task="balance", configuration="upright", duration=0.5)
    with pytest.raises(ValueError, match="no tuned gains"):
        run_scenarios([good, bad])
    run, exc = run_scenarios([good, bad], return_exceptions=True)
    assert isinstance(exc, ValueError) and "no tuned gains" in str(exc)
    assert_same_run(run_scenario(good), run)
    with pytest.raises(ValueError, match="params must have one entry per scenario"):
        run_scenarios([good], params=[None, None])
