"""The MPC's box-QP solver on the tuner's own designs, against a long-double reference (issue 46).

The reference is an independent primal active-set method in numpy's ``longdouble`` (x87
extended precision, epsilon 1.1e-19; it refactors the free block from scratch every iteration
and starts cold), so it resolves the multipliers' signs some three decades below float64's
rounding. The designs: the settling-only tune's Table X design of 22 December 2026 (its
Hessian's condition number about 7e12: an absolute multiplier tolerance kept bounds that should
leave there, and its warm and cold starts disagreed by up to 40 N in the first force) and the
six shipped tuned MPC designs (``ipmj/tuned_gains.json``).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from ipmj.mpc.box_qp import (CAP, NOT_POSITIVE_DEFINITE, TOLERANCE, iteration_cap, kkt_residual,
                             solve_box_qp)
from ipmj.mpc.layout import workspace_size
from ipmj.mpc.plugin import MPC
from ipmj.plant.parameters import TABLE_I

LD = np.longdouble
#: The settling-only tune's Table X gains as first shipped (ipmj/mpc/settling_floor.json, 22
#: December 2026): 90 steps of 20 ms, weights over twelve decades.
ILL_GAINS = {"q_theta": 0.5949252097007786, "q_theta_dot": 388079.1196598989, "q_x": 2345632235.984489,
             "q_x_dot": 0.8658775265826554, "q_integral": 0.00010207181833825781, "horizon": 90, "period_ticks": 20}
#: Where the forces of the ill-conditioned design are known to (N): its face solves lose about
#: cond(H) * eps relative accuracy on the plan's tail; the first force, which the tick applies,
#: is far better determined. 5e-5 of the 20 N limit; the old solver missed it by 40 N.
ILL_FIRST_FORCE_TOL = 1e-3
#: The same on the tuned designs (condition numbers up to about 1e4).
TUNED_FORCE_TOL = 1e-9


def _design(task: str, configuration: str, gains: dict):
    c = MPC(task=task, configuration=configuration, params=TABLE_I, control_period=0.001, gains=gains,
            force_limit=20.0)
    return c.design


def _tuned_designs():
    from pathlib import Path

    gains = json.loads((Path(__file__).resolve().parents[1] / "ipmj" / "tuned_gains.json").read_text())["gains"]["mpc"]
    return [(task, configuration, gains[configuration][task]) for configuration in ("hanging", "upright")
            for task in ("position", "velocity", "balance")]


def _chol_solve(a, b):
    """``a x = b`` for a symmetric positive definite ``a``, in long double (Cholesky)."""
    n = len(a)
    low = np.zeros((n, n), dtype=LD)
    for j in range(n):
        s = a[j, j] - low[j, :j] @ low[j, :j]
        assert s > 0
        low[j, j] = np.sqrt(s)
        low[j + 1:, j] = (a[j + 1:, j] - low[j + 1:, :j] @ low[j, :j]) / low[j, j]
    y = np.zeros(n, dtype=LD)
    for i in range(n):
        y[i] = (b[i] - low[i, :i] @ y[:i]) / low[i, i]
    x = np.zeros(n, dtype=LD)
    for i in range(n - 1, -1, -1):
        x[i] = (y[i] - low[i + 1:, i] @ x[i + 1:]) / low[i, i]
    return x


def reference(H, g, lo, hi):
    """The box QP's minimiser in long double, from a cold start (module docstring): (u, at
    bound: -1, 0, +1 per coordinate)."""
    H, g, lo, hi = (np.asarray(a, dtype=LD) for a in (H, g, lo, hi))
    u = np.zeros(g.size, dtype=LD)
    state = np.zeros(g.size, dtype=int)
    eps = np.finfo(LD).eps
    for _ in range(20 * g.size):
        free = np.flatnonzero(state == 0)
        d = np.zeros_like(u)
        if free.size:
            d[free] = _chol_solve(H[np.ix_(free, free)], -(H @ u + g)[free])
        alpha, block = LD(1), -1
        for i in free:
            r = (lo[i] - u[i]) / d[i] if d[i] < 0 else (hi[i] - u[i]) / d[i] if d[i] > 0 else LD(np.inf)
            if r < alpha:
                alpha, block = r, i
        u = u + alpha * d
        if block >= 0:
            u[block], state[block] = (lo[block], -1) if d[block] < 0 else (hi[block], 1)
            continue
        grad = H @ u + g
        multiplier = np.where(state < 0, grad, -grad)
        candidates = (state != 0) & (multiplier < -64 * eps * (np.abs(g) + np.abs(H) @ np.abs(u)))
        if not candidates.any():
            return u, state
        state[int(np.argmin(np.where(candidates, multiplier, 0)))] = 0
    raise AssertionError("the reference did not converge")


def _qps(design, count: int, seed: int):
    """``count`` QPs of ``design`` whose box binds: ``g = G z_0`` at random initial errors of
    a move's size, each with a warm start drawn in the box."""
    rng = np.random.default_rng(seed)
    nz, n = design.A.shape[0], design.horizon
    scale = np.array([0.3, 2.0, 0.3, 1.0, 0.05])[:nz]
    out = []
    while len(out) < count:
        z0 = rng.normal(size=nz) * scale
        g = design.G @ z0
        if np.max(np.abs(design.L @ z0)) > design.force_limit:  # the box acts
            out.append((g, rng.uniform(-design.force_limit, design.force_limit, n)))
    return out


