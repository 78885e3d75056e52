"""``ipmj run``'s file names, its ``--engine`` option, and the shared option types of ``ipmj.cli``."""

from __future__ import annotations

import argparse
import json
import re

import pytest

from ipmj.cli import main
from ipmj.cli.options import DURATION, JOBS, PIXELS, SEED, CliError, output_folder
from ipmj.gains.sets import FAMILIES
from ipmj.runs.scenario import Scenario


def _run(tmp_path, *extra: str) -> int:
    return main(["run", "--controller", "pid", "--gains", "paper", "--task", "position", "--configuration",
                 "hanging", "--out", str(tmp_path), *extra])


@pytest.mark.parametrize("engine", ["native", "python"])
def test_run_writes_files_named_by_the_scenario_stem(engine, tmp_path, capsys):
    assert _run(tmp_path, "--duration", "0.5", "--engine", engine) == 0
    stem = Scenario("pid", "position", "nominal", "hanging", "paper", 0, duration=0.5).stem
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{stem}.json", f"{stem}.mcap"]
    data = json.loads((tmp_path / f"{stem}.json").read_text())
    assert data["log"] == str(tmp_path / f"{stem}.mcap")
    assert list(data["measures"]) == ["cart position"]
    assert f"log: {tmp_path / stem}.mcap" in capsys.readouterr().out


@pytest.mark.parametrize("configuration", ["hanging", "upright"])
@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_runs_with_the_default_options(family, configuration, tmp_path, capsys):
    # As the README lists them: `ipmj run --controller F` (the shipped tuned gains, the default
    # task and condition), both configurations: the run completes and its output settles.
    assert main(["run", "--controller", family, "--configuration", configuration, "--out", str(tmp_path)]) == 0
    (result,) = tmp_path.glob("*.json")
    data = json.loads(result.read_text())
    assert data["status"] == "completed" and data["scenario"]["gains"] == "tuned", data.get("reason")
    assert data["measures"]["cart position"]["settling_time"] is not None
    assert "settling time" in capsys.readouterr().out


def test_runs_with_other_durations_or_seeds_do_not_overwrite_each_other(tmp_path):
    for extra in (["--duration", "0.5"], ["--duration", "0.25"], ["--duration", "0.5", "--seed", "1"]):
        assert _run(tmp_path, *extra) == 0
    assert len(list(tmp_path.glob("*.mcap"))) == 3 and len(list(tmp_path.glob("*.json"))) == 3


def test_balance_is_judged_on_cart_and_angle(tmp_path):
    assert main(["run", "--controller", "lqr", "--gains", "paper", "--task", "balance", "--configuration",
                 "hanging", "--duration", "0.5", "--out", str(tmp_path)]) == 0
    (result,) = tmp_path.glob("*.json")
    assert list(json.loads(result.read_text())["measures"]) == ["cart position", "pendulum angle"]


def test_bad_engine_exits_with_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        _run(tmp_path, "--engine", "gpu")
    assert exc.value.code == 2
    assert "invalid choice: 'gpu'" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_unwritable_out_is_a_one_line_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert _run(tmp_path / "file" / "sub", "--duration", "0.1") == 2
    err = capsys.readouterr().err
    assert err.startswith("ipmj run: error: cannot write to ") and err.count("\n") == 1


def test_option_types():
    assert SEED("0") == 0 and JOBS("1") == 1 and DURATION("2.5") == 2.5 and PIXELS("640") == 640
    for parse, bad, message in ((SEED, "-1", "must be an integer from 0 to 9223372036854775807"),
                                (JOBS, "0", f"must be an integer from 1 to {JOBS.maximum}"),
                                (JOBS, "x", f"must be an integer from 1 to {JOBS.maximum}"),
                                (DURATION, "inf", "must be a number from 0.001 s (one control tick) to 600 s"),
                                (DURATION, "nan", "must be a number from 0.001 s"),
                                (PIXELS, "641", "must be an even number of pixels from 16 to 4096")):
        with pytest.raises(argparse.ArgumentTypeError, match=re.escape(message) + ".*" + re.escape(repr(bad))):
            parse(bad)


def test_output_folder(tmp_path):
    assert output_folder(tmp_path / "a" / "b") == tmp_path / "a" / "b" and (tmp_path / "a" / "b").is_dir()
    (tmp_path / "f").write_text("")
    with pytest.raises(CliError, match=f"cannot write to {tmp_path / 'f' / 'g'}: "):
        output_folder(tmp_path / "f" / "g")


PLANT_FLAGS = ["--cart-damping", "0.5", "--pivot-damping", "0.01", "--cart-coulomb", "1", "--force-limit", "10"]


def test_run_with_every_plant_option_names_its_files_by_them_and_replays_exactly(tmp_path, capsys):
    assert _run(tmp_path, "--duration", "1", *PLANT_FLAGS) == 0
    s = Scenario("pid", "position", "nominal", "hanging", "paper", 0, duration=1.0, cart_damping=0.5,
                 pivot_damping=0.01, cart_coulomb=1.0, force_limit=10.0)
    assert s.stem == "position_nominal_hanging_paper_pid_s0_d1_cd0.5_pd0.01_cc1_fl10"
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{s.stem}.json", f"{s.stem}.mcap"]
    data = json.loads((tmp_path / f"{s.stem}.json").read_text())
    assert data["scenario"] == s.as_dict() and Scenario.from_dict(data["scenario"]) == s
    capsys.readouterr()
    assert main(["replay", str(tmp_path / f"{s.stem}.mcap")]) == 0
    out = capsys.readouterr().out
    assert "largest difference from the logged trajectory: 0\n" in out
    assert "largest difference in force_applied: 0\n" in out


def test_plant_options_default_to_none_but_the_actuator_limit_and_a_limit_of_none_is_no_limit(tmp_path):
    # ipmj run's default is the 20 N limit the tuned gains and the reproduction use (issue 32).
    assert _run(tmp_path, "--duration", "0.25") == 0
    assert _run(tmp_path, "--duration", "0.25", "--force-limit", "20", "--cart-damping", "0") == 0
    assert [p.name for p in tmp_path.glob("*.json")] == [
        f"{Scenario('pid', 'position', 'nominal', 'hanging', 'paper', 0, 0.25, force_limit=20.0).stem}.json"]
    for flags in (["--cart-damping", "0.5"], ["--pivot-damping", "0.01"], ["--cart-coulomb", "1"],
                  ["--force-limit", "10"], ["--force-limit", "10", "--cart-coulomb", "1"], ["--force-limit", "none"]):
        assert _run(tmp_path, "--duration", "0.25", *flags) == 0
    assert len(list(tmp_path.glob("*.mcap"))) == len(list(tmp_path.glob("*.json"))) == 7


@pytest.mark.parametrize("flag,value,message", [
    ("--cart-damping", "-1", "must be a number from 0 to 100 N s/m (the cart's time constant is then 14 ms)"),
    ("--pivot-damping", "2", "must be a number from 0 to 1 N m s/rad (the hinge's time constant is then 26 ms)"),
    ("--cart-coulomb", "nan", "must be a number from 0 to 100 N (seven times the weight of cart and pendulum)"),
    ("--force-limit", "0", "must be none or a number from 0.01 to 10000 N"),
])
def test_bad_plant_options_exit_with_one_line_stating_the_bounds(flag, value, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        _run(tmp_path, f"{flag}={value}")
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err == f"ipmj run: error: argument {flag}: {message}, got {value!r}\n"
    assert list(tmp_path.iterdir()) == []
