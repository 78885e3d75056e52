"""Model predictive control (issue 34, its core): the condensed QP, its exact solver, the tick.

References: OSQP (the field's QP solver) on random box-constrained QPs, by the optimality
conditions; python-control's ``dlqr`` for the unconstrained MPC's first force (the terminal
cost makes the horizon's tail the infinite one's); and the Python object with OSQP for the
compiled step on the native engine, over runs with the force limit active.
"""

from __future__ import annotations

import numpy as np
import pytest

from ipmj.mpc.controller import MPCController
from ipmj.plant.equations import linearise
from ipmj.mpc import design_mpc
from ipmj.mpc.box_qp import CAP, iteration_cap, kkt_residual, solve_box_qp
from ipmj.mpc.layout import workspace_size
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import CartPolePlant
from ipmj.problem.tasks import task as get_task
from ipmj.loop.simulation import simulate
from ipmj.gains.build import build_controller
from ipmj.plant.disturbances import StepDisturbance
from ipmj.gains.sets import resolve


def _osqp(H, g, lo, hi):
    import osqp
    import scipy.sparse as sp

    prob = osqp.OSQP()
    prob.setup(sp.csc_matrix(np.triu(H)), g, sp.identity(len(g), format="csc"), lo, hi, verbose=False,
               eps_abs=1e-10, eps_rel=1e-10, polishing=True, max_iter=200_000)
    res = prob.solve(raise_error=False)
    assert res.info.status == "solved"
    return res.x


def test_the_active_set_solver_meets_the_optimality_conditions_and_osqps_solution():
    # Random strictly convex QPs, boxes that bind some coordinates, warm starts inside and out;
    # badly scaled ones (``spread``) too, where OSQP's own answer is the less accurate.
    rng = np.random.default_rng(34)
    for trial in range(40):
        n = int(rng.integers(1, 41))
        spread = 1.0 if trial < 30 else 3.0
        a = rng.normal(size=(n, n)) * np.exp(rng.uniform(-spread, spread, n))
        H = a @ a.T + 1e-3 * np.eye(n)
        g = rng.normal(size=n) * 10 ** rng.uniform(-1, 4)
        hi = rng.uniform(0.1, 5.0, n)
        lo = -rng.uniform(0.1, 5.0, n)
        u = rng.uniform(-10, 10, n)  # a warm start, outside the box too
        iterations = solve_box_qp(H.ravel(), g, lo, hi, u, np.zeros(workspace_size(n)), 500)
        assert iterations > 0
        # kkt_residual is relative (each coordinate's violation over its gradient's terms).
        assert kkt_residual(H, g, lo, hi, u) <= 1e-13
        reference = _osqp(H, g, lo, hi)
        assert kkt_residual(H, g, lo, hi, u) <= kkt_residual(H, g, lo, hi, reference) + 1e-13
        if spread == 1.0:
            assert np.max(np.abs(u - reference)) <= 1e-6


def test_the_updated_factor_is_the_free_blocks_cholesky_factor():
    # After many iterations (coordinates leaving and joining the free set, each an update of the
    # factor, not a new factorisation) the factor left in the workspace is still that of H on
    # the free coordinates, in the factor's order: L L' = H_FF to rounding.
    rng = np.random.default_rng(7)
    n = 40
    a = rng.normal(size=(n, n))
    H = a @ a.T + 0.1 * np.eye(n)
    g = 50.0 * rng.normal(size=n)
    u, work = np.zeros(n), np.zeros(workspace_size(n))
    iterations = solve_box_qp(H.ravel(), g, -np.ones(n), np.ones(n), u, work, 500)
    state = work[n * n + 2 * n: n * n + 3 * n]
    nf = int(np.sum(state == 0.0))
    assert iterations > 10 and 0 < nf < n  # bounds joined and left
    free = work[n * n + 3 * n: n * n + 3 * n + nf].astype(int)
    assert sorted(free) == list(np.flatnonzero(state == 0.0))
    L = np.tril(work[: n * n].reshape(n, n)[:nf, :nf])
    assert np.all(np.diag(L) > 0)
    block = H[np.ix_(free, free)]
    assert np.max(np.abs(L @ L.T - block)) <= 1e-12 * np.abs(H).max() * n
    assert kkt_residual(H, g, -np.ones(n), np.ones(n), u) <= 1e-13


def test_a_solver_at_its_cap_says_so():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(20, 20))
    H, g = a @ a.T + np.eye(20), 100 * rng.normal(size=20)
    u = np.zeros(20)
    assert solve_box_qp(H.ravel(), g, -np.ones(20), np.ones(20), u, np.zeros(workspace_size(20)), 2) == CAP


