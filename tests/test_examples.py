"""The examples (issue 22): each plug-in through ``run`` (its log replays with difference 0),
one ``sweep``, ``tune`` with a small budget whose file ``run`` then reads, and ``reproduce
--quick`` on one table; the pole placement's gain against python-control's, and the sliding
mode's function against its object."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from ipmj.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = {
    "examples.pole_placement:PolePlacement": "PolePlacement",
    "examples.sliding_mode:SlidingMode": "SlidingMode",
    "examples.policy:linear_policy": "linear_policy",
}


@pytest.fixture(autouse=True)
def at_the_root(monkeypatch):
    """The examples import from the repository's root, as the docs run them."""
    monkeypatch.chdir(ROOT)


@pytest.mark.parametrize("configuration", ["upright", "hanging"])
@pytest.mark.parametrize("spec", list(EXAMPLES))
def test_an_example_runs_every_task_and_its_log_replays_exactly(spec, configuration, tmp_path, capsys):
    for task in ("position", "velocity", "balance"):
        out = tmp_path / task
        assert main(["run", "--controller", spec, "--task", task, "--configuration", configuration,
                     "--duration", "3", "--out", str(out)]) == 0
        (result,) = out.glob("*.json")
        data = json.loads(result.read_text())
        assert data["status"] == "completed", (task, data["reason"])
        tracked = next(iter(data["measures"].values()))
        assert tracked["settling_time"] is not None and tracked["settling_time"] < 3.0, (task, tracked)
    (mcap,) = (tmp_path / "velocity").glob("*.mcap")
    capsys.readouterr()
    assert main(["replay", str(mcap), "--controller", spec]) == 0
    assert "largest difference from the logged trajectory: 0\n" in capsys.readouterr().out


def test_the_examples_sweep_beside_a_family(tmp_path):
    out = tmp_path / "sweep"
    assert main(["sweep", "--controller", "lqr", *EXAMPLES, "--task", "balance", "--configuration", "upright",
                 "--axis", "M=0.8:1.2:2", "--duration", "3", "--out", str(out), "--no-progress"]) == 0
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert sorted(r["controller"] for r in rows) == sorted(["lqr", *EXAMPLES] * 2)
    assert all(r["status"] == "completed" and r["held"] == "1" for r in rows), rows
    assert all(r["gains"] == ("tuned" if r["controller"] == "lqr" else "default") for r in rows)
    for spec in EXAMPLES:
        assert (out / f"{spec.replace(':', '-')}.png").is_file()


@pytest.mark.parametrize("spec", list(EXAMPLES))
def test_an_example_tunes_with_a_small_budget_and_runs_the_file(spec, tmp_path, capsys):
    gains_file = tmp_path / "gains.json"
    assert main(["tune", "--controller", spec, "--configurations", "upright", "--tasks", "position",
                 "--budget", "16", "--horizon", "3", "--jobs", "1", "--out", str(gains_file)]) == 0
    data = json.loads(gains_file.read_text())
    tuned = data["gains"][spec]["upright"]["position"]
    record = data["search"][spec]["upright"]["position"]
    assert list(tuned) == record["parameters"] and record["evaluations"] <= 16
    assert record["cost"] <= record["initial_cost"]  # the best of a search includes its start
    out = tmp_path / "run"
    assert main(["run", "--controller", spec, "--configuration", "upright", "--gains", "tuned",
                 "--tuned-gains", str(gains_file), "--duration", "2", "--out", str(out)]) == 0
    (mcap,) = out.glob("*.mcap")
    from ipmj import log

    assert log.read(mcap).metadata["gains"] == tuned


def test_reproduce_quick_table_vi_judges_the_pole_placement_against_the_tuned_controllers(tmp_path, capsys):
    spec = "examples.pole_placement:PolePlacement"
    out = tmp_path / "rep"
    # One process (--jobs 1): the docs' own controller below runs on the workers.
    assert main(["reproduce", "--quick", "--tables", "VI", "--controller", spec, "--out", str(out),
                 "--no-progress", "--jobs", "1"]) == 0
    printed = capsys.readouterr().out
    assert f"{spec} (default gains) against the tuned controllers and the design LQR: " in printed
    report = (out / "REPORT.md").read_text()
    table_vi = report[report.index("## Table VI"):]
    assert f"| default | `{spec}` |" in table_vi  # its row in Table VI
    section = report[report.index(f"## Your controller: `{spec}`"):]
    for rival in ("the tuned hybrid", "the tuned LQR", "the tuned PID", "the design LQR"):
        line = next(x for x in section.splitlines() if x.startswith(f"| {spec} settles faster than {rival} in Table VI"))
        verdict, ratio = line.split(" | ")[1:3]
        assert verdict.strip("*") in ("holds", "does not hold", "inconclusive")
        low, high = (float(v) for v in ratio[ratio.index("[") + 1:ratio.index("]")].split(", "))
        assert low <= float(ratio.split()[0]) <= high  # a ratio with its 95% interval
    doc = json.loads((out / "results.json").read_text())
    assert doc["plugin"]["spec"] == spec and len(doc["plugin"]["comparisons"]) == 8
    assert doc["meta"]["plugin"]["spec"] == spec
    row = doc["tables"]["VI"]["results"]["hanging"]["plugin"]
    assert row["controllers"][spec]["seeds"]["k"] == 3
    logs = [p.name for p in (out / "logs").glob("*PolePlacement*.mcap")]
    assert len(logs) >= 2  # seed 0 of both configurations
    capsys.readouterr()
    assert main(["replay", str(out / "logs" / logs[0]), "--controller", spec]) == 0


