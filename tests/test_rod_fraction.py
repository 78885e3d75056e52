"""``--rod-fraction F`` (issue 41's third feature): a pendulum whose mass is spread along its rod.

The share ``F`` of the pendulum's mass lies uniformly along the rod from the hinge to the bob.
MuJoCo and the one set of equations agree on it (tests/test_equations_once.py, to 1e-12);
here: the command line and the API carry it to a run, its log and replay, a bound, a sweep axis
and an environment.
"""

from __future__ import annotations

import json
import math

import pytest

from ipmj.cli import main
from ipmj.plant.parameters import TABLE_I


def test_a_run_on_a_rod_logs_it_and_replays_bit_for_bit(tmp_path, capsys):
    assert main(["run", "--controller", "lqr", "--task", "balance", "--configuration", "upright", "--duration", "1",
                 "--rod-fraction", "0.6", "--out", str(tmp_path)]) == 0
    [result] = tmp_path.glob("*_rf0.6.json")
    data = json.loads(result.read_text())
    assert data["scenario"]["rod_fraction"] == 0.6
    capsys.readouterr()
    assert main(["replay", str(result.with_suffix(".mcap"))]) == 0
    assert "largest difference from the logged trajectory: 0\n" in capsys.readouterr().out


def test_a_rod_changes_the_run_and_its_plant(tmp_path):
    from ipmj.runs.scenario import Scenario, run_scenario

    bob = run_scenario(Scenario("lqr", "balance", duration=0.5))
    rod = run_scenario(Scenario("lqr", "balance", duration=0.5, rod_fraction=1.0))
    assert rod.metadata["params"]["rod_fraction"] == 1.0 and "rod_fraction" not in bob.metadata["params"]
    assert abs(rod.state[-1, 0] - bob.state[-1, 0]) > 1e-6


def test_the_bound_follows_the_rod_and_mujoco_replays_its_optimum(tmp_path, capsys):
    argv = ["bound", "--task", "velocity", "--configuration", "hanging", "--out", str(tmp_path)]
    assert main([*argv, "--rod-fraction", "0.5"]) == 0
    out = capsys.readouterr()
    assert "time-optimal settling time:" in out.out
    replay = float(out.err.split("states within ")[1].split(" ")[0])
    assert replay < 1e-9  # MuJoCo's rod and the optimiser's equations: the same trajectory
    entry = next(iter(json.loads((tmp_path / "bounds.json").read_text())["bounds"].values()))
    assert entry["key"]["plant"]["rod_fraction"] == 0.5


def test_a_bad_rod_fraction_is_one_line_and_status_2(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["run", "--rod-fraction", "1.5"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "--rod-fraction: must be a number from 0 to 1" in err and len(err.strip().splitlines()) == 1


def test_the_rod_is_a_sweep_axis_and_an_environment_option():
    from ipmj.envs.core import EnvOptions
    from ipmj.sweep.grid import AXES, Axis

    assert AXES["rod_fraction"].maximum == 1.0
    Axis("rod_fraction", 0.0, 1.0, 3)
    with pytest.raises(ValueError, match="rod_fraction"):
        Axis("rod_fraction", 0.0, 2.0, 3)
    params = EnvOptions(rod_fraction=0.25).plant_params("nominal")
    assert params.rod_fraction == 0.25 and math.isclose(params.centre_distance, TABLE_I.l * 0.875)