@pytest.mark.parametrize("configuration, velocity", [("hanging", False), ("upright", False), ("hanging", True)])
def test_the_unconstrained_first_force_is_the_discrete_lqrs(configuration, velocity):
    import control

    lin = linearise(TABLE_I, configuration)
    d = design_mpc(lin, velocity=velocity, q_diag=(1.0, 0.1, 2300.0, 18.0), q_integral=1.0, r=0.015, horizon=40,
                   period_ticks=10, force_limit=np.inf)
    nz = d.A.shape[0]
    q = np.diag([1.0, 0.1, 2300.0, 18.0] + ([] if velocity else [1.0]))
    k, _, _ = control.dlqr(d.A, d.B, q, 0.015)
    z0 = np.random.default_rng(2).normal(size=nz)
    first = np.linalg.solve(d.H, -d.G @ z0)[0]
    assert first == pytest.approx(float(-(np.asarray(k) @ z0)[0]), rel=1e-9)
    assert np.allclose(d.K, np.asarray(k).ravel(), rtol=1e-9)
    # The unconstrained plan's map, which the compiled tick uses inside the box: -H^-1 G, and
    # so its first row is -K.
    assert np.allclose(d.L, np.linalg.solve(d.H, -d.G), rtol=1e-9, atol=1e-12 * np.abs(d.L).max())
    assert np.allclose(d.L[0], -d.K, rtol=1e-9)


@pytest.mark.parametrize("configuration, task_name", [("hanging", "position"), ("upright", "balance"),
                                                      ("hanging", "velocity")])
def test_the_two_engines_forces_agree_with_the_limit_active(configuration, task_name):
    # The compiled step (native engine, active-set solver) against the Python object with OSQP.
    t = get_task(task_name)
    velocity = task_name == "velocity"
    d = design_mpc(linearise(TABLE_I, configuration), velocity=velocity, q_diag=(1.0, 0.1, 230000.0, 180.0),
                   q_integral=1.0, r=0.015, horizon=30, period_ticks=10, force_limit=20.0)
    plant = CartPolePlant(configuration=configuration)
    kw = dict(reference=t.reference, duration=3.0, force_limit=20.0, angle_limit=t.angle_limit)
    python = simulate(plant, MPCController(d, velocity=velocity, solver="osqp"), engine="python", **kw)
    native = simulate(plant, MPCController(d, velocity=velocity), engine="native", **kw)
    assert python.status == native.status == "completed" and len(python) == len(native) == 3000
    assert np.sum(np.abs(native.force_applied) >= 20.0 - 1e-9) >= 10  # the constraint is active (a period)
    assert np.max(np.abs(python.force_applied - native.force_applied)) <= 1e-6
    # Both of the compiled tick's paths ran: the unconstrained plan inside the box (0 iterations)
    # and the active-set solver where the box acts.
    iterations = native.internals[:, list(native.internal_names).index("mpc_iterations")]
    assert np.any(iterations == 0) and np.any(iterations > 0)
    # The active-set solver from Python is the compiled step itself: bit for bit.
    same = simulate(plant, MPCController(d, velocity=velocity, solver="active_set"), engine="python", **kw)
    assert np.array_equal(same.force_applied, native.force_applied)


def test_integral_action_leaves_no_offset_under_a_constant_force():
    # A constant force the model leaves out (2 N on the cart from the start): state feedback
    # (the design LQR's) stops short of the reference, the MPC's integral state does not.
    t = get_task("position")
    push = StepDisturbance(2.0, 0.0)
    plant = CartPolePlant(configuration="hanging")
    d = design_mpc(linearise(TABLE_I, "hanging"), velocity=False, q_diag=(1.0, 0.1, 230000.0, 180.0),
                   q_integral=1.0, r=0.015, horizon=30, period_ticks=10, force_limit=20.0)
    kw = dict(reference=t.reference, duration=20.0, force_limit=20.0, disturbance=push)
    mpc = simulate(plant, MPCController(d), **kw)
    state_feedback = build_controller("lqr", resolve("lqr", "design", "position", "hanging"), task_name="position",
                                      configuration="hanging")
    stuck = simulate(plant, state_feedback, **kw)
    offset = abs(stuck.state[-1, 2] - 0.3)
    assert offset > 1e-2 and abs(mpc.state[-1, 2] - 0.3) < 1e-3 * offset


