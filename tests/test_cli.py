"""``ipmj run``'s file names, its ``--engine`` option, and the shared option types of ``ipmj.cli``."""

from __future__ import annotations

import argparse
import json
import re

import pytest

from ipmj.cli import main
from ipmj.cli.options import DURATION, JOBS, PIXELS, SEED, CliError, output_folder
from ipmj.scenario import Scenario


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
