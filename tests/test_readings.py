"""Readings of the paper (issue 14, item 5): named, plumbed through the scenario, proved.

The stability statements of the ``table2-velocity-loop`` reading are checked three ways: the
low-frequency Routh condition the issue quotes, the eigenvalues of the linearised hanging loop
(``ipmj.experiments.readings_section.cart_loop_matrix``) against python-control's own interconnection,
and a MuJoCo run.
"""

from __future__ import annotations

import dataclasses
import json

import control
import numpy as np
import pytest
import scipy.linalg

from ipmj.paper import printed as paper
from ipmj.gains.build import build_controller
from ipmj.controllers.hybrid import HybridLoop
from ipmj.controllers.mrac import AdaptivePID
from ipmj.controllers.pid import DERIVATIVE_FILTER_TIME
from ipmj.plant.equations import linearise
from ipmj.indices.evaluation import evaluate
from ipmj.experiments import readings_section as rx
from ipmj.experiments.tables import TABLES
from ipmj.gains.sets import PIDGains, paper_gain_set, resolve
from ipmj.plant.parameters import TABLE_I
from ipmj.paper.readings import DEFAULT_READING, READINGS, check_reading, reading
from ipmj.problem.tasks import task
from ipmj.runs.scenario import Scenario, replay, run_scenario

VELOCITY_LOOP, UNNORMALISED = "table2-velocity-loop", "mit-unnormalised"
POSITION, VELOCITY = paper.PID_TABLE_II["position"], paper.PID_TABLE_II["velocity"]
MASS = TABLE_I.M + TABLE_I.m  # kg, cart and bob


def _adaptive_parts(controller) -> list[AdaptivePID]:
    out = []
    for loop, _, _ in controller.loops:
        if isinstance(loop, HybridLoop):
            out.append(loop.adaptive)
        elif isinstance(loop, AdaptivePID):
            out.append(loop)
    return out


# --- the registry ------------------------------------------------------------------------------


def test_the_default_comes_first_and_each_other_reading_changes_one_thing():
    assert list(READINGS) == [DEFAULT_READING, VELOCITY_LOOP, UNNORMALISED]
    d = reading(DEFAULT_READING)
    assert (d.velocity_loop, d.normalised_mit_rule, d.gains) == (False, True, ())
    changed = {n: (r.velocity_loop != d.velocity_loop) + (r.normalised_mit_rule != d.normalised_mit_rule)
               for n, r in READINGS.items()}
    assert changed == {DEFAULT_READING: 0, VELOCITY_LOOP: 1, UNNORMALISED: 1}
    assert reading(VELOCITY_LOOP).tables == ("IV", "VI", "VIII")  # the VI.A position tables
    assert set(reading(UNNORMALISED).tables) == set(TABLES)     # the hybrid is in every table


@pytest.mark.parametrize("name, kwargs, message", [
    ("nope", dict(controller="pid", task="position"),
     "reading must be one of as-built, table2-velocity-loop, mit-unnormalised; got 'nope'"),
    (VELOCITY_LOOP, dict(controller="lqr", task="position"), "got controller 'lqr'"),
    (VELOCITY_LOOP, dict(controller="pid", task="balance"), "got task 'balance'"),
    (VELOCITY_LOOP, dict(controller="pid", task="velocity"), "got task 'velocity'"),
    (VELOCITY_LOOP, dict(controller="pid", task="position", gains="tuned"), "got gains 'tuned'"),
    (UNNORMALISED, dict(controller="pid", task="position"), "applies to mrac, hybrid"),
    (UNNORMALISED, dict(controller="hybrid", task="balance", gains="tuned"), "got gains 'tuned'"),
])
def test_a_reading_that_does_not_apply_is_a_one_line_error(name, kwargs, message):
    with pytest.raises(ValueError, match="reading") as exc:
        check_reading(name, **kwargs)
    assert message in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(ValueError) as exc2:
        Scenario(configuration="hanging", gains=kwargs.pop("gains", "paper"), reading=name, **kwargs)
    assert str(exc2.value) == str(exc.value)


def test_readings_apply_where_they_say():
    for c in ("pid", "mrac", "fuzzy", "hybrid"):
        assert check_reading(VELOCITY_LOOP, controller=c, task="position", gains="paper") == VELOCITY_LOOP
    for c in ("mrac", "hybrid"):
        for t in ("position", "velocity", "balance"):
            assert check_reading(UNNORMALISED, controller=c, task=t, gains="paper") == UNNORMALISED
    for c in ("lqr", "pid", "fuzzy"):  # the default applies to every run, tuned gains included
        assert check_reading(DEFAULT_READING, controller=c, task="balance", gains="tuned") == DEFAULT_READING


