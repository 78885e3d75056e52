"""Controllers: LQR against the Riccati equation and closed forms, PID, building from gain sets, purity
(issues 4 and 9)."""

import ast
import pathlib

import control
import numpy as np
import pytest

from ipmj.paper import printed as paper
from ipmj.gains.build import build_controller
from ipmj.gains.sets import FAMILIES, channels_for, paper_gains
from ipmj.controllers.lqr import LQRController, lqr_design, reference_gain
from ipmj.controllers.pid import PID, LoopSum, loop_sign
from ipmj.plant.equations import LinearModel, linearise
from ipmj.plant.parameters import TABLE_I

CONTROLLERS_DIR = pathlib.Path(__file__).resolve().parents[1] / "ipmj" / "controllers"


def test_no_controller_module_imports_mujoco():
    offenders = []
    for path in sorted(CONTROLLERS_DIR.glob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            if any(n == "mujoco" or n.startswith("mujoco.") or n.startswith("dm_control") for n in names):
                offenders.append(path.name)
    assert {p.stem for p in CONTROLLERS_DIR.glob("*.py")} >= {"__init__", "base", "pid", "lqr", "mrac", "fuzzy",
                                                              "hybrid"}
    assert offenders == []


def test_controllers_hold_control_laws_only():
    # Gain sets and the building of controllers from them live above (ipmj.gains.sets,
    # ipmj.gains.build): a controller module imports only other controllers and, for LQR's
    # design, the linear model; the MPC, its condensed QP and its solver (ipmj.mpc); the
    # energy swing-up, the plant's physical parameters (ipmj.plant.parameters, below the dynamics).
    allowed = ("ipmj.controllers", "ipmj.plant.equations", "ipmj.mpc", "ipmj.plant.parameters")
    imports = {}
    for path in sorted(CONTROLLERS_DIR.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module] if isinstance(node, ast.ImportFrom) and node.module else [])
            for mod in mods:
                if mod.split(".")[0] == "ipmj" and not mod.startswith(allowed):
                    imports.setdefault(path.name, []).append(mod)
    assert imports == {}
    assert not (CONTROLLERS_DIR / "factory.py").exists() and not (CONTROLLERS_DIR / "defaults.py").exists()


def _check_riccati_solution(a, b, q, r, design):
    """The design solves the continuous algebraic Riccati equation, independently of how."""
    p, k = design.P, design.K
    rinv_bt = np.linalg.solve(np.atleast_2d(r), b.T)
    terms = (a.T @ p, p @ a, p @ b @ rinv_bt @ p, q)
    residual = terms[0] + terms[1] - terms[2] + terms[3]
    assert np.max(np.abs(residual)) <= 1e-9 * max(np.max(np.abs(t)) for t in terms)
    assert np.max(np.abs(p - p.T)) <= 1e-12 * np.max(np.abs(p))
    assert np.min(np.linalg.eigvalsh(0.5 * (p + p.T))) > 0  # positive definite
    assert np.allclose(k, (rinv_bt @ p).ravel(), rtol=1e-12, atol=1e-14 * np.max(np.abs(k)))
    eig = np.linalg.eigvals(a - b @ k.reshape(1, -1))
    assert np.max(eig.real) < 0
    assert np.allclose(np.sort_complex(eig), np.sort_complex(design.closed_loop_eigenvalues), rtol=1e-9)


def _plant(a, b) -> LinearModel:
    # A test plant of any size: lqr_design reads A and B only.
    a, b = np.atleast_2d(np.asarray(a, dtype=float)), np.asarray(b, dtype=float).reshape(-1, 1)
    n = a.shape[0]
    return LinearModel(A=a, B=b, C=np.eye(n), D=np.zeros((n, 1)), configuration="upright", params=TABLE_I)


@pytest.mark.parametrize("configuration", ["upright", "hanging"])
@pytest.mark.parametrize("q_diag,r", [(paper.LQR_Q_DIAG, paper.LQR_R),
                                      ((0.58, 1.8, 6453.3, 0.0495), 1.5),  # a tuned set: weights over 5 decades
                                      ((10.0, 1.0, 1.0, 1.0), 0.01)])
def test_lqr_design_solves_the_riccati_equation_and_is_hurwitz(configuration, q_diag, r):
    lin = linearise(TABLE_I, configuration)
    design = lqr_design(lin, q_diag, r)
    _check_riccati_solution(lin.A, lin.B, np.diag(q_diag), r, design)
    acl = lin.A - lin.B @ design.K[None, :]
    if (q_diag, r) == (paper.LQR_Q_DIAG, paper.LQR_R):
        assert np.max(np.real(np.linalg.eigvals(acl))) < -0.1
    # K[2] is always sqrt(Q33/R) for this plant (x is a pure double integrator of the input).
    assert abs(design.K[2]) == pytest.approx(np.sqrt(q_diag[2] / r), rel=1e-9)