@pytest.mark.parametrize("kw, message", [
    ({"horizon": 0}, "horizon must be a whole number of at least 1, got 0"),
    ({"horizon": 2.5}, "horizon must be a whole number"),
    ({"period_ticks": 0}, "period_ticks must be a whole number of at least 1"),
    ({"r": 0.0}, "r must be a finite weight > 0"),
    ({"q_diag": (1.0, -1.0, 1.0, 1.0)}, "q_diag must be 4 finite weights >= 0"),
    ({"force_limit": 0.0}, "force_limit must be positive"),
    ({"q_integral": 0.0}, r"q_integral must be a finite weight > 0 \(a position reference's integral action\), "
                          "got 0.0"),
    ({"q_integral": -1.0}, "q_integral must be a finite weight > 0"),
    ({"q_diag": (0.0, 0.0, 0.0, 0.0), "velocity": True}, "give no stabilising Riccati solution"),
])
def test_bad_designs_name_the_argument(kw, message):
    args = dict(velocity=False, q_diag=(1.0, 0.1, 2300.0, 18.0), q_integral=1.0, r=0.015, horizon=30,
                period_ticks=10, force_limit=20.0)
    args.update(kw)
    with pytest.raises(ValueError, match=message):
        design_mpc(linearise(TABLE_I, "hanging"), **args)


def test_an_unsolved_qp_ends_the_run_as_error_with_the_reason():
    d = design_mpc(linearise(TABLE_I, "upright"), velocity=False, q_diag=(1.0, 0.1, 230000.0, 180.0),
                   q_integral=1.0, r=0.015, horizon=30, period_ticks=10, force_limit=20.0)
    t = get_task("balance")
    plant = CartPolePlant(configuration="upright")
    # An iteration cap of 1: the first QP with the limit active is left unsolved; a cap of 0
    # (written past the constructor's check) is a failure too, never "solved in 0 iterations".
    for engine, solver, cap in (("native", "active_set", 1), ("python", "active_set", 1), ("native", "active_set", 0),
                                ("python", "active_set", 0)):
        c = MPCController(d, solver=solver)
        c.parameters[4] = float(cap)
        run = simulate(plant, c, reference=t.reference, duration=1.0, engine=engine, force_limit=20.0)
        assert run.status == "error" and run.end_time < 0.1, (engine, run.reason)
        why = f"the iteration cap {'of 1 was reached' if cap else '0 is below 1'} (code {CAP})"
        assert ("non-finite" in run.reason) if engine == "native" else (
            "did not solve the QP at t = " in run.reason and why in run.reason), run.reason
    with pytest.raises(ValueError, match="max_iterations must be a whole number of at least 1, got 0"):
        MPCController(d, solver="active_set", max_iterations=0)
    assert MPCController(d).parameters[4] == iteration_cap(30)


def test_ipmj_run_takes_the_mpc_in_every_configuration_and_task(tmp_path, capsys):
    import json

    from ipmj.cli import main

    for configuration in ("hanging", "upright"):
        for task_name in ("position", "velocity", "balance"):
            assert main(["run", "--controller", "mpc", "--task", task_name, "--configuration", configuration,
                         "--duration", "3", "--out", str(tmp_path)]) == 0
    results = [json.loads(p.read_text()) for p in tmp_path.glob("*.json")]
    assert len(results) == 6 and all(r["status"] == "completed" for r in results)
    for r in results:
        assert all(m["peak_force"] <= 20.0 for m in r["measures"].values() if m)


def test_scaling_every_weight_leaves_the_plan_unchanged():
    # Why the tuned MPC fixes the force's weight (ipmj.mpc.plugin.R_WEIGHT): the condensed QP of
    # (c Q, c q_integral, c R) is c times that of (Q, q_integral, R), the Riccati terminal cost
    # too, so its minimiser, the forces, are the same (here to 1e-7 N with the limit active: the
    # Riccati solution and the Hessian round at the weights' spread of eleven decades).
    lin = linearise(TABLE_I, "upright")
    z0 = np.array([0.2, -0.5, -0.3, 0.4, 0.01])
    plans = []
    for c in (1.0, 1e-3, 250.0):
        d = design_mpc(lin, velocity=False, q_diag=(66.7 * c, 6.67 * c, 1.53e7 * c, 1.2e4 * c), q_integral=66.7 * c,
                       r=c, horizon=30, period_ticks=10, force_limit=20.0)
        u = np.zeros(30)
        assert solve_box_qp(d.H.ravel(), d.G @ z0, np.full(30, -20.0), np.full(30, 20.0), u,
                            np.zeros(workspace_size(30)), 200) > 0
        plans.append(u)
    assert np.max(np.abs(plans[0])) == pytest.approx(20.0)  # the limit is active
    for other in plans[1:]:
        np.testing.assert_allclose(other, plans[0], rtol=0, atol=1e-7)


def test_ipmj_run_gives_the_mpc_its_shipped_tuned_gains_unless_told():
    from ipmj.gains.sets import default_gain_set, plugin_gains
    from ipmj.mpc.plugin import MPC
    from ipmj.gains.plugins import check_gains
    from ipmj.runs.scenario import Scenario

    s = Scenario(controller="mpc", task="position", configuration="hanging")
    assert s.gains == default_gain_set("mpc") == "tuned"
    shipped = plugin_gains("mpc", "hanging", "position")
    assert set(shipped) == {t.name for t in MPC.tunable_parameters}
    assert check_gains("mpc", shipped, task="position", configuration="hanging")["horizon"] == int(shipped["horizon"])


