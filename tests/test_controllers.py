"""Controllers: LQR against python-control, PID, the factory, purity (issue 4)."""

import ast
import pathlib

import control
import numpy as np
import pytest

from ipmj import paper
from ipmj.controllers.factory import FAMILIES, build_controller, channels_for, paper_gains
from ipmj.controllers.lqr import LQRController, lqr_design, reference_gain
from ipmj.controllers.pid import PID, LoopSum, loop_sign
from ipmj.dynamics import linearise
from ipmj.params import TABLE_I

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
    assert len(list(CONTROLLERS_DIR.glob("*.py"))) >= 8
    assert offenders == []


@pytest.mark.parametrize("configuration", ["upright", "hanging"])
def test_lqr_gain_equals_python_control_and_is_hurwitz(configuration):
    lin = linearise(TABLE_I, configuration)
    design = lqr_design(lin, paper.LQR_Q_DIAG, paper.LQR_R)
    k_ref, p_ref, _ = control.lqr(control.ss(lin.A, lin.B, lin.C, lin.D), np.diag(paper.LQR_Q_DIAG), paper.LQR_R)
    assert np.allclose(design.K, np.ravel(k_ref), rtol=1e-12, atol=0)
    assert np.allclose(design.P, p_ref, rtol=1e-12, atol=0)
    acl = lin.A - lin.B @ design.K[None, :]
    assert np.max(np.real(np.linalg.eigvals(acl))) < -0.1
    # The Riccati equation (10) holds.
    p, q, r = design.P, np.diag(paper.LQR_Q_DIAG), paper.LQR_R
    residual = lin.A.T @ p + p @ lin.A - p @ lin.B @ lin.B.T @ p / r + q
    assert np.max(np.abs(residual)) < 1e-8 * np.max(np.abs(p))
    # K[2] is always sqrt(Q33/R) for this plant (x is a pure double integrator of the input).
    assert abs(design.K[2]) == pytest.approx(np.sqrt(230 / 1.5), rel=1e-9)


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
    with pytest.raises(ValueError, match="controller must be one of"):
        build_controller("mpc", {}, task_name="position", configuration="upright")
    with pytest.raises(ValueError, match="gain set is for 'pid', not 'lqr'"):
        build_controller("lqr", {"family": "pid"}, task_name="position", configuration="upright")
    with pytest.raises(ValueError, match="unknown channel 'yaw'"):
        build_controller("pid", {"family": "pid", "channels": {"yaw": {"kp": 1, "ki": 0, "kd": 0}}},
                         task_name="position", configuration="upright")
