"""One identity per scenario (issue 9, 5): ``Scenario.key``, ``key_text`` and ``stem``; the signals
each task is judged on; the ``engine`` keyword of ``run_scenario``."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math

import pytest

from ipmj.plant.parameters import ACTUATOR_LIMIT

from ipmj.problem.conditions import CONDITIONS
from ipmj.gains.sets import FAMILIES, GAIN_SETS
from ipmj.indices.evaluation import MEASURES, measures_for
from ipmj.experiments.tables import TABLES
from ipmj.problem.tasks import TASKS
from ipmj.plant.parameters import TABLE_I, CartPoleParams
from ipmj.plant.mjcf import CartPolePlant
from ipmj.runs.scenario import PLANT_OPTIONS, Scenario, run_scenario


def _grid(seeds=(0, 1, 10), durations=(None, 2.5, 6.0, 6.000000000000001, 20.0)):
    for c, t, cond, conf, g, seed, d in itertools.product(FAMILIES, TASKS, CONDITIONS, ("upright", "hanging"),
                                                         GAIN_SETS, seeds, durations):
        if g == "design" and c != "lqr":  # only LQR has a design gain set
            continue
        yield Scenario(c, t, cond, conf, g, seed, d)


def test_stem_format():
    assert Scenario("hybrid", "balance", "nominal", "upright", "tuned", 0).stem == \
        "balance_nominal_upright_tuned_hybrid_s0"
    s = Scenario("pid", "position", "mass_length_variation", "hanging", "paper", 3, duration=2.5)
    assert s.stem == "position_mass_length_variation_hanging_paper_pid_s3_d2.5"
    assert s.key == ("position", "mass_length_variation", "hanging", "paper", "pid", 3, 2.5)
    assert s.key_text == "position/mass_length_variation/hanging/paper/pid/3/2.5"
    assert Scenario("lqr", "velocity", duration=6).stem.endswith("_s0_d6")


def test_the_default_horizon_is_one_run_with_one_name():
    # duration None and the task's own horizon are the same run: the same key, the same file.
    for name, t in TASKS.items():
        a, b = Scenario("lqr", name), Scenario("lqr", name, duration=t.duration)
        assert a.key == b.key and a.stem == b.stem and a.key_text == b.key_text
        assert "_d" not in a.stem


def test_distinct_scenarios_have_distinct_keys_and_stems():
    grid = list(_grid())
    keys = {s.key for s in grid}
    # Every field but the horizon tells the scenarios apart; 20 s is balance's default horizon.
    assert len(keys) == len(grid) - len([s for s in grid if s.task == "balance" and s.duration == 20.0])
    stems = {}
    texts = {}
    for s in grid:
        assert stems.setdefault(s.stem, s.key) == s.key, s.stem  # one stem, one key
        assert texts.setdefault(s.key_text, s.key) == s.key, s.key_text
    assert len(stems) == len(texts) == len(keys)


def test_different_seeds_and_durations_never_share_a_file():
    base = Scenario("hybrid", "position", "disturbance", "hanging", "paper", 0)
    others = [Scenario("hybrid", "position", "disturbance", "hanging", "paper", 1),
              Scenario("hybrid", "position", "disturbance", "hanging", "paper", 0, duration=2.5),
              Scenario("hybrid", "position", "disturbance", "hanging", "paper", 0, duration=2.0),
              Scenario("hybrid", "position", "disturbance", "hanging", "paper", 0, duration=2.0000001)]
    stems = [s.stem for s in [base, *others]]
    assert len(set(stems)) == len(stems)


def test_measures_for_each_task():
    assert measures_for("position") == ("cart position",)
    assert measures_for("velocity") == ("cart velocity",)
    assert measures_for("balance") == ("cart position", "pendulum angle")
    with pytest.raises(ValueError, match="task must be one of position, velocity, balance, swingup; got 'swing'"):
        measures_for("swing")
    output_signal = {"position": "x", "velocity": "x_dot"}
    for name, t in TASKS.items():
        assert all(m in MEASURES for m in measures_for(name))
        assert MEASURES[measures_for(name)[0]][0] == output_signal[t.output]  # the tracked output first
    for tdef in TABLES.values():  # every table judges one of its task's signals
        assert tdef.measure in measures_for(tdef.task), tdef.id


def test_table_cells_are_scenarios_of_the_table():
    t = TABLES["XII"]
    s = t.scenario("lqr", "upright", "paper", 2, 6.0)
    # With the reproduction's hard actuator limit (ipmj.plant.parameters.ACTUATOR_LIMIT, 20 N).
    assert s == Scenario("lqr", "balance", "disturbance", "upright", "paper", 2, 6.0, force_limit=20.0)
    assert TABLES["XIII"].scenario("lqr", "upright", "paper", 2, 6.0).key == s.key  # XII/XIII share runs


def test_run_scenario_checks_the_engine():
    s = Scenario("pid", "position", configuration="hanging", gains="paper", duration=0.05)
    with pytest.raises(ValueError, match="engine must be one of native, python; got 'cuda'"):
        run_scenario(s, engine="cuda")
    assert run_scenario(s, engine="python").status == "completed"


# --- plant options (issue 12): part of the scenario, its key, its stem and its metadata ---------

OPTION_VALUES = {"cart_damping": (0.5, 2.0), "pivot_damping": (0.01, 0.02), "cart_coulomb": (1.0, 0.25),
                 "force_limit": (10.0, 7.5)}


def test_plant_options_are_in_the_stem_only_when_not_default():
    s = Scenario("lqr", "position", cart_damping=0.5, pivot_damping=0.01, cart_coulomb=1, force_limit=10)
    assert s.stem == "position_nominal_upright_tuned_lqr_s0_cd0.5_pd0.01_cc1_fl10"
    assert s.key == ("position", "nominal", "upright", "tuned", "lqr", 0, 30.0, ("cart_damping", 0.5),
                     ("pivot_damping", 0.01), ("cart_coulomb", 1.0), ("force_limit", 10.0))
    assert s.key_text.endswith("/cart_damping=0.5/pivot_damping=0.01/cart_coulomb=1.0/force_limit=10.0")
    # A scenario's default force limit is the actuator limit (issue 32): no limit is an option set.
    defaults = Scenario("lqr", "position", cart_damping=0, pivot_damping=-0.0, cart_coulomb=0.0, force_limit=20)
    assert defaults == Scenario("lqr", "position") and defaults.stem == "position_nominal_upright_tuned_lqr_s0"
    assert Scenario("lqr", "position", force_limit=math.inf).stem == "position_nominal_upright_tuned_lqr_s0_flinf"
    assert defaults.key == Scenario("lqr", "position").key and len(defaults.key) == 7
    assert Scenario("lqr", "position", duration=2, pivot_damping=0.002).stem.endswith("_s0_d2_pd0.002")


def test_runs_with_different_plant_options_never_share_a_file():
    grid = []
    for base in (Scenario("hybrid", "position", "disturbance", "hanging", "paper", 0),
                 Scenario("hybrid", "position", "disturbance", "hanging", "paper", 1, duration=2.5)):
        for chosen in itertools.product(*[(None, *v) for v in OPTION_VALUES.values()]):
            changes = {k: v for k, v in zip(OPTION_VALUES, chosen) if v is not None}
            grid.append(dataclasses.replace(base, **changes))
    assert len(grid) == 2 * 3**4
    assert len({s.key for s in grid}) == len({s.stem for s in grid}) == len({s.key_text for s in grid}) == len(grid)


@pytest.mark.parametrize("force_limit", [math.inf, 10.0])
def test_plant_options_round_trip_through_json_and_old_metadata_loads(force_limit):
    s = Scenario("pid", "velocity", "mass_variation", "hanging", "paper", 3, 1.5, cart_damping=0.25,
                 pivot_damping=0.003, cart_coulomb=0.5, force_limit=force_limit)
    text = json.dumps(s.as_dict(), allow_nan=False)  # JSON proper: no Infinity
    assert (json.loads(text)["force_limit"] is None) == math.isinf(force_limit)
    assert Scenario.from_dict(json.loads(text)) == s
    old = {k: v for k, v in Scenario("pid", "velocity").as_dict().items() if k not in PLANT_OPTIONS}
    loaded = Scenario.from_dict(old)
    # A record from before the plant options had no limit, and loads as such (not the default's).
    assert loaded == Scenario("pid", "velocity", force_limit=math.inf)
    assert loaded.plant_options == {**PLANT_OPTIONS, "force_limit": math.inf}


def test_plant_option_defaults_are_the_parameters_defaults_but_the_actuator_limit():
    defaults = {f.name: f.default for f in dataclasses.fields(CartPoleParams)}
    assert set(PLANT_OPTIONS) == {"cart_damping", "pivot_damping", "cart_coulomb", "rod_fraction", "force_limit"}
    assert PLANT_OPTIONS == {**{k: defaults[k] for k in PLANT_OPTIONS}, "force_limit": ACTUATOR_LIMIT}
    assert Scenario("lqr", "position").plant_options == PLANT_OPTIONS


@pytest.mark.parametrize("name,value,message", [
    ("cart_damping", -0.1, "cart_damping must be non-negative and finite, got -0.1"),
    ("pivot_damping", math.nan, "pivot_damping must be non-negative and finite, got nan"),
    ("cart_coulomb", math.inf, "cart_coulomb must be non-negative and finite, got inf"),
    ("force_limit", 0.0, r"force_limit must be positive \(math.inf for no limit\), got 0.0"),
    ("force_limit", "10", "force_limit must be a real number, got '10'"),
])
def test_bad_plant_options_are_one_line_errors_naming_them(name, value, message):
    with pytest.raises(ValueError, match=f"^{message}$"):
        Scenario("lqr", "position", **{name: value})


def test_run_scenario_applies_the_options_and_designs_on_the_nominal_model():
    s = Scenario("lqr", "position", "mass_length_variation", "upright", "tuned", 0, 0.2, cart_damping=0.5,
                 pivot_damping=0.01, cart_coulomb=1.0, force_limit=10.0)
    plant = CartPolePlant(configuration="upright")
    run = run_scenario(s, plant=plant)
    expected = TABLE_I.scaled(M=1.15, l=1.05).replace(cart_damping=0.5, pivot_damping=0.01, cart_coulomb=1.0,
                                                      force_limit=10.0)
    assert CONDITIONS["mass_length_variation"].params(TABLE_I) == TABLE_I.scaled(M=1.15, l=1.05)
    assert plant.params == expected and run.metadata["params"] == expected.as_dict()
    assert run.metadata["design_params"] == TABLE_I.as_dict()
    assert run.metadata["scenario"] == s.as_dict()
    # The next scenario without options takes the plant back to the condition's parameters.
    run_scenario(Scenario("lqr", "position", "nominal", "upright", duration=0.2), plant=plant)
    assert plant.params == TABLE_I.replace(force_limit=ACTUATOR_LIMIT)
