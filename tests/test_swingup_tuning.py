"""The swing-up tuned (issue 47, item 4): its tuning cost, ``ipmj tune --tasks swingup``, and the
shipped tuned gains of the energy controller, its default in ``ipmj run --task swingup``."""

import json
import math

import numpy as np
import pytest

from ipmj import log
from ipmj.cli import main
from ipmj.indices.evaluation import evaluate
from ipmj.gains.sets import SHARED_GAINS, SWINGUP_TUNED, default_gain_set, plugin_gains
from ipmj.plant.parameters import TABLE_I
from ipmj.problem.tasks import SWINGUP
from ipmj.runs.scenario import Scenario, run_scenario
from ipmj.swingup.plugin import DEFAULTS, TUNABLE
from ipmj.tuning import INFEASIBLE, ITAE_WEIGHT, NOISE_SEEDS, NOT_SETTLED_PENALTY, run_cost, tuning_runs
from ipmj.tuning.cost import TRACK_MARGIN, horizon_for
from ipmj.tuning.problems import problem

HORIZON = horizon_for("swingup", "upright")


def _run(gains, *, duration=HORIZON, condition="nominal", seed=0):
    return run_scenario(Scenario(controller="energy", task="swingup", configuration="upright", condition=condition,
                                 seed=seed, gains="default", duration=duration), gains={**DEFAULTS, **gains})


def _energy_itae(run) -> float:
    """The time-weighted integral of |E - E_up| over 2 m g l (Table I: the nominal run's plant),
    trapezoidal, computed here from the recorded state."""
    p = TABLE_I
    theta, theta_dot = run.state[:, 0], run.state[:, 1]
    error = 0.5 * p.pendulum_inertia * theta_dot**2 + p.m * p.g * p.l * (np.cos(theta) - 1.0)
    f = (run.time - run.time[0]) * np.abs(error)
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(run.time))) / (2 * p.m * p.g * p.l)


def test_a_swing_up_costs_its_swing_up_time_plus_the_energy_term():
    run = _run({})
    cost, info = run_cost(run, "swingup")
    swung = evaluate(run, SWINGUP, "swing-up")["indices"]["swingup_time"]
    assert run.status == "completed" and swung is not None and swung < HORIZON
    assert info["swingup_time"] == swung
    assert cost == pytest.approx(swung + ITAE_WEIGHT * _energy_itae(run), rel=1e-9)
    assert 0 < _energy_itae(run) < swung  # the swing-up time weighs most


def test_not_swung_up_costs_the_horizon_and_the_penalty_and_off_or_near_the_track_end_is_infeasible():
    weak = _run({"k_energy": 1.0, "accel_limit": 0.5})  # too weak a pump to reach the top in the horizon
    cost, info = run_cost(weak, "swingup")
    assert weak.status == "completed" and info["swingup_time"] is None
    assert cost == pytest.approx(HORIZON + NOT_SETTLED_PENALTY + ITAE_WEIGHT * _energy_itae(weak), rel=1e-9)
    loose = _run({"k_x": 0.1, "k_v": 0.05})  # the track term all but off: the cart runs off the track
    cost, info = run_cost(loose, "swingup")
    assert loose.status == "fell" and "track" in loose.reason and info["status"] == "fell"
    assert cost == pytest.approx(INFEASIBLE + HORIZON - loose.end_time)
    # A harder pump keeps the cart on the track, but comes within the margin of its end: in
    # the tuning cost that is as if it had left the track there.
    edge = (1 - TRACK_MARGIN) * SWINGUP.track_limit
    close = _run({"accel_limit": 8.3})
    x = np.abs(close.state[:, 2])
    assert close.status == "completed" and edge < x.max() < SWINGUP.track_limit
    cost, info = run_cost(close, "swingup")
    entered = float(close.time[np.argmax(x > edge)])
    assert info["status"] == "fell" and info["end_time"] == entered and "0.36 m" in info["reason"]
    assert cost == pytest.approx(INFEASIBLE + HORIZON - entered)


def test_the_swing_up_is_tuned_upright_under_the_balance_conditions_on_the_energy_parameters():
    runs = tuning_runs("energy", "upright", "swingup")
    assert [(s.condition, s.seed) for s, _ in runs] == [("nominal", 0), *(("disturbance", k) for k in NOISE_SEEDS),
                                                        ("mass_length_variation", 0)]
    assert {s.horizon for s, _ in runs} == {HORIZON} and HORIZON < SWINGUP.duration
    assert problem("energy", "upright", "swingup").names == [t.name for t in TUNABLE]
    with pytest.raises(ValueError, match=r"^configuration must be 'upright' for the task 'swingup'.*got 'hanging'$"):
        horizon_for("swingup", "hanging")
    with pytest.raises(ValueError, match=r"must be a plug-in spec .* got 'lqr'$"):
        problem("lqr", "upright", "swingup")


