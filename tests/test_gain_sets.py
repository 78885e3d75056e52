"""The paper and tuned gain sets on MuJoCo runs (issue 4, done-when 1, 2 and 7)."""

import json

import pytest

from ipmj.plant.parameters import ACTUATOR_LIMIT

from ipmj.cli import main
from ipmj.gains.sets import FAMILIES
from ipmj.indices.evaluation import evaluate, measures_for
from ipmj.problem.tasks import TASKS
from ipmj.runs.scenario import Scenario, run_scenario
from ipmj.tuning import TUNED_FAMILIES

CONFIGS = ("upright", "hanging")
#: Every tuned gain set the shipped file holds: each family's and the MPC's.
TUNED_CASES = [(f, t, c) for f in TUNED_FAMILIES for t in TASKS for c in CONFIGS]


def measure_of(task):
    """The tracked output's measure: the first a task is judged on."""
    return measures_for(task)[0]


@pytest.mark.parametrize("family, task, configuration", TUNED_CASES)
def test_tuned_gains_do_the_task(family, task, configuration):
    # Under the actuator limit they were tuned with (ipmj.tuning): the tuned upright hybrid's
    # velocity loop, unsaturated, flips the pendulum in its first 0.1 s.
    run = run_scenario(Scenario(controller=family, task=task, configuration=configuration, gains="tuned",
                                force_limit=ACTUATOR_LIMIT))
    assert run.status == "completed", run.reason
    result = evaluate(run, TASKS[task], measure_of(task))["indices"]
    assert result["settling_time"] is not None, "the tracked output did not settle in the 2% band"
    assert result["settling_time"] < TASKS[task].duration
    if configuration == "upright":
        # The pendulum stays up the whole run and ends near upright.
        assert abs(run.state[:, 0]).max() < 0.5
        assert abs(run.state[-1, 0]) < 0.01
    if task != "velocity":
        assert abs(run.state[-1, 2] - 0.3) < 0.01  # the cart reaches 0.3 m


#: What the paper's own gains do (asserted, so that a change of behaviour is noticed):
#: upright, every loop set of the paper falls (its VI.A loops have no angle channel, Table
#: III's angle gain is below (M+m) g, and the reported K does not hold the upright model);
#: hanging, LQR's reported K settles, Table II's position PID (ki = 16 against kp = 0.6)
#: oscillates without settling, Table III's loops let the cart run off the track.
PAPER_OUTCOME = {
    ("lqr", "hanging", "position"): "settles",
    ("lqr", "hanging", "velocity"): "settles",
    ("lqr", "hanging", "balance"): "settles",
    ("pid", "hanging", "position"): "does not settle",
    ("pid", "hanging", "balance"): "fell",
}


@pytest.mark.parametrize("configuration", CONFIGS)
@pytest.mark.parametrize("task", tuple(TASKS))
@pytest.mark.parametrize("family", ("hybrid", "lqr", "pid"))
def test_paper_gains_run_verbatim(family, task, configuration):
    run = run_scenario(Scenario(controller=family, task=task, configuration=configuration, gains="paper"))
    assert run.metadata["gains"]["family"] == family
    if configuration == "upright":
        assert run.status == "fell" and "pendulum angle" in run.reason
        assert run.end_time < 2.0
        return
    expected = PAPER_OUTCOME.get((family, configuration, task))
    if expected is None:
        assert run.status in ("completed", "fell")
        return
    if expected == "fell":
        assert run.status == "fell" and run.reason
        return
    assert run.status == "completed"
    settling = evaluate(run, TASKS[task], measure_of(task))["indices"]["settling_time"]
    assert (settling is not None) == (expected == "settles")


@pytest.mark.parametrize("family,gains,task", [(f, "paper", "balance") for f in FAMILIES]
                         + [(f, "tuned", "balance" if f in FAMILIES else "position") for f in TUNED_FAMILIES])
def test_cli_run_accepts_every_controller_and_gain_set(family, gains, task, tmp_path, capsys):
    code = main(["run", "--controller", family, "--gains", gains, "--task", task,
                 "--configuration", "hanging", "--duration", "1", "--out", str(tmp_path)])
    assert code == 0
    out = capsys.readouterr().out
    assert f"{family} ({gains} gains), task {task}" in out
    (result_file,) = tmp_path.glob("*.json")
    data = json.loads(result_file.read_text())
    assert data["scenario"]["controller"] == family and data["scenario"]["gains"] == gains
    assert data["status"] in ("completed", "fell")
    assert (tmp_path / result_file.name.replace(".json", ".mcap")).is_file()


def test_cli_run_bad_options_exit_with_one_line(capsys):
    assert main(["run", "--controller", "smc"]) == 2  # neither a family nor a plug-in spec (issue 22)
    assert capsys.readouterr().err.startswith("ipmj run: error: controller 'smc' is neither one of hybrid")
    with pytest.raises(SystemExit):
        main(["run", "--duration", "-3"])
    assert "must be a number from 0.001 s (one control tick) to 600 s" in capsys.readouterr().err  # issue 11
