"""`ipmj replay`: a logged run re-simulated from its attachment and metadata (issue 6, 3)."""

import pytest

from ipmj.cli import main


@pytest.mark.parametrize("condition", ["mass_length_variation", "disturbance"])
def test_replay_reports_zero_difference(condition, tmp_path, capsys):
    assert main(["run", "--controller", "hybrid", "--gains", "paper", "--task", "balance",
                 "--condition", condition, "--configuration", "hanging", "--duration", "2",
                 "--out", str(tmp_path)]) == 0
    (log_file,) = tmp_path.glob("*.mcap")
    capsys.readouterr()
    assert main(["replay", str(log_file)]) == 0
    out = capsys.readouterr().out
    assert "largest difference from the logged trajectory: 0\n" in out


def test_replay_of_a_missing_file_is_a_one_line_error(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "nope.mcap")]) == 2
    assert "ipmj replay: error:" in capsys.readouterr().err
