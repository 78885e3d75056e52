"""The trajectory family (issue 46): the time-optimal plan tracked by a time-varying LQR.

The plans here are the shipped bounds' (margin 0, the whole band: no IPOPT in the suite), planned
once per module; a plan that IPOPT cannot find is made by replacing the bound's computation.
"""

from __future__ import annotations

import numpy as np
import pytest

from ipmj.plant.parameters import TABLE_I
from ipmj.gains.plugins import PluginError, build
from ipmj.trajectory import PlanError, design_tracker, plan
from ipmj.trajectory.plugin import DEFAULTS, R_WEIGHT

#: The gains of the tests: the plan at the limit (no margin), settling in the whole band.
AT_LIMIT = {"margin": 0, "band_tenths": 10}
WEIGHTS = [DEFAULTS["upright"][k] for k in ("q_theta", "q_theta_dot", "q_x", "q_x_dot")]


@pytest.fixture(scope="module")
def balance_plan():
    return plan("balance", "upright", TABLE_I, 20.0, 0.0)


@pytest.fixture(scope="module")
def hanging_plan():
    return plan("position", "hanging", TABLE_I, 20.0, 0.0)


def _controller(task, configuration, gains=AT_LIMIT):
    return build("trajectory", task=task, configuration=configuration, params=TABLE_I, control_period=0.001,
                 gains=gains, force_limit=20.0)


@pytest.mark.parametrize("task, configuration", [("balance", "upright"), ("position", "hanging"),
                                                 ("velocity", "hanging"), ("swingup", "upright")])
