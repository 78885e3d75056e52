"""Your rig (issue 35): ``ipmj excite``, ``ipmj identify`` and ``--plant FILE``.

The reference is the plant the data came from: MuJoCo runs of the excitation on plants other
than Table I, seen through sensor noise, quantisation and a 1-tick delay. The estimates must
lie within the issue's tolerances of the true values, and each true value inside its 95%
interval (an interval whose level is a promise: this test checks it on these seeds).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math

import numpy as np
import pytest

from ipmj.cli import main
from ipmj.identification import IdentificationError, identify, read_recording
from ipmj.identification.excitation import multisine, simulate
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.sensors import SensorModel

#: Two rigs unlike Table I (heavier and lighter, longer and shorter, with friction).
RIGS = {
    "heavy": {"M": 1.5, "m": 0.25, "l": 0.42, "cart_damping": 0.8, "pivot_damping": 0.004, "cart_coulomb": 0.6},
    "light": {"M": 0.9, "m": 0.15, "l": 0.30, "cart_damping": 0.3, "pivot_damping": 0.002, "cart_coulomb": 0.3},
}
#: The sensors: noise and resolution on the angle (rad) and the cart (m), one tick of delay.
NOISE, QUANTIZATION, DELAY = "1e-3,0,1e-4,0", "0.0015,0,1e-5,0", "0.001"
#: The issue's tolerances, relative.
TOLERANCE = {"M": 0.02, "m": 0.02, "l": 0.02, "cart_damping": 0.10, "cart_coulomb": 0.10}


def _check(values: dict, intervals: dict, truth: dict) -> None:
    for name, true in truth.items():
        if name in TOLERANCE:
            assert abs(values[name] / true - 1) <= TOLERANCE[name], (name, values[name], true)
        lo, hi = intervals[name]
        assert lo <= true <= hi, (name, true, lo, hi)


@pytest.fixture(scope="module")
def heavy_log(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rig")
    (folder / "true.json").write_text(json.dumps({"name": "heavy rig", "params": RIGS["heavy"]}))
    assert main(["excite", "--configuration", "hanging", "--duration", "20", "--out", str(folder / "excite.csv"),
                 "--simulate", str(folder / "run.mcap"), "--plant", str(folder / "true.json"),
                 "--sensor-noise", NOISE, "--quantization", QUANTIZATION, "--delay", DELAY]) == 0
    return folder


def test_ipmj_identify_recovers_a_rig_from_the_log_of_its_excitation(heavy_log, capsys):
    plant = heavy_log / "plant.json"
    assert main(["identify", str(heavy_log / "run.mcap"), "--configuration", "hanging", "--out", str(plant)]) == 0
    doc = json.loads(plant.read_text())
    _check(doc["params"], doc["intervals"], RIGS["heavy"])
    assert doc["delay_samples"] == 1 and doc["data"]["samples"] == 20000 and len(doc["data"]["sha256"]) == 64
    assert max(doc["fit"]["nrmse_held_back"].values()) < 0.05  # it predicts what it was not fitted to
    assert doc["command"].startswith("ipmj identify ") and (heavy_log / "plant.png").read_bytes()[:4] == b"\x89PNG"
    out = capsys.readouterr().out
    assert "M = 1.5" in out and "95% [" in out


def test_a_second_rig_from_a_csv_with_its_own_column_names_and_degrees(tmp_path):
    truth = RIGS["light"]
    forces = multisine(20.0, seed=3)
    run = simulate(forces, params=TABLE_I.replace(**truth),
                   sensors=SensorModel((1e-3, 0, 1e-4, 0), (0.0015, 0, 1e-5, 0), 1), seed=4)
    s = run.measured_state
    path = tmp_path / "rig.csv"
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", "cart", "angle_deg", "u"])
        for t, x, th, u in zip(run.time, s[:, 2], s[:, 0], run.force_applied):
            w.writerow([repr(float(t)), repr(float(x)), repr(math.degrees(th)), repr(float(u))])
    plant = tmp_path / "plant.json"
    assert main(["identify", str(path), "--configuration", "hanging", "--out", str(plant), "--degrees",
                 "--columns", "t=time,x=cart,theta=angle_deg,force=u"]) == 0
    doc = json.loads(plant.read_text())
    _check(doc["params"], doc["intervals"], truth)
    # A known mass held: the others are identified around it.
    rec = read_recording(path, configuration="hanging", columns={"t": "time", "x": "cart", "theta": "angle_deg",
                                                                   "force": "u"}, degrees=True)
    held = identify(rec, fixed={"M": 0.9}, on_plant=False)  # the analytic fit: the MuJoCo step is tested above
    assert held.values["M"] == 0.9 and held.intervals["M"] == (0.9, 0.9) and abs(held.values["l"] / 0.3 - 1) < 0.02


def test_ipmj_run_and_reproduce_run_on_the_identified_plant_and_name_it(heavy_log, tmp_path, capsys):
    plant = heavy_log / "true.json"
    assert main(["run", "--controller", "lqr", "--task", "position", "--configuration", "hanging",
                 "--plant", str(plant), "--duration", "2", "--out", str(tmp_path / "runs")]) == 0
    assert "plant: heavy rig" in capsys.readouterr().out
    (result,) = (tmp_path / "runs").glob("*.json")
    data = json.loads(result.read_text())
    assert data["plant_file"]["name"] == "heavy rig" and data["plant_file"]["contents"]["params"]["M"] == 1.5
    from ipmj.log.reader import read

    run = read(next((tmp_path / "runs").glob("*.mcap")))
    assert run.metadata["plant_file"]["contents"]["name"] == "heavy rig" and run.metadata["plant_params"]["M"] == 1.5
    out = tmp_path / "repro"
    assert main(["reproduce", "--quick", "--plant", str(plant), "--tables", "IV", "--jobs", "1", "--logs", "none",
                 "--no-progress", "--out", str(out)]) == 0
    report = (out / "REPORT.md").read_text()
    assert report.splitlines()[0].endswith("on the plant heavy rig") and "M = 1.5 kg" in report
    doc = json.loads((out / "results.json").read_text())
    assert doc["meta"]["plant"]["name"] == "heavy rig" and "cart_coulomb must be 0" in doc["tables"]["IV"]["bound"]["none"]


def test_ipmj_sweep_centres_its_axes_on_the_plant_file(heavy_log, tmp_path):
    # The axes vary the file's plant: the cell at the file's own M is the run on the file's
    # plant (its friction included), and the file is part of the grid (a resume elsewhere is refused).
    from ipmj.runs.scenario import Scenario, run_scenario
    from ipmj.sweep.results import read_rows

    plant, out = heavy_log / "true.json", tmp_path / "sweep"
    argv = ["sweep", "--controller", "lqr", "--task", "position", "--configuration", "hanging", "--axis",
            "M=1.5:2.5:2", "--duration", "1.5", "--jobs", "1", "--no-progress", "--out", str(out)]
    assert main([*argv, "--plant", str(plant)]) == 0
    assert json.loads((out / "sweep.json").read_text())["plant"]["l"] == 0.42
    row = next(r for r in read_rows(out / "results.csv") if float(r["M"]) == 1.5)
    rig = RIGS["heavy"]
    s = Scenario(controller="lqr", task="position", configuration="hanging", duration=1.5, seed=int(row["seed"]),
                 **{k: rig[k] for k in ("cart_damping", "pivot_damping", "cart_coulomb")})
    run = run_scenario(s, params={"M": 1.5, "m": rig["m"], "l": rig["l"], "g": TABLE_I.g,
                                  "bob_inertia": TABLE_I.bob_inertia})
    assert float(row["end_time"]) == run.end_time and row["status"] == run.status
    from ipmj.indices.evaluation import evaluate
    from ipmj.problem.tasks import task

    indices = evaluate(run, task("position"), "cart position")["indices"]
    assert float(row["control_effort"]) == pytest.approx(indices["control_effort"], rel=1e-12)
    # Table I at the same M is another plant: the file's m, l and friction made this row.
    table_i = run_scenario(Scenario(controller="lqr", task="position", configuration="hanging", duration=1.5,
                                    seed=int(row["seed"])), params={"M": 1.5})
    other = evaluate(table_i, task("position"), "cart position")["indices"]["control_effort"]
    assert abs(other / float(row["control_effort"]) - 1) > 1e-3
    assert main(argv) == 2  # the same folder without the plant: another grid


def _csv(path, t, x, theta, force):
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "x", "theta", "force"])
        w.writerows(zip(t, x, theta, force))
    return path


def test_an_uninformative_recording_is_refused_naming_what_cannot_be_separated(tmp_path):
    t = 1e-3 * np.arange(5000)
    force = np.sin(2 * np.pi * t)
    still = _csv(tmp_path / "still.csv", t, np.sin(t), np.zeros_like(t), force)  # the pendulum at rest
    with pytest.raises(IdentificationError, match="cannot separate m and l .*the pendulum never moved"):
        identify(read_recording(still, configuration="hanging"))
    parked = _csv(tmp_path / "parked.csv", t, np.zeros_like(t), 0.1 * np.sin(5 * t), force)  # the cart never moved
    with pytest.raises(IdentificationError, match="cannot separate M, cart_damping and cart_coulomb"):
        identify(read_recording(parked, configuration="hanging"))


@pytest.mark.parametrize("rows, extra, message", [
    ("t,x,angle,force\n", [], "missing column theta (column 'theta')"),
    ("t,x,theta,force\n0,0,0,0\n0,0,0,0\n", [], "time does not increase"),
    ("t,x,theta,force\n0,0,nan,0\n0.001,0,0,0\n", [], "theta is not finite at sample 0"),
    ("t,x,theta,force\n0,0,0,0\n0.001,0,0,0\n", [], "too few"),
    ("t,x,theta,force\n0,0,0,0\n", ["--fix", "mass=1"], "--fix takes NAME=VALUE with NAME one of"),
])
def test_bad_input_gets_one_line_and_status_2(rows, extra, message, tmp_path, capsys):
    data = tmp_path / "data.csv"
    data.write_text(rows if "not increase" not in message else rows + "".join(
        f"{0.001 * k},0,0,0\n" for k in range(1, 3000)))
    if "not finite" in message:
        data.write_text(rows + "".join(f"{0.001 * k},0,0,0\n" for k in range(2, 3000)))
    assert main(["identify", str(data), "--configuration", "hanging", "--out", str(tmp_path / "p.json"), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_ipmj_tune_and_the_environments_take_the_plant_file(heavy_log, tmp_path):
    plant = heavy_log / "true.json"
    argv = ["tune", "--controllers", "pid", "--configurations", "hanging", "--tasks", "velocity", "--budget", "30",
            "--horizon", "1", "--jobs", "1"]
    assert main([*argv, "--plant", str(plant), "--out", str(tmp_path / "on_rig.json")]) == 0
    assert main([*argv, "--out", str(tmp_path / "on_table_i.json")]) == 0
    on_rig = json.loads((tmp_path / "on_rig.json").read_text())
    on_table_i = json.loads((tmp_path / "on_table_i.json").read_text())
    assert on_rig["plant"]["name"] == "heavy rig" and "plant" not in on_table_i
    # The same seeded search on another plant: other costs from its first evaluation on.
    assert on_rig["search"]["pid"]["hanging"]["velocity"]["initial_cost"] != \
        on_table_i["search"]["pid"]["hanging"]["velocity"]["initial_cost"]
    import gymnasium

    import ipmj.envs  # noqa: F401  (registers the environments)
    from ipmj.envs.core import EnvOptions

    env = gymnasium.make("ipmj/CartPoleBalance-v0", configuration="hanging", task="position", plant=str(plant))
    env.reset(seed=0)
    env.step(np.array([0.5], dtype=np.float32))
    env.close()
    params = EnvOptions(plant=str(plant), cart_damping=0.1).plant_params("mass_variation")
    assert (params.m, params.l, params.cart_damping, params.cart_coulomb) == (0.25, 0.42, 0.1, 0.6)
    assert params.M == pytest.approx(1.5 * 1.2)  # the condition's variation on the rig's cart
    with pytest.raises(ValueError, match="cannot read plant file"):
        EnvOptions(plant=str(tmp_path / "missing.json"))


# --- any rate, and no silent failure (issue 44, item 6) -----------------------------------------

def _recording_at(rate: int, *, seconds: float = 20.0, seed: int = 3, rig: dict | None = None):
    """The heavy rig recorded at ``rate`` Hz: its MuJoCo plant stepped at 1 kHz under a force
    held over each recorded sample, sampled at the recording's period through the sensors' noise."""
    from ipmj.identification.recording import Recording

    k = 1000 // rate
    u = multisine(seconds, seed=seed)[::k]
    sensors = SensorModel((1e-3, 0, 1e-4, 0), (0.0015, 0, 1e-5, 0), 0)
    run = simulate(np.repeat(u, k), params=TABLE_I.replace(**(rig or RIGS["heavy"])), configuration="hanging",
                   sensors=sensors, seed=1)
    s = run.measured_state[::k][:len(u)]
    return Recording(t=np.arange(len(u)) * k * 1e-3, x=s[:, 2].copy(), theta=s[:, 0].copy(), force=u.copy(),
                     configuration="hanging", source="memory", sha256="")


def test_a_500_hz_recording_is_identified_at_its_own_period():
    # The plant is stepped twice per sample with the force held (ipmj.identification.plant_fit):
    # stepping once per sample, as before, gave M 0.012 kg for 0.95 on such data. The intervals'
    # coverage is issue 44's item 4; here the estimates.
    from ipmj.identification.plant_fit import steps_per_sample

    assert steps_per_sample(0.002) == (2, 0.001) and steps_per_sample(0.01) == (10, 0.001)
    assert steps_per_sample(0.0005) == (1, 0.0005)
    found = identify(_recording_at(500, seconds=10.0))
    for name, true in RIGS["heavy"].items():
        if name in TOLERANCE:
            assert abs(found.values[name] / true - 1) <= TOLERANCE[name], (name, found.values[name], true)
    assert max(found.fit["nrmse_held_back"].values()) < 0.02 and found.fit["converged"]


@pytest.fixture(scope="module")
def short_500():
    """An 8 s recording at 500 Hz and what identify finds in it (shared: one fit)."""
    rec = _recording_at(500, seconds=8.0)
    return rec, identify(rec)


def test_a_rate_outside_the_range_is_refused_and_a_poor_fit_is_named(short_500):
    from ipmj.identification.estimate import fit_problems
    from ipmj.identification.recording import Recording

    rec, found = short_500
    slow = Recording(t=rec.t * 20, x=rec.x, theta=rec.theta, force=rec.force, configuration="hanging",
                     source="memory", sha256="")
    with pytest.raises(IdentificationError, match="rate is 25 Hz: ipmj identifies recordings from 100 Hz to 2000 Hz"):
        identify(slow)
    poor = dataclasses.replace(found, fit={**found.fit, "nrmse_held_back": {"x": 0.27, "theta": 0.96}})
    assert fit_problems(found) == [] and fit_problems(poor) == [
        "the model does not predict the held-back part: normalised RMS error x 0.27, theta 0.96 (above 0.1)"]
    assert "interval_note" in found.fit  # 5 blocks of fitted data for 6 parameters
    stuck = dataclasses.replace(found, fit={**found.fit, "converged": False, "solver": "max_nfev"})
    assert fit_problems(stuck)[0].startswith("the fit on the MuJoCo plant did not converge")


def test_a_poor_fit_writes_no_plant_file_unless_asked(short_500, tmp_path, monkeypatch, capsys):
    import ipmj.identification as identification
    import ipmj.identification.estimate as estimate

    rec, found = short_500
    path = tmp_path / "rig.csv"
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "x", "theta", "force"])
        for row in zip(rec.t, rec.x, rec.theta, rec.force):
            w.writerow([repr(float(v)) for v in row])
    plant = tmp_path / "plant.json"
    monkeypatch.setattr(identification, "identify", lambda *a, **k: found)  # the fit is the fixture's
    monkeypatch.setattr(estimate, "POOR_FIT", 1e-9)  # every fit is poor against this bar
    argv = ["identify", str(path), "--configuration", "hanging", "--out", str(plant)]
    assert main(argv) == 2 and not plant.exists()
    err = capsys.readouterr().err
    assert "the model does not predict the held-back part" in err and "--write-anyway" in err
    assert len(err.strip().splitlines()) == 2  # the progress line, and the one line of the refusal
    assert main([*argv, "--write-anyway"]) == 0 and plant.exists()
    assert "note: the model does not predict" in capsys.readouterr().err


def test_a_rig_without_dry_friction_gets_a_one_sided_interval_at_zero():
    # Issue 44, item 3: a friction whose best value is 0 is an answer, with the interval [0, high].
    rig = {**RIGS["heavy"], "cart_coulomb": 0.0}
    found = identify(_recording_at(500, seconds=8.0, rig=rig))
    lo, hi = found.intervals["cart_coulomb"]
    assert lo == 0.0 < hi < 0.05 and found.values["cart_coulomb"] < 0.01
    for name in ("M", "m", "l"):
        assert abs(found.values[name] / rig[name] - 1) <= TOLERANCE[name]