@pytest.mark.parametrize("spec, table", [("examples.sliding_mode:SlidingMode", "X"),
                                         ("examples.policy:linear_policy", "V")])
def test_reproduce_quick_adds_the_other_examples_to_one_table(spec, table, tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["reproduce", "--quick", "--tables", table, "--controller", spec, "--out", str(out),
                 "--no-progress", "--logs", "none", "--jobs", "1"]) == 0
    doc = json.loads((out / "results.json").read_text())
    for conf in ("upright", "hanging"):
        entry = doc["tables"][table]["results"][conf]["plugin"]["controllers"][spec]
        assert entry["status"] == "completed", entry
    assert {c["table"] for c in doc["plugin"]["comparisons"]} == {table}
    assert f"## Your controller: `{spec}`" in (out / "REPORT.md").read_text()


def test_the_pole_placement_places_its_poles_and_unit_dc_gain():
    import control

    from examples.pole_placement import POLE_PATTERN, PolePlacement
    from ipmj.plant.equations import linearise
    from ipmj.plant.parameters import TABLE_I

    for configuration in ("upright", "hanging"):
        c = PolePlacement(task="position", configuration=configuration, params=TABLE_I, control_period=0.001,
                          gains={"bandwidth": 5.0})
        lin = linearise(TABLE_I, configuration)
        closed = lin.A - lin.B @ c.K.reshape(1, 4)
        assert np.allclose(np.sort(np.linalg.eigvals(closed).real), np.sort(-5.0 * POLE_PATTERN), rtol=1e-9)
        sys = control.ss(closed, lin.B * c.N, np.eye(4)[2:3], 0)
        assert math.isclose(control.dcgain(sys), 1.0, rel_tol=1e-12)  # equation (11)


def test_the_sliding_mode_object_is_its_step_function():
    from examples.sliding_mode import SlidingMode, sliding_mode_step
    from ipmj.plant.parameters import TABLE_I

    c = SlidingMode(task="velocity", configuration="upright", params=TABLE_I, control_period=0.001, gains={})
    rng = np.random.default_rng(7)
    memory, signals = np.zeros(1), np.zeros(2)
    for k in range(50):
        state = rng.normal(size=4) * 0.1
        u = c(k * 0.001, state, 0.3)
        assert u == sliding_mode_step(c.parameters, memory, state, k * 0.001, 0.3, signals)
        assert c.signals() == tuple(signals)
    assert memory[0] == pytest.approx(50 * 0.3 * 0.001, rel=1e-12)


def test_the_docs_own_controller_runs_as_written(tmp_path, monkeypatch, capsys):
    import re
    import shlex

    section = (ROOT / "docs" / "own-controller.md").read_text()
    (code,) = re.findall(r"^```python\n(.*?)^```", section, flags=re.S | re.M)
    (command,) = re.findall(r"^```sh\n(.*?)^```", section, flags=re.S | re.M)
    class_lines = [x for x in code.splitlines()[code.splitlines().index("class MyLQR:"):] if x.strip()]
    assert len(class_lines) <= 12  # a short class, as the issue asks
    (tmp_path / "my_controller.py").write_text(code)
    monkeypatch.chdir(tmp_path)
    argv = shlex.split(command.strip())
    assert argv[0] == "ipmj" and main(argv[1:]) == 0
    report = (tmp_path / "reproduction" / "REPORT.md").read_text()
    assert "| default | `my_controller:MyLQR` |" in report
    assert "my_controller:MyLQR settles faster than the tuned hybrid in Table VI" in report


def test_a_plugin_s_log_renders_to_a_video(tmp_path, capsys):
    from ipmj.output import render

    ok, why = render.gl_available()
    if not ok:
        pytest.skip(f"no OpenGL backend: {why}")
    out = tmp_path / "run"
    assert main(["run", "--controller", "examples.sliding_mode:SlidingMode", "--duration", "1",
                 "--out", str(out)]) == 0
    (mcap,) = out.glob("*.mcap")
    capsys.readouterr()
    assert main(["video", str(mcap), "-o", str(tmp_path / "run.mp4"), "--fps", "10", "--width", "160",
                 "--height", "120", "--no-antialias"]) == 0
    assert "10 frames, 160x120" in capsys.readouterr().out and (tmp_path / "run.mp4").stat().st_size > 0
