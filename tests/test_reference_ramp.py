"""``--reference ramp`` (issue 41's first feature): a constant-speed move to the step's value
over a stated time, then a hold, wherever a step can be chosen.

A reference signal is one class (``ipmj.problem.tasks.Ramp`` beside ``Step``) sharing one small
protocol: sampled over times, its start, initial and final values, and the size normalised
indices divide by. The run's task is a value (``Scenario.task_value``) that carries it to the
engines, the indices, sweeps and the environments.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ipmj.cli import main
from ipmj.problem.tasks import Ramp, Step, reference_signal, task
from ipmj.runs.scenario import Scenario, run_scenario


def test_a_ramp_moves_at_constant_speed_then_holds():
    r = Ramp(0.3, duration=2.0, start=1.0, initial=0.1)
    t = np.array([0.0, 1.0, 2.0, 3.0, 10.0])
    assert np.allclose(r.sample(t), [0.1, 0.1, 0.2, 0.3, 0.3], rtol=0, atol=1e-15)
    assert r(2.5) == pytest.approx(0.25, abs=1e-15) and r.final == 0.3 and r.size == pytest.approx(0.2)
    step = Step(0.3, 1.0, 0.1)
    assert (step.final, step.size) == (0.3, pytest.approx(0.2))
    for bad in ({"duration": 0.0}, {"duration": math.nan}, {"start": -1.0}):
        with pytest.raises(ValueError, match="ramp"):
            Ramp(0.3, **bad)


def test_the_reference_is_chosen_by_name_on_the_tasks_step():
    step = task("position").reference
    assert reference_signal("step", step) is step
    assert reference_signal("ramp", step) == Ramp(step.amplitude, 1.0, step.start, step.initial)
    assert reference_signal("ramp:2.5", step).duration == 2.5
    for bad in ("sine", "ramp:x", "ramp:-1"):
        with pytest.raises(ValueError, match="ramp|reference"):
            reference_signal(bad, step)


@pytest.mark.parametrize("engine", ["native", "python"])
def test_a_ramp_run_tracks_the_ramp_and_names_it(engine):
    s = Scenario("lqr", "position", configuration="hanging", duration=6.0, reference="ramp:2")
    assert s.stem.endswith("_d6_ramp2") and ("reference", "ramp:2") in s.key
    assert Scenario.from_dict(json.loads(json.dumps(s.as_dict()))) == s
    run = run_scenario(s, engine=engine)
    assert np.allclose(run.reference, Ramp(0.3, 2.0).sample(run.time), rtol=0, atol=1e-15)
    step = run_scenario(Scenario("lqr", "position", configuration="hanging", duration=6.0), engine=engine)
    # The ramp asks for a gentler move: less force at the start than the step.
    assert np.max(np.abs(run.force_applied)) < np.max(np.abs(step.force_applied))
    from ipmj.indices.evaluation import evaluate

    idx = evaluate(run, s.task_value, "cart position")["indices"]
    assert 2.0 < idx["settling_time"] < 6.0  # settles after the ramp ends, within the record


def test_the_step_scenario_is_what_it_was():
    s = Scenario("lqr", "position")
    assert "reference" not in s.as_dict() and s.task_value is task("position")


def test_ramp_from_the_command_line_and_a_sweep_and_an_environment(tmp_path, capsys):
    assert main(["run", "--controller", "lqr", "--task", "velocity", "--configuration", "hanging",
                 "--duration", "4", "--reference", "ramp:1.5", "--out", str(tmp_path)]) == 0
    [result] = tmp_path.glob("*_ramp1.5.json")
    assert json.loads(result.read_text())["scenario"]["reference"] == "ramp:1.5"
    capsys.readouterr()
    assert main(["replay", str(result.with_suffix(".mcap"))]) == 0
    assert "largest difference from the logged trajectory: 0\n" in capsys.readouterr().out
    from ipmj.envs.core import EnvOptions
    from ipmj.sweep.grid import Axis, Grid

    assert EnvOptions(task="position", reference="ramp").task_def.reference == Ramp(0.3, 1.0)
    grid = Grid(("lqr",), "position", "hanging", "nominal", "tuned", 1, 4.0, 20.0, (Axis("M", 1.0, 1.4, 2),),
                reference="ramp")
    assert grid.definition()["reference"] == "ramp" and grid.spec()["reference"] == "ramp"


def test_a_ramp_where_there_is_no_step_is_one_line():
    with pytest.raises(ValueError, match="reference must be step for the task 'swingup'"):
        Scenario("energy", "swingup", reference="ramp")