@pytest.mark.parametrize("force_limit, planned", [(10.0, 10.0), (np.inf, 20.0)])
def test_the_mpc_plans_with_the_runs_actuator_limit(force_limit, planned):
    # The constraint is the plant's force box (a run without a limit: the motor's 20 N).
    from ipmj.runs.scenario import Scenario, scenario_run

    s = Scenario(controller="mpc", task="position", configuration="hanging", force_limit=force_limit, duration=0.5)
    controller = scenario_run(s).controller
    assert controller.design.force_limit == planned
    lo, hi = controller.parameters[-2 * controller.design.horizon:].reshape(2, -1)
    assert np.all(lo == -planned) and np.all(hi == planned)  # the compiled step's box, too


def test_an_mpc_run_logs_its_tuned_gains_and_replays_with_difference_0(tmp_path, capsys):
    # As a family's: `ipmj run --controller mpc` (its shipped tuned gains, the limit active),
    # its log records the gains it ran, and `ipmj replay` re-simulates it exactly.
    from ipmj import log
    from ipmj.cli import main
    from ipmj.gains.sets import plugin_gains

    assert main(["run", "--controller", "mpc", "--task", "position", "--configuration", "upright", "--duration", "1",
                 "--out", str(tmp_path)]) == 0
    assert "mpc (tuned gains), task position" in capsys.readouterr().out
    (mcap,) = tmp_path.glob("*.mcap")
    logged = log.read(mcap)
    assert logged.metadata["scenario"]["gains"] == "tuned"
    assert logged.metadata["gains"] == plugin_gains("mpc", "upright", "position")
    assert max(abs(logged.force_applied)) == pytest.approx(20.0)
    assert main(["replay", str(mcap)]) == 0
    assert "largest difference from the logged trajectory: 0" in capsys.readouterr().out


def _floor_tool():
    """tools/mpc_settling_floor.py as a module (tools/ is not a package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "tools" / "mpc_settling_floor.py"
    spec = importlib.util.spec_from_file_location("mpc_settling_floor", path)
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    return tool


def test_the_settling_floor_tool_runs_and_no_mpc_beats_the_certified_lower_bound(capsys):
    # tools/mpc_settling_floor.py (the goal's question: the MPC tuned for settling alone), in
    # its quick mode: whatever it finds cannot settle faster than the bound's certified floor,
    # and its ratios are the settling times over the time-optimal bound.
    tool = _floor_tool()
    (r,) = tool.main(["--quick", "--tables", "IV"])
    assert r["evaluations"] > 0 and r["best_s"] is not None
    assert r["lower_bound_s"] <= r["best_s"] and r["lower_bound_s"] <= r["shipped_tuned_s"]
    assert r["best_ratio"] == pytest.approx(r["best_s"] / r["bound_s"], rel=1e-12)
    assert r["shipped_ratio"] == pytest.approx(r["shipped_tuned_s"] / r["bound_s"], rel=1e-12)
    for (name, lo, hi, _), v in zip(tool.BOX, r["best_gains"].values()):
        assert lo <= v <= hi, name
    assert "Table IV (hanging position): time-optimal bound 0.235 s" in capsys.readouterr().out


@pytest.mark.parametrize("table_id", ["IV", "X"])
def test_the_shipped_settling_floor_is_what_its_gains_settle_in(table_id):
    # ipmj/mpc/settling_floor.json (the report cites it): its best gains, run again, settle the
    # table's nominal step in the settling time it records (on this machine to the tick; the
    # settling time is a whole number of 1 ms ticks), under the bound it records.
    from ipmj.bounds import BoundSpec
    from ipmj.bounds.cache import bound
    from ipmj.experiments.tables import FORCE_LIMIT, TABLES
    from ipmj.mpc import settling_floor

    tool = _floor_tool()
    (r,) = [r for r in settling_floor.load()["results"] if r["table"] == table_id]
    t = TABLES[table_id]
    b = bound(BoundSpec(t.task, t.primary_configuration, force_limit=FORCE_LIMIT, condition="nominal"))
    assert r["bound_s"] == b["settling_time"] and r["lower_bound_s"] == b["lower"]
    assert tool.settling(table_id, r["best_gains"]) == pytest.approx(r["best_s"], abs=1e-9)
    assert r["lower_bound_s"] <= r["best_s"] and r["best_ratio"] == pytest.approx(r["best_s"] / r["bound_s"])
    assert tool.settling(table_id, None) == pytest.approx(r["shipped_tuned_s"], abs=1e-9)