# --- the default is what ipmj always built -----------------------------------------------------


def test_the_default_reading_keeps_keys_stems_records_and_controllers():
    s = Scenario("hybrid", "position", "nominal", "hanging", "paper")
    assert s == Scenario("hybrid", "position", "nominal", "hanging", "paper", reading=DEFAULT_READING)
    assert s.key == ("position", "nominal", "hanging", "paper", "hybrid", 0, 30.0)
    assert s.stem == "position_nominal_hanging_paper_hybrid_s0" and "reading" not in s.as_dict()
    assert Scenario.from_dict(s.as_dict()) == s
    # Table II's Position row alone, the normalised MIT rule, the cart loop tracking the step.
    g = paper_gain_set("hybrid", "position", "hanging")
    assert list(g.channels) == ["position"] and g is paper_gain_set("hybrid", "position", "hanging",
                                                                  reading=DEFAULT_READING)
    c = build_controller("hybrid", g, task_name="position", configuration="hanging")
    assert [t for _, _, t in c.loops] == [True] and all(a.normalised for a in _adaptive_parts(c))
    assert c.describe() == build_controller("hybrid", g, task_name="position", configuration="hanging",
                                            reading=DEFAULT_READING).describe()


def test_a_reading_has_its_own_key_stem_and_record():
    s = Scenario("pid", "position", "disturbance", "hanging", "paper", 2, duration=6.0, reading=VELOCITY_LOOP)
    assert s.key == ("position", "disturbance", "hanging", "paper", "pid", 2, 6.0, ("reading", VELOCITY_LOOP))
    assert s.stem == "position_disturbance_hanging_paper_pid_s2_d6_table2-velocity-loop"
    assert s.key_text == "position/disturbance/hanging/paper/pid/2/6.0/reading='table2-velocity-loop'"
    assert s.as_dict()["reading"] == VELOCITY_LOOP and Scenario.from_dict(json.loads(json.dumps(s.as_dict()))) == s
    others = [dataclasses.replace(s, reading=DEFAULT_READING),
              Scenario("hybrid", "position", "disturbance", "hanging", "paper", 2, duration=6.0,
                       reading=UNNORMALISED)]
    assert len({x.key for x in [s, *others]}) == len({x.stem for x in [s, *others]}) == 3


# --- Table II read as one controller -----------------------------------------------------------


@pytest.mark.parametrize("family", ["pid", "mrac", "fuzzy", "hybrid"])
def test_the_velocity_loop_reading_adds_table_iis_velocity_row_with_reference_0(family):
    g = resolve(family, "paper", "position", "hanging", reading=VELOCITY_LOOP)
    assert list(g.channels) == ["position", "velocity"]
    rows = {}
    for role, rec in g.channels.items():
        pid = rec.adaptive if family == "hybrid" else rec
        rows[role] = {"kp": pid.kp, "ki": pid.ki, "kd": pid.kd}
    assert rows == {"position": POSITION, "velocity": VELOCITY}
    # The rest of the record is the as-built position loop's (scaling, adaptation gains).
    assert g.channels["position"] == paper_gain_set(family, "position", "hanging").channels["position"]
    c = build_controller(family, g, task_name="position", configuration="hanging", reading=VELOCITY_LOOP)
    assert [(loop.output_index, sign, tracks) for loop, sign, tracks in c.loops] == [(2, 1.0, True), (3, 1.0, False)]


def test_routh_the_position_row_alone_fails_and_the_summed_loops_pass():
    # Low frequency, the cart and the hanging bob move as one mass: (M+m) s^3 + Kd s^2 + Kp s + Ki.
    kp, ki, kd = POSITION["kp"], POSITION["ki"], POSITION["kd"]
    assert kp * kd == pytest.approx(6.0, abs=1e-12) and MASS * ki == pytest.approx(22.4, abs=1e-12)
    alone = np.roots([MASS, kd, kp, ki])
    assert kp * kd < MASS * ki and np.max(alone.real) == pytest.approx(0.077909, abs=1e-6)  # +0.078 +- 1.249j 1/s
    # The velocity loop on x_dot = s x adds Kd_v s^3 + Kp_v s^2 + Ki_v s.
    a3, a2, a1, a0 = MASS + VELOCITY["kd"], kd + VELOCITY["kp"], kp + VELOCITY["ki"], ki
    assert a2 * a1 == pytest.approx(190.0, abs=1e-12) and a2 * a1 > a3 * a0
    assert np.max(np.roots([a3, a2, a1, a0]).real) == pytest.approx(-0.214950, abs=1e-6)  # -0.215 +- 0.882j