def test_the_compiled_tick_is_the_python_tick(task, configuration):
    c = _controller(task, configuration)
    rng = np.random.default_rng(0)
    ticks = c.design.plan.ticks
    # Ticks inside the plan, at its end and on the hold (the ramp and after it).
    for k in [0, 1, ticks // 2, ticks - 1, ticks, ticks + 300, ticks + 5000, *rng.integers(0, 2 * ticks, 40)]:
        state = rng.normal(scale=[0.2, 1.0, 0.3, 0.5])
        t = int(k) * 0.001
        sig_py, sig_c = np.zeros(3), np.zeros(3)
        c.reset()
        f_py = c(t, state, 0.3)
        sig_py[:] = c.signals()
        f_c = c.compiled_step(c.parameters, c.memory.copy(), state, t, 0.3, sig_c)
        assert abs(f_py - f_c) <= 1e-9, (k, f_py, f_c)
        assert np.max(np.abs(sig_py - sig_c)) <= 1e-9
        assert abs(f_py) <= 20.0


@pytest.mark.parametrize("engine", ["native", "python"])
@pytest.mark.parametrize("task, configuration", [("balance", "upright"), ("position", "hanging")])
def test_without_noise_or_margin_the_tracker_follows_the_plan_in_mujoco(task, configuration, engine, balance_plan,
                                                                        hanging_plan):
    from ipmj.runs.scenario import Scenario, run_scenario

    p = balance_plan if configuration == "upright" else hanging_plan
    run = run_scenario(Scenario(controller="trajectory", task=task, configuration=configuration, duration=2.0),
                       gains=AT_LIMIT, engine=engine)
    assert run.status == "completed"
    mj = run.state[:p.ticks + 1]
    assert np.max(np.abs(mj - p.states)) <= 1e-6
    # On the plan the feedback is rounding: the force is the plan's, at the limit where it is.
    assert np.max(np.abs(run.force_applied[:p.ticks] - p.forces)) <= 1e-6
    assert np.max(np.abs(p.forces)) == pytest.approx(20.0, abs=1e-5)


@pytest.mark.parametrize("engine", ["native", "python"])
def test_the_tracker_swings_up_along_the_swingups_plan_in_mujoco(engine):
    # The swing-up's plan passes the angle's wrap point: the tracker takes the angle's error
    # modulo whole turns, so MuJoCo's wrapped angle follows the unwrapped plan.
    from ipmj.bounds import BoundSpec
    from ipmj.bounds.cache import bound
    from ipmj.indices.evaluation import evaluate
    from ipmj.problem.tasks import SWINGUP
    from ipmj.runs.scenario import Scenario, run_scenario

    p = plan("swingup", "upright", TABLE_I, 20.0, 0.0)
    assert p.states[0, 0] == pytest.approx(np.pi) and np.ptp(p.states[:, 0]) > 3.0
    run = run_scenario(Scenario(controller="trajectory", task="swingup", configuration="upright", duration=2.0),
                       gains=AT_LIMIT, engine=engine)
    assert run.status == "completed"
    diff = run.state[:p.ticks + 1] - p.states
    diff[:, 0] = np.angle(np.exp(1j * diff[:, 0]))
    assert np.max(np.abs(diff)) <= 1e-6
    assert np.max(np.abs(run.state[:, 0])) > 3.1  # it started hanging (the angle wrapped on the way)
    swung = evaluate(run, SWINGUP, "swing-up")["indices"]["swingup_time"]
    assert swung == pytest.approx(bound(BoundSpec("swingup", "upright"))["settling_time"], abs=1.5e-3)


def test_the_gains_are_dlqr_s_where_the_plan_is_at_rest(balance_plan):
    import control

    from ipmj.plant.equations import discretise, linearise

    hold_x = 100.0  # the hold's Q is not the tracker's: the terminal cost is the hold's
    d = design_tracker(balance_plan, TABLE_I, WEIGHTS, R_WEIGHT, force_limit=20.0, hold_x=hold_x)
    ad, bd = discretise(linearise(TABLE_I, "upright"), 0.001)
    q_hold = np.diag(np.array(WEIGHTS) * [1, 1, hold_x, hold_x])
    k_ref = np.asarray(control.dlqr(ad, bd, q_hold, R_WEIGHT)[0]).ravel()
    scale = np.max(np.abs(k_ref))
    assert np.max(np.abs(d.hold_gain - k_ref)) <= 1e-9 * scale
    # The plan ends at rest at the goal: its last gains are the stationary one ...
    assert np.max(np.abs(balance_plan.states[-1, [0, 1, 3]])) <= 1e-9
    assert np.max(np.abs(d.gains[-1] - k_ref)) <= 1e-6 * scale
    # ... while on the way, swinging the pendulum, they are not.
    assert np.max(np.abs(d.gains[100] - k_ref)) >= 1e-2 * scale
    assert d.gains.shape == (balance_plan.ticks, 4)


def test_a_plan_ipopt_cannot_find_is_an_error_with_its_reason(monkeypatch):
    from ipmj.bounds import BoundError, cache

    def fail(spec, **_):
        raise BoundError("IPOPT failed from every start: no bound")

    monkeypatch.setattr(cache, "compute", fail)
    with pytest.raises(PlanError, match=r"^no plan for balance upright at 16\.5 N: BoundError: IPOPT failed "
                                        r"from every start: no bound$"):
        plan("balance", "upright", TABLE_I, 20.0, 3.5, band=0.7)
    gains = {"margin": 3, "band_tenths": 7}
    with pytest.raises(PluginError, match=r"PlanError: no plan for balance upright at 17 N: BoundError: IPOPT"):
        _controller("balance", "upright", gains)


def test_a_plant_with_dry_friction_or_a_bad_margin_is_refused_in_one_line():
    with pytest.raises(PlanError, match=r"^cart_coulomb must be 0 to plan .* got 0\.5$"):
        plan("balance", "upright", TABLE_I.replace(cart_coulomb=0.5), 20.0, 0.0)
    with pytest.raises(PluginError, match=r"cart_coulomb must be 0 to plan") as info:
        build("trajectory", task="balance", configuration="upright", params=TABLE_I.replace(cart_coulomb=0.5),
              control_period=0.001, gains={}, force_limit=20.0)
    assert "\n" not in str(info.value)
    with pytest.raises(PlanError, match=r"^margin must be a finite number of newtons >= 0, got -1\.0$"):
        plan("balance", "upright", TABLE_I, 20.0, -1.0)
    with pytest.raises(PlanError, match=r"^margin must be at most 0\.9 of the force limit \(18 N\), got 19\.0$"):
        plan("balance", "upright", TABLE_I, 20.0, 19.0)
    with pytest.raises(PluginError, match=r"the control period must be 0\.001 s, got 0\.002"):
        build("trajectory", task="balance", configuration="upright", params=TABLE_I, control_period=0.002,
              gains={}, force_limit=20.0)


def test_the_controller_declares_its_sample_time_and_plans_are_cached(balance_plan):
    c = _controller("balance", "upright")
    assert c.sample_times() == (0.001,)
    assert c.design.plan is balance_plan  # one plan per plant, task, limit, margin and band


def test_ipmj_run_completes_with_the_defaults_and_refuses_a_plan_in_one_line(tmp_path, capsys):
    import json

    from ipmj.cli import main

    from ipmj.gains.sets import plugin_gains

    # By default its shipped tuned gains (ipmj.gains.sets.BEYOND_PAPER): their plan is shipped too.
    assert main(["run", "--controller", "trajectory", "--task", "balance", "--configuration", "upright",
                 "--duration", "4", "--out", str(tmp_path / "tuned")]) == 0
    out = json.loads(next((tmp_path / "tuned").glob("*.json")).read_text())
    assert out["status"] == "completed" and "tuned gains" in capsys.readouterr().out
    tuned = plugin_gains("trajectory", "upright", "balance")
    assert out["scenario"]["gains"] == "tuned" and tuned["margin"] > 1
    # The tuned margin leaves more to the feedback than the default's, and costs nominal ticks.
    assert 0.448 <= out["measures"]["cart position"]["settling_time"] <= 0.448 * 1.15
    assert main(["run", "--controller", "trajectory", "--task", "balance", "--configuration", "upright",
                 "--gains", "default", "--duration", "4", "--out", str(tmp_path)]) == 0
    out = json.loads(next(tmp_path.glob("*.json")).read_text())
    assert out["status"] == "completed"
    # The default gains' plan is shipped: 1 N of margin costs it ticks, not tenths of a second.
    assert 0.448 <= out["measures"]["cart position"]["settling_time"] <= 0.448 * 1.05
    capsys.readouterr()
    # A limit that leaves the default margin no plan: one line, status 2.
    assert main(["run", "--controller", "trajectory", "--task", "balance", "--configuration", "upright",
                 "--gains", "default", "--force-limit", "0.5", "--out", str(tmp_path / "no")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("ipmj run: error: controller spec 'trajectory': its factory raised PlanError: margin must be "
                   "at most 0.9 of the force limit (0.45 N), got 1.0")


def test_the_report_s_section_divides_each_controller_s_settling_time_by_the_bound():
    from ipmj.experiments.beyond_paper import limit_render

    def entry(ts):
        return {"settled": True, "ours": {"settling_time": ts}}

    seeds = {"k": 3, "fell": 0, "not_settled": 0, "errors": 0, "indices": {"settling_time": {"mean": 0.5}}}
    doc = {"plugin": {"spec": "trajectory", "gains": "default", "comparisons": []}, "tables": {
        "X": {"bound": {"settling_time": 0.448}, "results": {"upright": {
            "tuned": {"controllers": {"hybrid": entry(0.744)}},
            "plugin": {"controllers": {"trajectory": entry(0.456)}}}}},
        "XII": {"bound": {"settling_time": 0.448}, "results": {"upright": {
            "plugin": {"controllers": {"trajectory": {**entry(0.47), "seeds": seeds}}}}}},
        "XI": {"bound": None, "results": {}}}}
    lines = limit_render(doc)
    assert lines[0] == "## Beyond the paper: at the physical limit"
    assert "| X | balance, upright, nominal | 0.448 | 0.744 (1.66x) | — | — | — | 0.456 (1.02x) | 1 |" in lines
    assert "| XII | balance, upright, disturbance | 0.448 | — | — | — | — | 0.500 (1.12x) | 1 |" in lines
    assert lines[-1].endswith("Reached: Table X 1.02x (within 1.05); Table XII 1.12x (within 1.15).")
    assert limit_render({**doc, "plugin": {"spec": "mpc", "gains": "tuned"}}) == []  # no tracker, no section