@pytest.mark.parametrize("configuration", ["upright", "hanging"])
@pytest.mark.parametrize("q_diag,r", [(paper.LQR_Q_DIAG, paper.LQR_R), ((0.58, 1.8, 6453.3, 0.0495), 1.5)])
def test_lqr_design_is_python_controls_lqr_bit_for_bit(configuration, q_diag, r):
    # lqr_design solves the Riccati equation with SciPy (python-control's import costs a
    # second per worker); it must stay the gain python-control computes, to the last bit.
    import control

    lin = linearise(TABLE_I, configuration)
    k, p, _ = control.lqr(lin.A, lin.B, np.diag(q_diag), r)
    design = lqr_design(lin, q_diag, r)
    assert np.array_equal(design.K, np.asarray(k).ravel()) and np.array_equal(design.P, np.asarray(p))


@pytest.mark.parametrize("a,b,q,r", [(-1.0, 1.0, 1.0, 1.0), (2.0, 0.5, 3.0, 0.1), (0.0, -2.0, 5.0, 4.0),
                                     (10.0, 1.0, 1e-3, 1e3)])
def test_lqr_design_of_a_scalar_plant_is_the_closed_form(a, b, q, r):
    # x' = a x + b u, J = int q x^2 + r u^2: 2 a P - b^2 P^2 / r + q = 0, the positive root.
    design = lqr_design(_plant([[a]], [b]), [q], r)
    p = r * (a + np.sqrt(a * a + b * b * q / r)) / (b * b)
    assert design.P[0, 0] == pytest.approx(p, rel=1e-9)
    assert design.K[0] == pytest.approx(b * p / r, rel=1e-9)
    assert design.closed_loop_eigenvalues[0].real == pytest.approx(-np.sqrt(a * a + b * b * q / r), rel=1e-9)
    _check_riccati_solution(np.array([[a]]), np.array([[b]]), np.array([[q]]), r, design)


@pytest.mark.parametrize("q1,q2,r", [(1.0, 1.0, 1.0), (230.0, 180.0, 1.5), (4.0, 0.0, 0.25), (1e4, 1.0, 1e-2)])
def test_lqr_design_of_the_double_integrator_is_the_closed_form(q1, q2, r):
    # x1' = x2, x2' = u, Q = diag(q1, q2), R = r (the cart of every configuration):
    # K = [sqrt(q1/r), sqrt(q2/r + 2 sqrt(q1/r))], P12 = sqrt(q1 r), P22 = r K2, P11 = P12 K2.
    design = lqr_design(_plant([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0]), [q1, q2], r)
    k1, k2 = np.sqrt(q1 / r), np.sqrt(q2 / r + 2.0 * np.sqrt(q1 / r))
    assert design.K == pytest.approx([k1, k2], rel=1e-10)
    p12 = np.sqrt(q1 * r)
    assert design.P == pytest.approx(np.array([[p12 * k2, p12], [p12, r * k2]]), rel=1e-10)
    _check_riccati_solution(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), np.diag([q1, q2]), r,
                            design)


@pytest.mark.parametrize("configuration", ["upright", "hanging"])
def test_reference_gain_gives_zero_steady_state_error(configuration):
    lin = linearise(TABLE_I, configuration)
    k = lqr_design(lin, paper.LQR_Q_DIAG, paper.LQR_R).K
    n = reference_gain(lin, k, 2)
    closed = control.ss(lin.A - lin.B @ k[None, :], lin.B * n, np.array([[0, 0, 1.0, 0]]), 0)
    assert control.dcgain(closed) == pytest.approx(1.0, abs=1e-12)
    t = np.linspace(0, 20, 4001)
    resp = control.step_response(closed, t)
    assert abs(1.0 - resp.outputs[-1]) < 1e-6
    # For the velocity there is no N: the closed loop's DC gain to x_dot is zero.
    assert reference_gain(lin, k, 3) == np.inf


@pytest.mark.parametrize("configuration", ["upright", "hanging"])
def test_quadratic_cost_of_initial_response_equals_x0_P_x0(configuration):
    lin = linearise(TABLE_I, configuration)
    design = lqr_design(lin, paper.LQR_Q_DIAG, paper.LQR_R)
    x0 = np.array([0.1, -0.2, 0.3, 0.05])
    acl = lin.A - lin.B @ design.K[None, :]
    t = np.linspace(0.0, 30.0, 300001)
    resp = control.initial_response(control.ss(acl, np.zeros((4, 1)), np.eye(4), 0), t, x0)
    x = resp.states.T
    u = -x @ design.K
    integrand = np.einsum("ij,jk,ik->i", x, design.Q, x) + design.R * u**2
    measured = np.trapezoid(integrand, t)
    assert measured == pytest.approx(x0 @ design.P @ x0, rel=1e-3)