def _python_control_poles(rows: dict, tf: float) -> np.ndarray:
    """Poles of the loops around the linearised hanging plant, each PID a state-space system of
    its own (integrator and derivative filter) built and closed by python-control."""
    lin = linearise(TABLE_I, "hanging")
    plant = control.ss(lin.A, lin.B, np.array([[0, 0, 1.0, 0], [0, 0, 0, 1.0]]), np.zeros((2, 1)))
    parts = []
    for g in rows:
        # C(s) = kp + ki/s + kd s/(tf s + 1): states [integral, filter].
        parts.append((np.array([[0, 0], [0, -1 / tf]]), np.array([[1.0], [1.0]]),
                      np.array([[g["ki"], -g["kd"] / tf ** 2]]), np.array([[g["kp"] + g["kd"] / tf]])))
    a = scipy.linalg.block_diag(*[p[0] for p in parts])
    b = scipy.linalg.block_diag(*[p[1] for p in parts])
    c = np.hstack([p[2] for p in parts])
    d = np.hstack([p[3] for p in parts])
    if len(rows) == 1:
        b, d = np.hstack([b, np.zeros((2, 1))]), np.hstack([d, [[0.0]]])
    return control.feedback(plant, control.ss(a, b, c, d), sign=-1).poles()


def _match(ours: np.ndarray, theirs: np.ndarray) -> float:
    """Largest distance from each of ``theirs`` to the nearest of ``ours``, relative."""
    return max(np.min(np.abs(ours - p)) / max(1.0, abs(p)) for p in theirs)


@pytest.mark.parametrize("tf", [DERIVATIVE_FILTER_TIME, 1e-3])
def test_linearised_hanging_loop_position_row_alone_unstable_summed_stable(tf):
    alone = np.linalg.eigvals(rx.cart_loop_matrix({"position": POSITION}, filter_time=tf))
    both = np.linalg.eigvals(rx.cart_loop_matrix(dict(paper.PID_TABLE_II), filter_time=tf))
    ref_alone, ref_both = _python_control_poles([POSITION], tf), _python_control_poles([POSITION, VELOCITY], tf)
    assert _match(alone, ref_alone) < 1e-9 and len(alone) == len(ref_alone)
    # python-control's loop has the velocity integrator too: one more eigenvalue, at 0 (the
    # invariant integral + x), which cart_loop_matrix leaves out; every other one agrees.
    zero = np.argmin(np.abs(ref_both))
    assert abs(ref_both[zero]) < 1e-9 and len(both) == len(ref_both) - 1
    assert _match(both, np.delete(ref_both, zero)) < 1e-9
    assert np.max(alone.real) > 0.07        # +0.0717 1/s at 10 ms: a slow growing oscillation
    assert np.max(both.real) < -0.13        # -0.1366 1/s at 10 ms (rigid-body cubic: -0.215)
    if tf == DERIVATIVE_FILTER_TIME:
        assert np.max(alone.real) == pytest.approx(0.071686, abs=1e-6)
        assert np.max(both.real) == pytest.approx(-0.136553, abs=1e-6)


def test_mujoco_pid_position_settles_under_the_velocity_loop_reading_and_not_as_built():
    t = task("position")
    runs = {name: run_scenario(Scenario("pid", "position", "nominal", "hanging", "paper", reading=name))
            for name in (DEFAULT_READING, VELOCITY_LOOP)}
    asbuilt, velocity = (evaluate(runs[n], t, "cart position")["indices"] for n in (DEFAULT_READING, VELOCITY_LOOP))
    assert runs[DEFAULT_READING].status == runs[VELOCITY_LOOP].status == "completed"
    assert asbuilt["settling_time"] is None and asbuilt["overshoot_pct"] > 200
    x = runs[DEFAULT_READING].signal("x")
    # The oscillation grows: the last 5 s swing wider than seconds 10-15 (e^{0.07 t}).
    assert np.ptp(x[-5000:]) > 1.5 * np.ptp(x[10000:15000])
    assert velocity["settling_time"] is not None and 10 < velocity["settling_time"] < 25
    assert abs(velocity["steady_state_error"]) < 1e-3


# --- the MIT rule as printed -------------------------------------------------------------------


