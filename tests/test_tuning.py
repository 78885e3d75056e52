"""`ipmj tune`: the tuning routine writes gains and its search record (issue 4)."""

import json

from ipmj.cli import main
from ipmj.scenario import Scenario, run_scenario
from ipmj.tuning import FORCE_BUDGET, INFEASIBLE, cost_of, problem


def test_tune_writes_gains_that_run(tmp_path, capsys):
    out = tmp_path / "gains.json"
    assert main(["tune", "--controllers", "pid", "--configurations", "hanging", "--tasks", "position",
                 "--budget", "4", "--jobs", "1", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    gains = data["gains"]["pid"]["hanging"]["position"]
    record = data["search"]["pid"]["hanging"]["position"]
    assert record["evaluations"] <= 4 and record["cost"] <= record["initial_cost"]
    assert data["cost"]["force_budget_N"] == FORCE_BUDGET
    run = run_scenario(Scenario(controller="pid", task="position", configuration="hanging", duration=5.0),
                       gains=gains)
    assert run.status == "completed"


def test_identical_problems_are_searched_once(tmp_path):
    out = tmp_path / "gains.json"
    assert main(["tune", "--controllers", "lqr", "--configurations", "upright", "--tasks", "position",
                 "balance", "--budget", "2", "--jobs", "1", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    record = data["search"]["lqr"]["upright"]
    assert record["balance"]["same_problem_as"] == "lqr/upright/position"
    assert data["gains"]["lqr"]["upright"]["balance"] == data["gains"]["lqr"]["upright"]["position"]


def test_a_fall_is_infeasible():
    prob = problem("pid", "upright", "balance")
    gains = prob.gains(prob.initial())
    gains["channels"]["angle"]["kp"] = 1.0  # far below (M+m) g: the pendulum falls
    run = run_scenario(Scenario(controller="pid", task="balance", configuration="upright", duration=5.0),
                       gains=gains)
    assert run.status == "fell"
    cost, info = cost_of(run, "balance")
    assert cost > INFEASIBLE and info["status"] == "fell"


def test_tune_refuses_a_tiny_budget(capsys):
    assert main(["tune", "--budget", "1", "--out", "/tmp/never-written.json"]) == 2
    assert "--budget must be at least 2" in capsys.readouterr().err