def test_tune_takes_the_swing_up_and_refuses_it_hanging_or_for_a_family_in_one_line(tmp_path, capsys):
    out = tmp_path / "gains.json"
    assert main(["tune", "--controllers", "energy", "--configurations", "upright", "--tasks", "swingup",
                 "--budget", "10", "--restarts", "2", "--horizon", "3", "--jobs", "1", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    record = data["search"]["energy"]["upright"]["swingup"]
    assert record["parameters"] == [t.name for t in TUNABLE] and record["horizon_s"] == 3.0
    assert set(record["indices"]) == {"nominal", "mass_length_variation"} | {f"disturbance/seed {s}"
                                                                               for s in NOISE_SEEDS}
    assert set(data["gains"]["energy"]["upright"]["swingup"]) == set(DEFAULTS)
    assert data["cost"]["conditions"]["swingup"] == ["nominal", "disturbance", "mass_length_variation"]
    capsys.readouterr()
    for argv, line in (
            (["--controllers", "energy", "--configurations", "hanging"],
             "ipmj tune: error: --configurations hanging: the task swingup is tuned upright only (it ends upright: "
             "its angle is the upright one); use --configurations upright with --tasks swingup\n"),
            (["--controllers", "energy", "lqr", "--configurations", "upright"],
             "ipmj tune: error: --controllers lqr: the task swingup is beyond the paper, whose families do not run "
             "it; name its own controller (--controllers energy, or energy-FAMILY)\n")):
        assert main(["tune", *argv, "--tasks", "swingup", "--out", str(tmp_path / "never.json")]) == 2
        assert capsys.readouterr().err == line
    assert not (tmp_path / "never.json").exists()


def _swing_up_time(tmp_path, capsys, *extra):
    """``ipmj run --task swingup --controller energy *extra``: its gain set, logged gains and swing-up time."""
    folder = tmp_path / "-".join(extra or ("plain",))
    assert main(["run", "--task", "swingup", "--controller", "energy", *extra, "--out", str(folder)]) == 0
    capsys.readouterr()
    (result,) = [json.loads(p.read_text()) for p in folder.glob("*.json")]
    (mcap,) = folder.glob("*.mcap")
    assert result["status"] == "completed"
    return result["scenario"]["gains"], log.read(mcap).metadata["gains"], \
        result["measures"]["swing-up"]["swingup_time"]


def test_ipmj_run_swings_up_with_the_shipped_tuned_gains_faster_than_the_defaults(tmp_path, capsys):
    assert SWINGUP_TUNED == ("energy",) and default_gain_set("energy", task="swingup", configuration="upright") \
        == "tuned"
    shipped = plugin_gains("energy", "upright", "swingup")
    assert set(shipped) == set(DEFAULTS) and shipped != DEFAULTS
    gain_set, logged, tuned = _swing_up_time(tmp_path, capsys)
    assert gain_set == "tuned" and logged == shipped
    gain_set, logged, untuned = _swing_up_time(tmp_path, capsys, "--gains", "default")
    assert gain_set == "default" and logged == {}
    assert tuned is not None and untuned is not None and tuned < untuned
    # Under the paper's noise too, on both engines.
    for engine in ("native", "python"):
        _, _, noisy = _swing_up_time(tmp_path, capsys, "--condition", "disturbance", "--seed", "1",
                                     "--engine", engine)
        assert noisy is not None and math.isfinite(noisy) and noisy < SWINGUP.duration


def test_every_catch_pumps_with_the_energy_controllers_tuned_gains():
    # One pump law with one set of parameters, whatever catches: energy-FAMILY shares energy's
    # tuned gains (its catch keeps its own tuned upright-balance gains), and swings up sooner.
    shipped = plugin_gains("energy", "upright", "swingup")
    assert set(SHARED_GAINS) == {f"energy-{c}" for c in ("pid", "mrac", "fuzzy", "mpc")}
    for spec in SHARED_GAINS:
        assert plugin_gains(spec, "upright", "swingup") == shipped
        assert default_gain_set(spec, task="swingup", configuration="upright") == "tuned"
    # The hybrid catch keeps the defaults (ipmj.gains.records.SHARED_GAINS says why).
    assert default_gain_set("energy-hybrid", task="swingup", configuration="upright") == "default"
    times = {}
    for gains in ("tuned", "default"):
        run = run_scenario(Scenario(controller="energy-pid", task="swingup", configuration="upright", gains=gains))
        times[gains] = evaluate(run, SWINGUP, "swing-up")["indices"]["swingup_time"]
    assert times["tuned"] is not None and times["default"] is not None and times["tuned"] < times["default"]