@pytest.mark.parametrize("family", ["mrac", "hybrid"])
def test_the_unnormalised_reading_builds_the_mit_rule_without_the_normaliser(family):
    for t in ("position", "velocity", "balance"):
        g = resolve(family, "paper", t, "hanging", reading=UNNORMALISED)
        assert g == paper_gain_set(family, t, "hanging")  # the same gains
        parts = _adaptive_parts(build_controller(family, g, task_name=t, configuration="hanging",
                                                 reading=UNNORMALISED))
        assert parts and not any(a.normalised for a in parts)
        assert all(a.normalised for a in _adaptive_parts(build_controller(family, g, task_name=t,
                                                                          configuration="hanging")))


def test_one_unnormalised_step_is_the_printed_rule():
    a = AdaptivePID(kp=1.0, ki=2.0, kd=0.5, output_index=2, gamma_p=0.3, gamma_i=0.2, gamma_d=0.1,
                    gamma_feedback=0.4, normalised=False, feedback_sensitivity="output")
    a.model.x1 = 0.25  # y_m of this sample
    y = 0.1
    a.step(0.3, y)
    em, ym, dt = y - 0.25, 0.25, 0.001
    assert a.theta1 == 1.0 - dt * 0.3 * (em * ym) and a.theta2 == 1.0 - dt * 0.2 * (em * ym)
    assert a.theta3 == 1.0 - dt * 0.1 * (em * ym) and a.theta_fb == 1.0 + dt * 0.4 * (em * y)


def test_adaptation_extents_under_each_reading():
    rows = rx.adaptation_extents(6.0, [("velocity", "hanging")])
    assert [(r["controller"], r["reading"]) for r in rows] == [
        ("mrac", DEFAULT_READING), ("mrac", UNNORMALISED), ("hybrid", DEFAULT_READING), ("hybrid", UNNORMALISED)]
    for r in rows:
        assert r["status"] == "completed" and set(r["parameters"]) == {"theta1", "theta2", "theta3", "theta_fb"}
        assert 0 < r["max_change"] < 0.5 and r["max_change"] == max(r["parameters"].values())
    by = {(r["controller"], r["reading"]): r["max_change"] for r in rows}
    for c in ("mrac", "hybrid"):  # with the same gains the printed rule adapts far less on a 0.3 m/s step
        assert by[(c, UNNORMALISED)] < by[(c, DEFAULT_READING)] / 3


# --- replay and the CLI ------------------------------------------------------------------------


@pytest.mark.parametrize("name, family", [(VELOCITY_LOOP, "hybrid"), (UNNORMALISED, "mrac")])
def test_a_reading_run_records_its_reading_and_replays_bit_for_bit(name, family, tmp_path):
    from ipmj import log

    s = Scenario(family, "position", "nominal", "hanging", "paper", duration=2.0, reading=name)
    run = run_scenario(s)
    assert run.metadata["scenario"]["reading"] == name
    log.write(run, tmp_path / "r.mcap")
    again = replay(log.read(tmp_path / "r.mcap"))
    assert np.array_equal(again.state, run.state) and np.array_equal(again.internals, run.internals)
    # and it is not the as-built run
    assert not np.array_equal(run_scenario(dataclasses.replace(s, reading=DEFAULT_READING)).state, run.state)