def _solve(H, g, lo, hi, start, tolerance=TOLERANCE):
    u = np.array(start, dtype=float)
    iterations = solve_box_qp(H.ravel(), g, lo, hi, u, np.zeros(workspace_size(g.size)), iteration_cap(g.size),
                              tolerance)
    return u, iterations


def test_the_ill_conditioned_designs_cold_and_warm_solutions_are_the_long_double_minimisers():
    d = _design("balance", "upright", ILL_GAINS)
    assert np.linalg.cond(d.H) > 1e12  # the tuner's own range reaches this
    n = d.horizon
    lo, hi = np.full(n, -20.0), np.full(n, 20.0)
    for g, warm in _qps(d, 5, seed=46):
        want, state = reference(d.H, g, lo, hi)
        assert np.any(state != 0)
        for start in (np.zeros(n), warm):
            u, iterations = _solve(d.H, g, lo, hi, start)
            assert 0 < iterations < iteration_cap(n)
            assert abs(u[0] - float(want[0])) <= ILL_FIRST_FORCE_TOL
            # The same working set as the reference, and the optimality conditions met to
            # rounding (relative: kkt_residual does not saturate at the box).
            assert np.array_equal(np.where(u <= -20.0, -1, np.where(u >= 20.0, 1, 0)), state)
            assert kkt_residual(d.H, g, lo, hi, u) <= 1e-13


def test_a_loose_tolerance_keeps_bounds_that_should_leave_and_the_scaled_residual_sees_it():
    # What the relative tolerance and the scaled residual are for: at a tolerance of 1e-6 the
    # solver stops with bounds the long-double minimiser releases, its first force off by
    # newtons, and kkt_residual reads the violation it left (about the tolerance), where the
    # old residual read the box's 40 N at the right answer and the wrong one alike.
    d = _design("balance", "upright", ILL_GAINS)
    n = d.horizon
    lo, hi = np.full(n, -20.0), np.full(n, 20.0)
    worst_force, worst_residual = 0.0, 0.0
    for g, warm in _qps(d, 5, seed=46):
        want, _ = reference(d.H, g, lo, hi)
        for start in (np.zeros(n), warm):
            u, iterations = _solve(d.H, g, lo, hi, start, tolerance=1e-6)
            assert iterations > 0
            worst_force = max(worst_force, abs(u[0] - float(want[0])))
            worst_residual = max(worst_residual, kkt_residual(d.H, g, lo, hi, u))
    assert worst_force > 1.0 and 1e-7 < worst_residual <= 1e-6


@pytest.mark.parametrize("task, configuration, gains", _tuned_designs(), ids=lambda v: v if isinstance(v, str) else "")
def test_the_shipped_tuned_designs_solutions_are_the_long_double_minimisers(task, configuration, gains):
    d = _design(task, configuration, gains)
    n = d.horizon
    lo, hi = np.full(n, -20.0), np.full(n, 20.0)
    for g, warm in _qps(d, 3, seed=7):
        want, _ = reference(d.H, g, lo, hi)
        cold, _ = _solve(d.H, g, lo, hi, np.zeros(n))
        hot, _ = _solve(d.H, g, lo, hi, warm)
        scale = TUNED_FORCE_TOL * max(1.0, np.linalg.cond(d.H) / 1e4)
        assert np.max(np.abs(cold - want.astype(float))) <= scale
        assert np.max(np.abs(hot - want.astype(float))) <= scale
        assert kkt_residual(d.H, g, lo, hi, cold) <= 1e-13


def test_the_iteration_cap_grows_with_the_horizon_and_random_starts_stay_below_it():
    # A 150-step design (the settling-only search's longest horizon) from cold and random
    # warm starts: an active-set iteration moves one bound, so the cap must grow with n.
    assert iteration_cap(30) == 200 and iteration_cap(150) == 900
    d = _design("balance", "upright", {**ILL_GAINS, "horizon": 150, "period_ticks": 4})
    lo, hi = np.full(150, -20.0), np.full(150, 20.0)
    rng = np.random.default_rng(3)
    most = 0
    for g, warm in _qps(d, 10, seed=3):
        for start in (np.zeros(150), warm, rng.uniform(-20, 20, 150)):
            _, iterations = _solve(d.H, g, lo, hi, start)
            assert iterations > 0
            most = max(most, iterations)
    assert most > 200  # the old fixed cap would have failed these
    assert most <= iteration_cap(150) // 1.5


