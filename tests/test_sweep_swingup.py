"""``ipmj sweep --task swingup`` (issue 47): a cell holds when it swung up, a cell that leaves the
track is ``fell`` with the reason, the swing-up's own columns, and the upright configuration only."""

from __future__ import annotations

import csv

import pytest

from ipmj.cli import main
from ipmj.indices.evaluation import evaluate
from ipmj.problem.tasks import SWINGUP
from ipmj.runs.scenario import Scenario, run_scenario
from ipmj.sweep.results import SWINGUP_INDICES, index_columns

#: Table I's cart, the nominal pendulum and one twice as long (2 runs of 10 s, about a second).
COMMAND = ["sweep", "--task", "swingup", "--controller", "energy", "--configuration", "upright",
           "--axis", "M=1.2:1.2:1", "--axis", "l=0.36:0.72:2", "--no-progress", "--jobs", "1"]


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep_swingup") / "out"
    assert main([*COMMAND, "--out", str(out)]) == 0
    with open(out / "results.csv", newline="") as f:
        return out, list(csv.DictReader(f))


def test_the_swing_up_columns_are_its_own_indices():
    columns = [c for c, _, _ in index_columns("swingup")]
    assert columns[:len(SWINGUP_INDICES)] == list(SWINGUP_INDICES) and columns[0] == "swingup_time"
    assert {"peak_force", "control_effort"} <= set(columns)


def test_a_cell_holds_when_it_swung_up_and_its_row_is_the_run_s(swept):
    _, rows = swept
    assert len(rows) == 2
    for row in rows:
        s = Scenario(controller="energy", task="swingup", configuration="upright", gains=row["gains"],
                     seed=int(row["seed"]), force_limit=20.0)
        run = run_scenario(s, params={"M": float(row["M"]), "l": float(row["l"])})
        assert row["status"] == run.status and row["reason"] == (run.reason or "")
        ix = evaluate(run, SWINGUP, "swing-up")["indices"]
        if ix is None:  # it did not complete: no index, not held
            assert row["swingup_time"] == "" and row["held"] == "0"
        else:
            expected = ix["swingup_time"]
            assert row["swingup_time"] == ("" if expected is None else repr(expected))
            assert float(row["peak_travel"]) == ix["peak_travel"]
            assert row["held"] == ("1" if expected is not None else "0")
        if row["status"] == "fell":  # leaving the track is a fall, and the reason says so
            assert "track limit" in row["reason"]


def test_the_maps_and_the_summary_speak_of_swinging_up(swept):
    out, rows = swept
    summary = (out / "SUMMARY.md").read_text()
    assert "Task swingup" in summary and "swung up" in summary and "did not leave the track" in summary
    held = sum(r["held"] == "1" for r in rows)
    assert f"- {held} of {len(rows)} runs held" in summary
    assert (out / "energy.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_swing_up_is_upright_only(tmp_path, capsys):
    assert main([*COMMAND[:6], "hanging", *COMMAND[7:], "--out", str(tmp_path / "no")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert "configuration must be 'upright'" in err and "'swingup'" in err and "got 'hanging'" in err
    assert not (tmp_path / "no" / "results.csv").exists()