def test_cli_run_takes_a_reading_and_names_its_files_by_it(tmp_path, capsys):
    from ipmj.cli import main

    assert main(["run", "--controller", "pid", "--gains", "paper", "--configuration", "hanging",
                 "--duration", "0.5", "--reading", VELOCITY_LOOP, "--out", str(tmp_path)]) == 0
    stem = "position_nominal_hanging_paper_pid_s0_d0.5_table2-velocity-loop"
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{stem}.json", f"{stem}.mcap"]
    assert "reading table2-velocity-loop" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main(["run", "--reading", "literal", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "invalid choice: 'literal'" in err and "'mit-unnormalised'" in err
    assert main(["run", "--controller", "lqr", "--gains", "paper", "--reading", VELOCITY_LOOP,
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "got controller 'lqr'" in err


# --- the report's section ----------------------------------------------------------------------


def test_the_extra_runs_are_the_affected_cells_of_the_primary_configuration_with_paper_gains():
    tdefs = list(TABLES.values())
    ss = rx.scenarios(tdefs, seeds=2, duration=None)
    assert all(s.gains == "paper" and s.reading != DEFAULT_READING for s in ss)
    assert all(s.configuration == ("hanging" if s.task in ("position", "velocity") else "upright") for s in ss)
    vl = [s for s in ss if s.reading == VELOCITY_LOOP]
    # IV and VIII one run each, VI two seeds; hybrid and PID (LQR is no Table II PID).
    assert sorted({s.controller for s in vl}) == ["hybrid", "pid"] and len(vl) == 2 * (1 + 2 + 1)
    un = [s for s in ss if s.reading == UNNORMALISED]
    # every run group once (X/XI, XII/XIII, XIV/XV share their runs): 3 tasks x (1 + 2 + 1)
    assert {s.controller for s in un} == {"hybrid"} and len(un) == 3 * 4
    jobs = rx.jobs(tdefs, seeds=2, duration=None, log_dir="logs")
    assert [j.scenario for j in jobs] == ss
    assert {j.scenario.key: j.measures for j in jobs}[
        dataclasses.replace(TABLES["X"].scenario("hybrid", "upright", "paper"), reading=UNNORMALISED).key] == \
        ("cart position", "pendulum angle")
    assert all(j.log_always == (j.scenario.seed == 0) for j in jobs)


def _result(status: str, settling: float | None, overshoot: float = 1.0, measure: str = "cart position"):
    return {"status": status, "end_time": 30.0, "reason": "", "measures": {measure: {
        "settling_time": settling, "overshoot_pct": overshoot, "steady_state_error": 0.0}}}


def test_table_results_put_the_readings_runs_in_the_cells_it_affects():
    t = TABLES["VIII"]
    results = {}
    for c, ts in (("hybrid", None), ("lqr", None), ("pid", None)):
        results[t.scenario(c, "hanging", "paper").key] = _result("completed", ts)
    results[dataclasses.replace(t.scenario("hybrid", "hanging", "paper"), reading=VELOCITY_LOOP).key] = \
        _result("completed", 12.0)
    # the PID's reading run is missing: its cell is "not run", not the as-built run
    claims = rx.judge([t], results, seeds=1, duration=None)
    assert list(claims) == list(READINGS)
    before = {c["id"]: c["verdict"] for c in claims[DEFAULT_READING]}
    after = {c["id"]: c["verdict"] for c in claims[VELOCITY_LOOP]}
    assert before == {"A-mass-variation": "does not hold"} and after == {"A-mass-variation": "holds"}
    cells = rx.table_results([t], results, VELOCITY_LOOP, seeds=1, duration=None)["VIII"]["results"]["hanging"]
    assert cells["paper"]["controllers"]["pid"]["status_text"] == "error: not run"
    assert cells["paper"]["controllers"]["lqr"]["status"] == "completed"  # LQR keeps its as-built run


def test_section_and_render_say_which_verdicts_change():
    claims = {
        DEFAULT_READING: [{"id": "A-nominal-settling", "verdict": "does not hold", "why": "w0", "tables": ["IV"]},
                          {"id": "B-nominal", "verdict": "inconclusive", "why": "w1", "tables": ["X"]}],
        VELOCITY_LOOP: [{"id": "A-nominal-settling", "verdict": "holds", "why": "IV faster", "tables": ["IV"]},
                        {"id": "B-nominal", "verdict": "inconclusive", "why": "w1", "tables": ["X"]}],
        UNNORMALISED: [{"id": "A-nominal-settling", "verdict": "does not hold", "why": "w0", "tables": ["IV"]},
                       {"id": "B-nominal", "verdict": "holds", "why": "X | faster", "tables": ["X"]}],
    }
    doc = rx.section(claims, [{"controller": "mrac", "task": "position", "configuration": "hanging",
                               "reading": DEFAULT_READING, "status": "completed", "end_time": 30.0, "horizon": 30.0,
                               "max_change": 0.179, "parameters": {"theta1": 0.179, "theta2": 0.179,
                                                                   "theta3": 0.179, "theta_fb": 0.1}}])
    vl, un = doc["readings"]
    assert vl["name"] == VELOCITY_LOOP and [c["id"] for c in vl["claims"]] == ["A-nominal-settling"]  # IV only
    assert vl["claims"][0] == {"id": "A-nominal-settling", "before": "does not hold", "after": "holds",
                               "changed": True, "why_before": "w0", "why_after": "IV faster"}
    assert vl["changed"] == 1 and un["changed"] == 1 and len(un["claims"]) == 2
    assert any("+0.0717 1/s" in f for f in vl["facts"]) and any("22.4" in f for f in vl["facts"])
    text = rx.render(json.loads(json.dumps(doc)))
    assert text.startswith("## Readings of the paper\n")
    assert "| A-nominal-settling | does not hold | **holds** | IV faster |" in text
    assert "| B-nominal | inconclusive | **holds** | X / faster |" in text
    assert "Verdicts changed: 1 of 1." in text and "Verdicts changed: 1 of 2." in text
    assert "| mrac | position | hanging | as-built | completed (30 s) | 17.9% | 17.9% | 17.9% | 10.0% |" in text
    assert rx.render(None) == ""