def test_lqr_controller_laws():
    k = np.array([1.0, 2.0, 3.0, 4.0])
    c = LQRController(k, N=3.0)
    s = np.array([0.1, 0.2, 0.3, 0.4])
    assert c(0.0, s, 0.5) == pytest.approx(-(k @ s) + 1.5, abs=1e-15)
    v = LQRController(k, task_output="velocity", sample_time=0.01)
    u0 = v(0.0, s, 0.2)
    assert u0 == pytest.approx(-(k @ (s - [0, 0, 0.0, 0.2])), abs=1e-15)
    u1 = v(0.01, s, 0.2)  # the reference position has advanced by r dt
    assert u1 == pytest.approx(-(k @ (s - [0, 0, 0.002, 0.2])), abs=1e-15)
    with pytest.raises(ValueError, match="K must be 4 finite numbers"):
        LQRController([1.0, np.nan, 0.0, 0.0])


def test_pid_discrete_law_filter_and_anti_windup():
    pid = PID(kp=2.0, ki=10.0, kd=0.5, output_index=2, sample_time=0.01, derivative_filter_time=0.0)
    errors = [1.0, 0.5, 0.25, -0.5]
    integral, prev = 0.0, None
    for e in errors:
        u = pid.update(e)
        integral += e * 0.01
        d = 0.0 if prev is None else (e - prev) / 0.01
        prev = e
        assert u == pytest.approx(2.0 * e + 10.0 * integral + 0.5 * d, abs=1e-12)
    # Filtered derivative: a unit ramp of the error gives a derivative approaching 1.
    pid = PID(kp=0.0, ki=0.0, kd=1.0, output_index=2, sample_time=0.001, derivative_filter_time=0.01)
    outs = [pid.update(0.001 * k) for k in range(200)]
    assert outs[0] == 0.0 and outs[10] < 0.7 and outs[-1] == pytest.approx(1.0, abs=1e-3)
    # Anti-windup: with a saturated output the integrator stops growing.
    sat = PID(kp=1.0, ki=100.0, kd=0.0, output_index=2, sample_time=0.01, output_limit=2.0)
    for _ in range(100):
        u = sat.update(1.0)
    assert u == 2.0 and sat.integral < 0.05
    with pytest.raises(ValueError, match="sample_time must be positive, got 0"):
        PID(kp=1, ki=0, kd=0, output_index=2, sample_time=0)
    with pytest.raises(ValueError, match="output_index must be 0, 1, 2 or 3, got 7"):
        PID(kp=1, ki=0, kd=0, output_index=7)


def test_loop_sum_signs_match_state_feedback():
    # P loops on angle and position with the LQR gains reproduce u = -K x (angle and
    # position terms) with the configuration's sign.
    for configuration in ("upright", "hanging"):
        k = lqr_design(linearise(TABLE_I, configuration), paper.LQR_Q_DIAG, paper.LQR_R).K
        sign = loop_sign(configuration)
        loops = [(PID(kp=abs(k[0]), ki=0, kd=0, output_index=0), sign, False),
                 (PID(kp=abs(k[2]), ki=0, kd=0, output_index=2), sign, True)]
        c = LoopSum(loops, name="pid")
        s = np.array([0.05, 0.0, 0.1, 0.0])
        assert c(0.0, s, 0.0) == pytest.approx(-(k[0] * s[0] + k[2] * s[2]), rel=1e-12)


def test_channels_for_tasks():
    assert channels_for("position", "hanging") == ("position",)
    assert channels_for("velocity", "hanging") == ("velocity",)
    assert channels_for("balance", "hanging") == ("angle", "position")
    assert channels_for("position", "upright") == ("angle", "position")
    assert channels_for("velocity", "upright") == ("angle", "velocity")


@pytest.mark.parametrize("family", FAMILIES)
def test_paper_gains_are_verbatim(family):
    g = paper_gains(family, "position", "hanging")
    if family == "lqr":
        assert g["K"] == [2.0960, -1.2221, 12.3828, 12.7813]
        return
    ch = g["channels"]["position"]
    pid = ch["adaptive"] if family == "hybrid" else ch
    assert (pid["kp"], pid["ki"], pid["kd"]) == (0.6, 16, 10)
    b = paper_gains(family, "balance", "upright")["channels"]
    angle = b["angle"]["adaptive"] if family == "hybrid" else b["angle"]
    assert (angle["kp"], angle["ki"], angle["kd"]) == (6.9, 0.009, 1.4)
    v = paper_gains(family, "velocity", "hanging")["channels"]["velocity"]
    v = v["adaptive"] if family == "hybrid" else v
    assert (v["kp"], v["ki"], v["kd"]) == (10, 8.9, 0.009)


def test_build_controller_refuses_bad_input():
    with pytest.raises(ValueError, match="controller 'smc' is neither one of hybrid"):
        build_controller("smc", {}, task_name="position", configuration="upright")
    with pytest.raises(ValueError, match="gain set is for 'pid', not 'lqr'"):
        build_controller("lqr", {"family": "pid"}, task_name="position", configuration="upright")
    with pytest.raises(ValueError, match="unknown channel 'yaw'"):
        build_controller("pid", {"family": "pid", "channels": {"yaw": {"kp": 1, "ki": 0, "kd": 0}}},
                         task_name="position", configuration="upright")
