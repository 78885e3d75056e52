"""The per-run set-up of ``run_scenario`` (issue 21): its caches and shortcuts give what the
computations they replace give, and a changed parameter never meets a stale entry.

Each shortcut is checked against the plain computation it stands for, written out here:
``dataclasses.asdict`` for the metadata's dicts, ``copy.deepcopy`` for the gains,
``Condition.params`` for the plant's parameters, a plant without the statistics cache,
``ndarray.ctypes.data`` for addresses, the list of the rule base for the fuzzy arrays.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import mujoco
import numpy as np
import pytest

from ipmj.problem.conditions import CONDITIONS
from ipmj.plant.disturbances import PAPER_NOISE, Impulse, NoDisturbance, StepDisturbance
from ipmj.plant.parameters import TABLE_I, CartPoleParams
from ipmj.plant.parameters import LATER_FIELDS
from ipmj.plant.mjcf import CartPolePlant, warning_counts
from ipmj.problem.tasks import TASKS, Step
from ipmj.runs.scenario import SENSOR_OPTIONS, Scenario, _copy_json, run_scenario, scenario_run
from ipmj.plant.sensors import SensorModel, delay_ticks


def _stat(plant: CartPolePlant) -> tuple[float, ...]:
    s = plant.model.stat
    return (s.meansize, s.extent, s.meanmass, s.meaninertia)


def test_plant_statistics_cache_equals_recomputing_them():
    cached, plain = CartPolePlant(), CartPolePlant()
    plain._statistics = None  # set_params then computes them every time
    sequence = [TABLE_I, TABLE_I.scaled(M=1.2), TABLE_I, TABLE_I.scaled(l=1.05, M=1.15), TABLE_I.scaled(M=1.2),
                TABLE_I.replace(l=2.0), TABLE_I.replace(m=0.7), TABLE_I.replace(l=2.0), TABLE_I]
    for params in sequence:
        cached.set_params(params)
        plain.set_params(params)
        assert _stat(cached) == _stat(plain), params  # bit for bit, extent's running max included
    # A changed parameter is a new entry, never an old one.
    before = _stat(cached)
    cached.set_params(TABLE_I.replace(M=TABLE_I.M + 1e-12))
    assert _stat(cached)[2] != before[2]
    assert len(cached._statistics) == len(set(sequence)) + 1


def test_plant_statistics_cache_is_bounded():
    from ipmj.plant.mjcf import _STATISTICS_KEPT

    plant = CartPolePlant()
    for k in range(_STATISTICS_KEPT + 5):
        plant.set_params(TABLE_I.replace(M=1.0 + k / 100))
    assert len(plant._statistics) == _STATISTICS_KEPT
    plant.set_params(TABLE_I.replace(M=1.0))  # evicted long ago: computed again, and right
    plain = CartPolePlant()
    plain.set_params(TABLE_I.replace(M=1.0))
    assert _stat(plant)[::2] == _stat(plain)[::2]  # (extent is a running max of what each has seen)


def test_warning_counts_read_every_counter():
    plant = CartPolePlant()
    assert plant.warning_counts() == {}
    plant.data.warning[int(mujoco.mjtWarning.mjWARN_BADQACC)].number = 2
    plant.data.warning[0].number = 1
    expected = {mujoco.mjtWarning(i).name: int(plant.data.warning[i].number)
                for i in range(int(mujoco.mjtWarning.mjNWARNING)) if plant.data.warning[i].number}
    assert plant.warning_counts() == warning_counts(plant.data) == expected
    assert list(plant.warning_counts()) == list(expected)


def _scenarios():
    yield Scenario("hybrid", "balance", "disturbance")
    yield Scenario("lqr", "velocity", "mass_variation", "hanging", "paper", seed=4, duration=6)
    yield Scenario("pid", "position", "mass_length_variation", gains="paper", cart_damping=0.5, force_limit=20,
                   sensor_noise=0.01, quantization=(0.001, 0, 0, 0), delay=0.002, reading="table2-velocity-loop")
    yield Scenario("mrac", "balance", gains="paper", cart_coulomb=0.2, pivot_damping=1e-3, duration=1)


def _old_scenario_as_dict(s: Scenario) -> dict:
    out = dataclasses.asdict(s)
    if math.isinf(s.force_limit):
        out["force_limit"] = None
    for name, default in SENSOR_OPTIONS.items():
        if out[name] == default:
            del out[name]
        elif isinstance(default, tuple):
            out[name] = list(out[name])
    if s.reading == "as-built":
        del out["reading"]
    if s.tune == 0:
        del out["tune"]
    for name, default in LATER_FIELDS.items():  # added after records existed: only where set
        if out.get(name) == default:
            del out[name]
    if s.reference == "step":  # the reference signal, too, only where not the paper's step
        del out["reference"]
    return out


def _typed(value):
    """``value`` with the type of every number and container, to compare bit for bit."""
    if isinstance(value, dict):
        return {k: _typed(v) for k, v in value.items()}, list(value)
    if isinstance(value, (list, tuple)):
        return type(value), [_typed(v) for v in value]
    if isinstance(value, float):
        return float, value.hex()
    return type(value), value


def test_metadata_dicts_equal_dataclasses_asdict():
    for s in _scenarios():
        assert _typed(s.as_dict()) == _typed(_old_scenario_as_dict(s))
    for params in (TABLE_I, TABLE_I.replace(force_limit=20.0, cart_damping=0.1)):
        old = {k: v for k, v in dataclasses.asdict(params).items() if k not in LATER_FIELDS}
        if math.isinf(params.force_limit):
            old["force_limit"] = None
        assert _typed(params.as_dict()) == _typed(old)
    for t in TASKS.values():
        # The swing-up's fields (start, configuration, bands) at their default None are left out:
        # a task's dict, and every cache key hashed from it, is what it was before they came.
        old = {k: v for k, v in dataclasses.asdict(t).items()
               if not (k in ("start", "configuration", "bands") and v is None) and k != "band"}
        old["reference"] = {"kind": "step", **dataclasses.asdict(t.reference)}
        assert _typed(t.describe()) == _typed(old)
    assert _typed(Step(0.3, 1.5, 0.1).describe()) == _typed({"kind": "step", **dataclasses.asdict(Step(0.3, 1.5, 0.1))})
    for d, kind in ((PAPER_NOISE, "input_noise"), (Impulse(2.0, 1.0, 0.1), "impulse"), (StepDisturbance(1, 2), "step")):
        assert _typed(d.describe()) == _typed({"kind": kind, **dataclasses.asdict(d)})
    assert NoDisturbance().describe() == {"kind": "none"}
    # Fresh dicts each time: a caller may edit what it gets.
    t = TASKS["balance"]
    assert t.describe() is not t.describe() and t.describe()["reference"] is not t.describe()["reference"]


def test_params_replace_scaled_as_before():
    p = TABLE_I.replace(M=2, force_limit=None)
    assert p == CartPoleParams(M=2.0) and isinstance(p.M, float)
    assert TABLE_I.scaled(M=1.2) == CartPoleParams(M=1.2 * 1.2)
    with pytest.raises(ValueError, match="unknown parameter 'q'"):
        TABLE_I.replace(q=1.0)
    with pytest.raises(ValueError, match="unknown parameter 'q'"):
        TABLE_I.scaled(q=1.0)
    with pytest.raises(ValueError, match="M must be positive"):
        TABLE_I.replace(M=-0.0)


def test_run_params_cache_equals_condition_params():
    for name, cond in CONDITIONS.items():
        for params in (None, {"M": 1.3}, {"M": 1.3000000000000003}, {"l": 0.5, "g": 9.81}):
            for options in ({}, {"cart_damping": 0.5, "force_limit": 20.0}):
                s = Scenario("pid", "balance", name, gains="paper", **options)
                expected = cond.params(TABLE_I.replace(**(params or {}), **s.plant_options))
                for _ in range(2):  # computed, then from the cache
                    got = scenario_run(s, params=params).params
                    assert got == expected and _typed(got.as_dict()) == _typed(expected.as_dict())
    a = scenario_run(Scenario("pid", "balance", gains="paper"), params={"M": 1.3}).params
    b = scenario_run(Scenario("pid", "balance", gains="paper"), params={"M": 1.3000000000000003}).params
    assert a.M != b.M
    with pytest.raises(ValueError, match="unknown parameter 'q'"):
        scenario_run(Scenario("pid", "balance", gains="paper"), params={"q": 1.0})


def test_sensor_model_shortcut_equals_a_built_one():
    for s in _scenarios():
        built = SensorModel(s.sensor_noise, s.quantization, delay_ticks(s.delay, 0.001))
        assert s.sensor_model == built and s.sensor_model.describe() == built.describe()


def test_gains_copy_equals_deepcopy_and_shares_nothing():
    shared = [1.0, 2.0]
    data = {"family": "x", "a": {"k": 1.5, "n": None, "b": True, "i": 3}, "l": [shared, shared, (1, [2])],
            "s": shared, 7: "seven"}
    out = _copy_json(data)
    assert _typed(out) == _typed(copy.deepcopy(data))
    assert out["a"] is not data["a"] and out["l"][0] is not shared and out["l"][2][1] is not data["l"][2][1]
    assert out["l"][0] is out["l"][1] is out["s"]  # one container, one copy: as deepcopy
    # Each run's metadata holds its own gains: editing them changes no later run.
    s = Scenario("hybrid", "balance", duration=0.002)
    first = run_scenario(s)
    expected = copy.deepcopy(first.metadata["gains"])
    first.metadata["gains"]["channels"]["angle"]["fuzzy"]["kp"] = -1.0
    first.metadata["gains"]["family"] = "edited"
    again = run_scenario(s)
    assert again.metadata["gains"] == expected
    assert again.equals(run_scenario(s))


def test_runs_repeat_bit_for_bit_across_conditions():
    """Runs met again after others (every cache warm) equal the first ones, metadata included."""
    scenarios = [Scenario(f, "balance", c, gains="paper", duration=0.05) for f in ("hybrid", "lqr", "pid")
                 for c in CONDITIONS]
    first = [run_scenario(s) for s in scenarios]
    for s, run in zip(reversed(scenarios), reversed([run_scenario(s) for s in scenarios])):
        assert run.equals(first[scenarios.index(s)])
        assert _typed(run.metadata) == _typed(first[scenarios.index(s)].metadata)
    assert first[0].metadata["params"] != first[2].metadata["params"]  # nominal, mass_variation


def test_address_equals_ctypes_data():
    from ipmj.loop.native.engine import address

    read_only = np.arange(5.0)
    read_only.flags.writeable = False
    arrays = [np.empty(3), np.zeros(4, dtype=np.int64), np.empty((0, 4)), np.empty((3, 0)), np.empty(0),
              np.empty(10)[::2], np.empty((3, 4)).T, read_only, np.empty((4, 4))[1:]]
    for a in arrays:
        assert address(a) == a.ctypes.data
    plant = CartPolePlant()
    for a in (plant.data.qpos, plant.data.qvel, plant.data.ctrl, plant.data.timer.number):
        assert address(a) == a.ctypes.data


def test_lowered_fuzzy_block_equals_the_rule_base_list():
    from ipmj.loop.native.lower import fuzzy_block, lower

    for family in ("hybrid", "fuzzy"):
        s = Scenario(family, "balance", gains="paper")
        controller = scenario_run(s).controller
        loops = [loop for loop, _, _ in controller.loops] if hasattr(controller, "loops") else [controller]
        inferences = list({id(x): x for x in (getattr(loop, "fuzzy", loop).inference for loop in loops)}.values())
        expected = np.array([v for inf in inferences for v in fuzzy_block(inf)], dtype=np.float64)
        a, b = lower(controller), lower(controller)
        assert a.fuzzy.dtype == np.float64 and a.fuzzy.tobytes() == expected.tobytes()
        assert a.fuzzy.flags.writeable and not np.shares_memory(a.fuzzy, b.fuzzy)


def test_runs_that_draw_nothing_skip_the_generator_and_change_nothing():
    from ipmj.controllers.pid import PID
    from ipmj.loop.simulation import simulate

    plant = CartPolePlant(configuration="hanging")
    quiet = SensorModel(quantization=(0.001, 0.0, 0.0, 0.0), delay_ticks=2)  # active, draws nothing
    for disturbance, sensors in ((None, None), (NoDisturbance(), quiet), (PAPER_NOISE, None),
                                 (None, SensorModel(noise_std=0.01))):
        runs = [simulate(plant, PID(kp=20.0, ki=1.0, kd=5.0, output_index=2), reference=Step(0.3), duration=0.3,
                         disturbance=disturbance, sensors=sensors, **given)
                for given in ({"seed": 7}, {"rng": np.random.default_rng(7)})]
        for name in runs[0].ARRAY_FIELDS:
            assert np.array_equal(getattr(runs[0], name), getattr(runs[1], name), equal_nan=True), name
    for bad in (-1, 1.5, "x"):  # a seed numpy refuses is still refused
        with pytest.raises((ValueError, TypeError)):
            simulate(plant, PID(kp=20.0, ki=1.0, kd=5.0, output_index=2), reference=Step(0.3), duration=0.01,
                     seed=bad)
