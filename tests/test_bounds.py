"""The physical limit (issue 33): ``ipmj.bounds`` and ``ipmj bound``.

References: the CasADi tick against ``ipmj.plant.equations.rk4_step``; the relaxation's double
integrator against a linear program's (scipy's HiGHS); the upper bound against its MuJoCo
replay (ipmj's metrics, to a tick, and the states to 1e-6); the bounds against each other.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ipmj.experiments import physical_limit
import scipy.optimize

from ipmj.plant import equations as dynamics
from ipmj.bounds import BoundError, BoundSpec, double_integrator_time, lower_bound, simulate_forces, time_optimal
from ipmj.bounds import cache
from ipmj.bounds.model import tick_function
from ipmj.bounds.replay import replay
from ipmj.cli import main
from ipmj.plant.parameters import TABLE_I


@pytest.mark.parametrize("configuration", ["upright", "hanging"])
def test_the_casadi_tick_is_the_analytic_models_rk4_step(configuration):
    rng = np.random.default_rng(0)
    params = TABLE_I.replace(cart_damping=0.3, pivot_damping=0.01)
    tick = tick_function(params, configuration, 1e-3)
    for _ in range(50):
        state, force = rng.uniform(-2, 2, 4), rng.uniform(-20, 20)
        want = dynamics.rk4_step(state, force, 1e-3, params, configuration)
        got = np.asarray(tick(state, force)).ravel()
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13)


def _lp_feasible(a: float, b: float, accel: float, t: float, steps: int = 400, brake: int = 400) -> bool:
    # The double integrator discretised exactly (piecewise-constant acceleration): reach x >= a
    # at t, then stay below b until at rest. An independent reference: an LP, not the formula.
    h = t / steps
    n = steps + brake
    hb = 2 * math.sqrt(2 * b / accel) / brake  # time enough to brake from any speed reachable
    dts = np.array([h] * steps + [hb] * brake)
    # x_k = sum_j c_kj a_j, v_k = sum_j dt_j a_j (from rest)
    tri_v = np.tril(np.ones((n, n))) * dts
    tri_x = np.zeros((n, n))
    for k in range(n):
        for j in range(k + 1):
            later = dts[j + 1:k + 1].sum()
            tri_x[k, j] = dts[j] ** 2 / 2 + dts[j] * later
    a_ub = np.vstack([-tri_x[steps - 1:steps], tri_x[steps:]])
    b_ub = np.concatenate([[-a], np.full(brake, b)])
    res = scipy.optimize.linprog(np.zeros(n), A_ub=a_ub, b_ub=b_ub, A_eq=tri_v[-1:], b_eq=[0.0],
                                 bounds=[(-accel, accel)] * n, method="highs")
    return res.status == 0


@pytest.mark.parametrize("a, b", [(0.2426, 0.3574), (0.1, 0.5), (0.3, 0.31)])
def test_the_double_integrators_least_time_is_what_a_linear_program_finds(a, b):
    accel = 20.0 / 1.4
    t = double_integrator_time(a, b, accel)
    assert _lp_feasible(a, b, accel, t * 1.01) and not _lp_feasible(a, b, accel, t * 0.99)


def test_the_lower_bounds_of_the_three_tasks():
    position = lower_bound(BoundSpec("position", "hanging"))
    # (2 sqrt(A b) - sqrt(2 A (b - a))) / A with A = 20 / 1.4, the cart within 0.2 * 0.36 / 1.4 m
    d = 0.2 * 0.36 / 1.4
    a, b, accel = 0.294 - d, 0.306 + d, 20 / 1.4
    assert position.time == pytest.approx((2 * math.sqrt(accel * b) - math.sqrt(2 * accel * (b - a))) / accel, rel=1e-12)
    assert lower_bound(BoundSpec("balance", "upright")).time == position.time  # the same relaxation
    velocity = lower_bound(BoundSpec("velocity", "hanging"))
    assert velocity.time == pytest.approx(0.294 * (1.4 - math.sqrt(0.2 * 1.4)) / 20, rel=1e-12)
    # Energy the upright pendulum can release loosens it; cart damping leaves no bound.
    assert lower_bound(BoundSpec("velocity", "upright")).time < velocity.time
    damped = lower_bound(BoundSpec("position", "hanging", params=TABLE_I.replace(cart_damping=0.5)))
    assert damped.time is None and "cart_damping" in damped.why_none


def test_the_velocity_floor_is_certified_by_mujoco_and_a_longer_hold_changes_nothing():
    spec = BoundSpec("velocity", "hanging")
    result = time_optimal(spec)
    assert result.ticks == 18 and result.settling_time == pytest.approx(0.018)
    check = replay(spec, result.forces, result.states)
    assert check.settling_time == pytest.approx(result.settling_time, abs=1e-3 + 1e-12)  # one tick
    assert check.largest_difference < 1e-6
    assert lower_bound(spec).time < result.settling_time
    # Every tick tried before it failed from every start at the tick before: the certificate.
    last = [s for s in result.solves if s["ticks"] == result.ticks - 1]
    assert len(last) >= 3 and all(s["settled"] is None for s in last)
    assert np.max(np.abs(result.forces)) <= 20.0 + 1e-9
    assert time_optimal(BoundSpec("velocity", "hanging", hold=1.0)).ticks == result.ticks


def test_the_shipped_bounds_replay_on_mujoco_within_a_tick_above_their_lower_bounds():
    entries = json.loads(cache.SHIPPED.read_text())["bounds"]
    shown = {(s.task, s.configuration, s.condition): s for s in physical_limit.report_specs()}
    assert set(shown) == {("position", "hanging", "nominal"), ("position", "hanging", "mass_variation"),
                          ("velocity", "hanging", "nominal"), ("velocity", "hanging", "mass_variation"),
                          ("balance", "upright", "nominal"), ("balance", "upright", "mass_length_variation"),
                          ("swingup", "upright", "nominal")}
    for spec in shown.values():
        entry = entries[cache.key_hash(spec)]
        assert entry["key"] == spec.key()
        forces = np.array(entry["forces"])
        assert np.max(np.abs(forces)) <= spec.force_limit + 1e-9
        check = replay(spec, forces)
        assert abs(check.settling_time - entry["settling_time"]) <= 1e-3 + 1e-12
        # MuJoCo's plant and the analytic model the optimiser used: the same trajectory (the
        # angle modulo whole turns: MuJoCo's run records it wrapped).
        diff = check.states - simulate_forces(spec, forces)
        diff[:, 0] = np.angle(np.exp(1j * diff[:, 0]))
        assert np.max(np.abs(diff)) < 1e-6
        assert entry["lower"] < entry["settling_time"]
        assert entry["replay_difference"] < 1e-6


def test_ipmj_bound_prints_the_line_for_each_task_of_the_issue(capsys, tmp_path):
    for task, configuration in (("position", "hanging"), ("velocity", "hanging"), ("balance", "upright")):
        assert main(["bound", "--task", task, "--configuration", configuration, "--out", str(tmp_path)]) == 0
        out = capsys.readouterr()
        (line,) = out.out.splitlines()
        value = float(line.removeprefix("time-optimal settling time: ").removesuffix(" s"))
        entry = cache.bound(BoundSpec(task, configuration))
        assert value == pytest.approx(entry["settling_time"], abs=5e-4)
        assert "lower bound: " in out.err and "MuJoCo replay" in out.err


def test_bounds_are_computed_once_per_plant_task_and_limit(tmp_path, monkeypatch):
    spec = BoundSpec("velocity", "hanging", force_limit=40.0)
    path = tmp_path / cache.FILE_NAME
    first = cache.bound(spec, path, shipped=None)
    assert first["settling_time"] < 0.018  # twice the force: sooner
    monkeypatch.setattr(cache, "compute", lambda *a, **k: pytest.fail("computed again"))
    assert cache.bound(spec, path, shipped=None) == first
    with pytest.raises(pytest.fail.Exception, match="computed again"):  # another limit: another bound
        cache.bound(BoundSpec("velocity", "hanging", force_limit=41.0), path, shipped=None)


@pytest.mark.parametrize("argv, message", [
    (["--task", "spin"], "invalid choice: 'spin'"),
    (["--force-limit", "0"], "a number from 0.01 to 10000 N"),
    (["--force-limit", "-5"], "a number from 0.01 to 10000 N"),
    (["--condition", "disturbance"], "invalid choice: 'disturbance'"),
])
def test_bad_input_gets_one_line_and_status_2(argv, message, capsys):
    # (--force-limit none is refused after parsing: test_no_limit_is_no_bound.)
    # A repeated option's last value counts: --task spin replaces --task velocity.
    with pytest.raises(SystemExit) as exc:  # the parser's error
        main(["bound", "--task", "velocity", "--configuration", "hanging", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_no_limit_is_no_bound(capsys):
    assert main(["bound", "--task", "velocity", "--configuration", "hanging", "--force-limit", "none"]) == 2
    err = capsys.readouterr().err
    assert "a bound needs a limit" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("text, message", [
    ('{"M": -1}', "M must be positive"),
    ('{"mass": 1}', "unknown parameter 'mass'"),
    ("[1, 2]", "must hold a JSON object"),
    ("not json", "is not JSON"),
    ('{"cart_coulomb": 0.5}', "cart_coulomb must be 0"),
])
def test_a_plant_file_that_fails_validation_gets_one_line_and_status_2(text, message, tmp_path, capsys):
    plant = tmp_path / "plant.json"
    plant.write_text(text)
    assert main(["bound", "--task", "velocity", "--configuration", "hanging", "--plant", str(plant),
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_a_plant_file_is_the_plant_bounded(tmp_path, capsys):
    plant = tmp_path / "plant.json"
    plant.write_text(json.dumps({"name": "heavier rig", "params": {"M": 2.4}}))
    assert main(["bound", "--task", "velocity", "--configuration", "hanging", "--plant", str(plant),
                 "--out", str(tmp_path)]) == 0
    value = float(capsys.readouterr().out.split(":")[1].removesuffix(" s\n"))
    assert value > 0.03  # twice the cart's mass: about twice as long as Table I's 0.018 s


def test_solver_failure_from_every_start_is_reported_never_as_a_number(monkeypatch, capsys, tmp_path):
    import importlib

    to = importlib.import_module("ipmj.bounds.time_optimal")  # the module: the package exports the function

    def failing(self, n, start):
        states, forces = start
        return {"n": n, "slack": 1.0, "status": "Restoration_Failed", "iterations": 3, "states": states,
                "forces": forces}

    monkeypatch.setattr(to.SettlingProgram, "solve", failing)
    with pytest.raises(BoundError, match="IPOPT failed from every start"):
        time_optimal(BoundSpec("velocity", "hanging", force_limit=30.0))
    assert main(["bound", "--task", "velocity", "--configuration", "hanging", "--force-limit", "30",
                 "--out", str(tmp_path)]) == 2
    captured = capsys.readouterr()
    assert "IPOPT failed from every start" in captured.err and "time-optimal settling time" not in captured.out


def test_bad_specs_name_the_parameter_and_what_is_allowed():
    with pytest.raises(ValueError, match="force_limit must be a positive finite number"):
        BoundSpec("position", "hanging", force_limit=math.inf)
    with pytest.raises(ValueError, match="deterministic plant"):
        BoundSpec("position", "hanging", condition="disturbance")
    with pytest.raises(ValueError, match="task must be one of"):
        BoundSpec("swing", "hanging")


def test_the_relaxation_proves_a_claimed_time_impossible_and_a_trajectory_proves_one_possible():
    from ipmj.experiments.physical_limit import IMPOSSIBLE, NOT_SHOWN, POSSIBLE, feasibility

    position = cache.bound(BoundSpec("position", "hanging"))
    # The paper's "hybrid at 54% of PID's settling time" against a tuned PID at 0.340 s (Table
    # IV) asks for 0.184 s: below what momentum allows any controller under 20 N.
    assert feasibility(0.54 * 0.340, position["lower"], position["settling_time"]) == IMPOSSIBLE
    assert 0.54 * 0.340 < position["lower"]
    # Its 67% of LQR's 0.907 s upright (Table X) asks for 0.608 s: a trajectory settles sooner.
    balance = cache.bound(BoundSpec("balance", "upright"))
    assert feasibility(0.67 * 0.907, balance["lower"], balance["settling_time"]) == POSSIBLE
    assert balance["replay_settling_time"] <= 0.67 * 0.907
    # Between the two bounds neither is shown.
    assert feasibility(0.3, balance["lower"], balance["settling_time"]) == NOT_SHOWN


def test_several_limits_print_a_line_each_and_draw_the_floor_against_the_limit(tmp_path, capsys):
    assert main(["bound", "--task", "velocity", "--configuration", "hanging", "--force-limit", "20", "40",
                 "--out", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines] == ["20 N", "40 N"]
    values = [float(line.rsplit(": ", 1)[1].removesuffix(" s")) for line in lines]
    assert values[1] < values[0]  # more force, sooner
    assert (tmp_path / "bound_velocity_hanging.png").read_bytes()[:4] == b"\x89PNG"


def _lp_feasible_for_a_hold(a: float, b: float, accel: float, t: float, hold: float, steps: int = 300,
                            brake: int = 300) -> bool:
    # As _lp_feasible, but the band is kept only for ``hold`` s after t (no stop required):
    # reach x >= a at t, then x <= b at every sample of [t, t + hold].
    dts = np.array([t / steps] * steps + [hold / brake] * brake)
    n = steps + brake
    ends = np.cumsum(dts)  # x_k = sum_{j<=k} (dt_j^2 / 2 + dt_j (end_k - end_j)) a_j
    tri_x = np.tril(dts[None, :] ** 2 / 2 + dts[None, :] * (ends[:, None] - ends[None, :]))
    a_ub = np.vstack([-tri_x[steps - 1:steps], tri_x[steps:]])
    b_ub = np.concatenate([[-a], np.full(brake, b)])
    res = scipy.optimize.linprog(np.zeros(n), A_ub=a_ub, b_ub=b_ub, bounds=[(-accel, accel)] * n, method="highs")
    return res.status == 0


@pytest.mark.parametrize("hold", [0.05, 0.08, 0.1])
def test_the_relaxation_holds_for_the_programs_finite_hold(hold):
    # At a hold too short to stop in, the band after it is not checked: the relaxation asks no
    # more (issue 46: at --hold 0.05 the old infinite-hold time, 0.1895 s, was above it). A
    # linear program of the finite hold is feasible just above the bound and not just below.
    spec = BoundSpec("position", "hanging", hold=hold)
    p = spec.params
    d = p.m * p.l / (p.M + p.m)
    a, b, accel = spec.reference - spec.band_width - d, spec.reference + spec.band_width + d, 20.0 / (p.M + p.m)
    t = lower_bound(spec).time
    assert t == pytest.approx(double_integrator_time(a, b, accel, hold), rel=1e-15)
    assert t < lower_bound(BoundSpec("position", "hanging")).time  # shorter than the default hold's
    assert _lp_feasible_for_a_hold(a, b, accel, t * 1.01, hold)
    assert not _lp_feasible_for_a_hold(a, b, accel, t * 0.99, hold)
    # A hold long enough to stop in gives the infinite hold's bound.
    assert double_integrator_time(a, b, accel, 0.5) == double_integrator_time(a, b, accel)


def _fake_optimum(forces, settling_time):
    from ipmj.bounds import TimeOptimal

    def fake(spec, **_):
        return TimeOptimal(settling_time=settling_time, ticks=round(settling_time / 1e-3), lower=0.1,
                           lower_argument="", forces=np.asarray(forces, dtype=float),
                           states=np.zeros((len(forces) + 1, 4)), solves=[], wall_s=0.0)
    return fake


def test_a_bound_whose_mujoco_replay_does_not_settle_is_not_kept(tmp_path, monkeypatch):
    import importlib

    to = importlib.import_module("ipmj.bounds.time_optimal")
    spec = BoundSpec("velocity", "hanging", force_limit=33.0)
    path = tmp_path / cache.FILE_NAME
    # No force at all: the cart never moves, so the replay never settles.
    monkeypatch.setattr(to, "time_optimal", _fake_optimum(np.zeros(300), 0.02))
    with pytest.raises(BoundError, match="replayed on the MuJoCo plant never settle"):
        cache.bound(spec, path, shipped=None)
    assert cache.read(path) == {}
    # Forces that settle on MuJoCo (the shipped 20 N bound's, at 0.018 s), but 8 ticks after
    # the optimiser claims: refused too.
    shipped = np.array(cache.bound(BoundSpec("velocity", "hanging"))["forces"])
    assert replay(spec, shipped).settling_time == pytest.approx(0.018)
    monkeypatch.setattr(to, "time_optimal", _fake_optimum(shipped, 0.010))
    with pytest.raises(BoundError, match=r"settle at 0\.018 s, 8 ticks after the optimiser's 0\.010 s \(at most 1 "):
        cache.bound(spec, path, shipped=None)
    assert cache.read(path) == {}
    # Within a tick: kept.
    monkeypatch.setattr(to, "time_optimal", _fake_optimum(shipped, 0.017))
    assert cache.bound(spec, path, shipped=None)["replay_settling_time"] == pytest.approx(0.018)
    assert len(cache.read(path)) == 1


def _no_compute(monkeypatch):
    monkeypatch.setattr(cache, "compute", lambda spec, **k: pytest.fail(f"computed: {spec.task}"))


def test_the_shipped_bounds_are_found_under_their_full_keys(monkeypatch):
    # The report's bounds: found without computing; their keys hold the task's definition,
    # the models' hash and the method's version.
    _no_compute(monkeypatch)
    for spec in physical_limit.report_specs():
        entry = cache.bound(spec)
        key = entry["key"]
        assert key == spec.key() and key["version"] == 2 and len(key["model"]) == 16
        assert key["task_definition"]["reference"]["amplitude"] == spec.task_def.reference.amplitude
        assert key["task_definition"]["track_limit"] == spec.task_def.track_limit


@pytest.mark.parametrize("change", ["amplitude", "track_limit", "angle_limit"])
def test_a_changed_task_finds_no_bound_in_the_cache(change, monkeypatch):
    import dataclasses

    from ipmj.problem import tasks as references
    from ipmj.problem.tasks import Step

    spec = BoundSpec("position", "hanging")
    assert cache.bound(spec)["settling_time"] == pytest.approx(0.235)  # the shipped one
    before = spec.key()
    old = references.TASKS["position"]
    new = {"amplitude": dataclasses.replace(old, reference=Step(0.35)),
           "track_limit": dataclasses.replace(old, track_limit=0.3),
           "angle_limit": dataclasses.replace(old, angle_limit=1.0)}[change]
    for tasks in {id(d): d for d in (references.TASKS, getattr(references, "ALL_TASKS", references.TASKS))}.values():
        monkeypatch.setitem(tasks, "position", new)
    assert references.task("position") == new
    _no_compute(monkeypatch)
    changed = BoundSpec("position", "hanging")
    assert changed.key() != before and changed.key()["model"] == before["model"]
    with pytest.raises(pytest.fail.Exception, match="computed: position"):
        cache.bound(changed)


@pytest.mark.parametrize("change", ["mjcf", "equations"])
def test_a_changed_model_finds_no_bound_in_the_cache(change, monkeypatch):
    from ipmj.plant import equations as dynamics
    from ipmj.plant import mjcf as plant
    from ipmj.bounds import problem

    spec = BoundSpec("position", "hanging")
    before = spec.key()
    if change == "mjcf":  # another MuJoCo model: here its rod a little thicker
        build = plant.build_xml
        monkeypatch.setattr(plant, "build_xml", lambda params, **k: build(params, **k).replace(
            f'size="{plant.ROD_RADIUS!r}', f'size="{plant.ROD_RADIUS * 1.5!r}'))
        assert plant.build_xml(spec.params, scene=False) != build(spec.params, scene=False)
    else:  # the analytic model's equations: a force's sign mistyped, say
        step = dynamics.rk4_step
        monkeypatch.setattr(dynamics, "rk4_step", lambda s, f, dt, p, c: step(s, -f, dt, p, c))
    problem.model_hash.cache_clear()
    try:
        changed = BoundSpec("position", "hanging")
        assert changed.key()["model"] != before["model"]
        _no_compute(monkeypatch)
        with pytest.raises(pytest.fail.Exception, match="computed: position"):
            cache.bound(changed)
    finally:
        problem.model_hash.cache_clear()


def test_an_older_methods_bound_file_migrates_to_the_current_keys(tmp_path):
    # A version-1 entry (the shipped file before issue 46: its key without the task's
    # definition, model or version) is re-keyed, its lower bound recomputed for its hold; a
    # version-1 entry whose replay never settled is refused.
    spec = BoundSpec("position", "hanging")
    entry = cache.bound(spec)
    old_key = {k: v for k, v in entry["key"].items() if k not in ("task_definition", "model", "version")}
    path = tmp_path / cache.FILE_NAME
    path.write_text(json.dumps({"bounds": {"0123456789abcdef": {**entry, "key": old_key}}}))
    (line,) = cache.migrate(path)
    assert line.startswith(f"0123456789abcdef -> {cache.key_hash(spec)}: position hanging 20 N, version 1 -> 2")
    migrated = cache.read(path)[cache.key_hash(spec)]
    assert migrated["key"] == spec.key() and migrated["settling_time"] == entry["settling_time"]
    assert migrated["lower"] == lower_bound(spec).time
    path.write_text(json.dumps({"bounds": {"0123456789abcdef": {**entry, "key": old_key,
                                                                 "replay_settling_time": None}}}))
    with pytest.raises(BoundError, match="never settle"):
        cache.migrate(path)
