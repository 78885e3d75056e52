"""``--band B`` (issue 41's second feature): the settling band, a job setting.

The band only changes how runs are judged, so it is no part of a run's name: it travels as one
value, ``ipmj.settings.JobSettings``, set by the command for the whole job and handed by the
backends to every worker. The default is the paper's 2%, unchanged.
"""

from __future__ import annotations

import json

import pytest

from ipmj import settings
from ipmj.cli import main
from ipmj.indices.evaluation import evaluate
from ipmj.runs.scenario import Scenario, run_scenario


def _settling(run, s):
    return evaluate(run, s.task_value, "cart position")["indices"]["settling_time"]


def test_a_wider_band_settles_sooner_and_the_run_is_the_same():
    s = Scenario("lqr", "position", configuration="hanging", duration=8.0)
    run = run_scenario(s)
    narrow = _settling(run, s)
    with settings.use(settings.JobSettings(band=0.1)):
        assert s.task_value.band == 0.1 and s.key == Scenario("lqr", "position", configuration="hanging",
                                                             duration=8.0).key
        wide = _settling(run_scenario(s), s)
    assert wide < narrow and s.task_value.band == settings.SETTLING_BAND


def test_the_band_reaches_the_workers_of_a_pool():
    from ipmj.runs.backends import map_batches

    with settings.use(settings.JobSettings(band=0.25)):
        got = list(map_batches(_band_here, [0, 1], jobs=2))
    assert got == [0.25, 0.25]


def _band_here(_):
    return settings.current().band


def test_band_from_each_command(tmp_path, capsys):
    assert main(["run", "--controller", "lqr", "--task", "position", "--configuration", "hanging", "--duration", "8",
                 "--band", "0.1", "--out", str(tmp_path)]) == 0
    [result] = tmp_path.glob("*.json")
    data = json.loads(result.read_text())
    assert data["band"] == 0.1 and "band" not in data["scenario"]
    from ipmj.cli.command import build_parser

    parser = build_parser()
    for command in (["run"], ["tune"], ["bound", "--task", "position"], ["sweep", "--axis", "M=1:2:2", "--controller", "lqr", "--out", "x"],
                    ["reproduce"]):
        assert parser.parse_args([*command, "--band", "0.05"]).band == 0.05, command
    assert settings.current() == settings.JobSettings()  # the command's block ended


def test_the_sweep_records_its_band_in_its_definition_a_resume_compares(tmp_path):
    from ipmj.sweep.grid import Axis, Grid

    g = Grid(("lqr",), "position", "hanging", "nominal", "tuned", 1, 4.0, 20.0, (Axis("M", 1.0, 1.4, 2),), band=0.05)
    assert g.definition()["band"] == 0.05
    assert "band" not in Grid(("lqr",), "position", "hanging", "nominal", "tuned", 1, 4.0, 20.0,
                              (Axis("M", 1.0, 1.4, 2),)).definition()


def test_a_bad_band_is_refused_naming_it():
    for bad in (0.0, 0.6, -0.1, "2%", True):
        with pytest.raises(ValueError, match="band must be a fraction"):
            settings.JobSettings(band=bad)
    with pytest.raises(SystemExit):
        main(["run", "--band", "0"])


def test_the_bound_takes_the_band(tmp_path):
    from ipmj.bounds import BoundSpec

    wide = BoundSpec("position", "upright", force_limit=20.0, band=0.1)
    assert wide.key()["band"] == 0.1 and wide.band_width == pytest.approx(5 * BoundSpec("position", "upright",
                                                                                        force_limit=20.0).band_width)
