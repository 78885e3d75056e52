"""One identity per scenario (issue 9, 5): ``Scenario.key``, ``key_text`` and ``stem``; the signals
each task is judged on; the ``engine`` keyword of ``run_scenario``."""

from __future__ import annotations

import itertools

import pytest

from ipmj.conditions import CONDITIONS
from ipmj.gainsets import FAMILIES, GAIN_SETS
from ipmj.evaluation import MEASURES, measures_for
from ipmj.experiments.tables import TABLES
from ipmj.references import TASKS
from ipmj.scenario import Scenario, run_scenario


def _grid(seeds=(0, 1, 10), durations=(None, 2.5, 6.0, 6.000000000000001, 20.0)):
    for c, t, cond, conf, g, seed, d in itertools.product(FAMILIES, TASKS, CONDITIONS, ("upright", "hanging"),
                                                         GAIN_SETS, seeds, durations):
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
    with pytest.raises(ValueError, match="task must be one of position, velocity, balance; got 'swing'"):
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
    assert s == Scenario("lqr", "balance", "disturbance", "upright", "paper", 2, 6.0)
    assert TABLES["XIII"].scenario("lqr", "upright", "paper", 2, 6.0).key == s.key  # XII/XIII share runs


def test_run_scenario_checks_the_engine():
    s = Scenario("pid", "position", configuration="hanging", gains="paper", duration=0.05)
    with pytest.raises(ValueError, match="engine must be one of native, python; got 'cuda'"):
        run_scenario(s, engine="cuda")
    assert run_scenario(s, engine="python").status == "completed"
