"""`ipmj tune`: the tuning routine writes gains and its search record (issue 4), to a file of the
working folder, whole, replacing or merging only when asked (issue 11); `--tuned-gains FILE`."""

import json
import os
from pathlib import Path

import pytest

import ipmj
from ipmj import log
from ipmj.cli import main
from ipmj.gainsets import TUNED_GAINS_ENV, TUNED_GAINS_FILE
from ipmj.scenario import Scenario, run_scenario
from ipmj.tuning import FORCE_BUDGET, INFEASIBLE, cost_of, merge, problem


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


def test_tune_refuses_a_tiny_budget(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["tune", "--budget", "1", "--out", str(tmp_path / "never-written.json")])
    assert exit_.value.code == 2
    assert "argument --budget: must be an integer from 2 runs" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


# --- where `ipmj tune` writes (issue 11): never into the package, never over a file unasked ---

ONE = ["--controllers", "lqr", "--configurations", "upright", "--tasks", "position", "--budget", "2", "--jobs", "1"]


def _shipped_bytes() -> bytes:
    return (Path(ipmj.__file__).with_name(TUNED_GAINS_FILE)).read_bytes()


def test_tune_writes_to_the_working_folder_and_replaces_a_file_only_with_force(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    shipped = _shipped_bytes()
    assert main(["tune", *ONE]) == 0
    written = (tmp_path / "tuned_gains.json").read_bytes()
    assert set(json.loads(written)["gains"]) == {"lqr"} and _shipped_bytes() == shipped
    capsys.readouterr()
    assert main(["tune", *ONE]) == 2
    err = capsys.readouterr().err
    assert err == "ipmj tune: error: tuned_gains.json exists; pass --force to replace it or --merge to update only " \
                  "the tuned combinations in it\n"
    assert (tmp_path / "tuned_gains.json").read_bytes() == written
    assert main(["tune", *ONE, "--force"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tuned_gains.json"]  # nothing partial beside it
    with pytest.raises(SystemExit) as exit_:
        main(["tune", *ONE, "--force", "--merge"])
    assert exit_.value.code == 2


def test_a_partial_tune_merged_into_a_file_keeps_every_other_entry(tmp_path):
    copy = tmp_path / "copy.json"
    copy.write_bytes(_shipped_bytes())
    before = json.loads(copy.read_text())
    argv = ["tune", "--controllers", "pid", "--configurations", "hanging", "--tasks", "position", "--budget", "3",
            "--jobs", "1", "--out", str(copy), "--merge"]
    assert main(argv) == 0
    after = json.loads(copy.read_text())
    tuned = ("pid", "hanging", "position")
    for f, per_conf in before["gains"].items():
        for c, per_task in per_conf.items():
            for t, gains in per_task.items():
                if (f, c, t) != tuned:
                    assert after["gains"][f][c][t] == gains and after["search"][f][c][t] == before["search"][f][c][t]
    record = after["search"]["pid"]["hanging"]["position"]
    assert record["budget_runs"] == 3 and record["evaluations"] <= 3
    assert {k: after[k] for k in ("description", "cost", "command")} == {k: before[k] for k in ("description", "cost", "command")}
    assert after["merges"] == [{"command": "ipmj " + " ".join(argv), "combinations": ["pid/hanging/position"]}]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy.json"]


def test_merge_refuses_a_file_that_is_not_tuned_gains(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    assert main(["tune", *ONE, "--out", str(bad), "--merge"]) == 2
    assert "cannot merge into" in capsys.readouterr().err and bad.read_text() == "[1, 2]"


def test_run_uses_the_tuned_gains_file_it_is_given(tmp_path, capsys):
    data = json.loads(_shipped_bytes())
    data["gains"]["pid"]["hanging"]["position"]["channels"]["position"]["kp"] = 12.5
    mine = tmp_path / "mine.json"
    mine.write_text(json.dumps(data))
    out = tmp_path / "runs"
    run = ["run", "--controller", "pid", "--task", "position", "--configuration", "hanging", "--duration", "0.2",
           "--out", str(out)]
    assert main([*run, "--tuned-gains", str(mine)]) == 0
    (logged,) = out.glob("*.mcap")
    assert log.read(logged).metadata["gains"] == data["gains"]["pid"]["hanging"]["position"]
    assert TUNED_GAINS_ENV not in os.environ  # the choice ends with the command
    del data["gains"]["pid"]["hanging"]
    other = tmp_path / "other.json"  # another name: a file is read once per process
    other.write_text(json.dumps(data))
    capsys.readouterr()
    assert main([*run, "--tuned-gains", str(other)]) == 2
    assert capsys.readouterr().err == (f"ipmj run: error: no tuned gains for pid / hanging / position in {other}; "
                                       "run `ipmj tune`\n")


def test_merge_replaces_only_what_was_tuned():
    old = {"description": "d", "cost": {"budget_runs": 120}, "command": "c",
           "gains": {"pid": {"hanging": {"position": {"a": 1}, "velocity": {"b": 2}}}},
           "search": {"pid": {"hanging": {"position": {"cost": 1.0}, "velocity": {"cost": 2.0}}}}}
    new = {"description": "n", "cost": {"budget_runs": 4}, "command": "x",
           "gains": {"pid": {"hanging": {"position": {"a": 9}}}, "lqr": {"upright": {"balance": {"K": [1]}}}},
           "search": {"pid": {"hanging": {"position": {"cost": 0.5}}}, "lqr": {"upright": {"balance": {"cost": 3.0}}}}}
    merged = merge(old, new, command="ipmj tune --merge")
    assert merged["gains"] == {"pid": {"hanging": {"position": {"a": 9}, "velocity": {"b": 2}}},
                               "lqr": {"upright": {"balance": {"K": [1]}}}}
    assert merged["search"]["pid"]["hanging"] == {"position": {"cost": 0.5}, "velocity": {"cost": 2.0}}
    assert (merged["description"], merged["cost"], merged["command"]) == ("d", {"budget_runs": 120}, "c")
    assert merged["merges"] == [{"command": "ipmj tune --merge",
                                 "combinations": ["pid/hanging/position", "lqr/upright/balance"]}]
    assert old["gains"]["pid"]["hanging"]["position"] == {"a": 1}  # the input is not changed