def test_failure_codes_are_never_success():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(20, 20))
    H, g = a @ a.T + np.eye(20), 100 * rng.normal(size=20)
    box = np.ones(20)
    for cap in (0, -3, 2):  # a cap below 1 is a failure, not "solved in 0 iterations"
        u = np.zeros(20)
        assert solve_box_qp(H.ravel(), g, -box, box, u, np.zeros(workspace_size(20)), cap) == CAP
    indefinite = -np.eye(20)
    assert solve_box_qp(indefinite.ravel(), g, -box, box, np.zeros(20), np.zeros(workspace_size(20)),
                        200) == NOT_POSITIVE_DEFINITE
    u = np.zeros(20)
    assert solve_box_qp(H.ravel(), g, -box, box, u, np.zeros(workspace_size(20)), 200) > 0


def test_the_scaled_residual_reads_relative_errors_and_does_not_saturate():
    # A 1e-6 relative error in a free coordinate's gradient reads about 1e-6, at any scale of
    # the problem, where the old residual (the projected step, N) saturated at the box.
    rng = np.random.default_rng(5)
    a = rng.normal(size=(8, 8))
    H = a @ a.T + np.eye(8)
    lo, hi = -np.ones(8), np.ones(8)
    for scale in (1.0, 1e6, 1e9):
        g = scale * rng.normal(size=8)
        u, iterations = _solve(H * scale, g, lo, hi, np.zeros(8))
        assert iterations > 0 and kkt_residual(H * scale, g, lo, hi, u) <= 1e-14
        free = np.flatnonzero(np.abs(u) < 1)
        wrong = u.copy()
        bump = np.zeros(8)
        bump[free[0]] = 1e-6
        # A gradient off by 1e-6 of its terms' size on one free coordinate.
        h = H * scale
        size = np.abs(g) + np.abs(h) @ np.abs(u)
        g2 = g + bump * size
        assert kkt_residual(h, g2, lo, hi, wrong) == pytest.approx(1e-6, rel=1e-3)
        # A coordinate pushed outside the box by 1e-3 of its width.
        out = u.copy()
        out[0] = hi[0] + 2e-3
        assert kkt_residual(h, g, lo, hi, out) >= 1e-3


def test_the_shipped_mpc_numbers_come_from_solved_qps(monkeypatch):
    # Issue 46's "done when": the shipped tuned MPC's six searches (every run of their cost:
    # nominal, the three noise seeds, the variation) and the settling-only study's gains, rerun
    # with the solver's tolerance ten times tighter, settle in the times they record.
    import importlib.util
    from pathlib import Path

    import ipmj.mpc.controller as controller
    from ipmj.mpc import settling_floor
    from ipmj.tuning.cost import evaluate_batch, tuning_runs

    monkeypatch.setattr(controller, "TOLERANCE", TOLERANCE / 10)
    root = Path(__file__).resolve().parents[1]
    shipped = json.loads((root / "ipmj" / "tuned_gains.json").read_text())
    batch, want = [], []
    for configuration in ("hanging", "upright"):
        for task in ("position", "velocity", "balance"):
            record = shipped["search"]["mpc"][configuration][task]
            runs = tuning_runs("mpc", configuration, task, horizon=record["horizon_s"])
            assert len(runs) == len(record["indices"])
            gains = shipped["gains"]["mpc"][configuration][task]
            batch += [(scenario, gains) for scenario, _ in runs]
            want += [record["indices"][name]["settling_time"] for name in record["indices"]]
    got = [info.get("settling_time") for _, info in evaluate_batch(batch)]
    assert got == pytest.approx(want, abs=1e-9)
    path = root / "tools" / "mpc_settling_floor.py"
    spec = importlib.util.spec_from_file_location("mpc_settling_floor", path)
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    for r in settling_floor.load()["results"]:
        assert tool.settling(r["table"], r["best_gains"]) == pytest.approx(r["best_s"], abs=1e-9), r["table"]


def test_an_osqp_answer_that_misses_the_optimality_conditions_is_an_error():
    # OSQP may stop "solved" far from the minimiser on an ill-conditioned design: the Python
    # engine's tick checks its answer by the scaled residual and refuses it (here an answer of
    # all zeros, where the limit binds).
    import types

    from ipmj.mpc.controller import MPCController

    d = _design("balance", "upright", _tuned_designs()[5][2])
    c = MPCController(d, solver="osqp")
    info = types.SimpleNamespace(status="solved", iter=7)
    c._osqp = types.SimpleNamespace(update=lambda **k: None, warm_start=lambda **k: None,
                                    solve=lambda **k: types.SimpleNamespace(info=info, x=np.zeros(d.horizon)))
    with pytest.raises(RuntimeError, match=r"OSQP's answer misses the optimality conditions by .* \(relative; at "
                                           r"most 1e-06 allowed\) after 7 iterations"):
        c(0.0, np.zeros(4), 0.3)
