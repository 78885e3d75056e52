"""The ``design`` gain set: the paper's LQR procedure (eqs. 8-11, its Q and R) on the correct
linear model of each configuration, checked against independent references (issue 14, item 1)."""

from __future__ import annotations

import json

import control
import numpy as np
import pytest

from ipmj.paper import printed as paper
from ipmj.gains.build import build_controller, lqr_law
from ipmj.cli import main
from ipmj.gains.sets import FAMILIES, GAIN_SETS, check_gain_set, resolve
from ipmj.plant.parameters import TABLE_I
from ipmj.runs.scenario import Scenario, run_scenario

CONFIGS = ("upright", "hanging")
DT = 0.001


def independent_linear_model(configuration: str) -> tuple[np.ndarray, np.ndarray]:
    """A, B at theta = 0 from the Lagrangian of docs/design.md, written out here: with
    ``c = cos q0`` (+1 upright, -1 hanging), ``H = [[M+m, m l c], [m l c, m l^2 + J]]`` and
    ``H [x'', theta''] = [F, m g l c theta]``."""
    p = TABLE_I
    c = 1.0 if configuration == "upright" else -1.0
    h = np.array([[p.M + p.m, p.m * p.l * c], [p.m * p.l * c, p.m * p.l ** 2 + p.bob_inertia]])
    hi = np.linalg.inv(h)
    stiff = p.m * p.g * p.l * c
    a = np.zeros((4, 4))
    a[0, 1] = a[2, 3] = 1.0
    a[1, 0] = hi[1, 1] * stiff
    a[3, 0] = hi[0, 1] * stiff
    b = np.array([[0.0], [hi[1, 0]], [0.0], [hi[0, 0]]])
    return a, b


def design(configuration: str, task: str = "position") -> tuple[np.ndarray, float]:
    gains = resolve("lqr", "design", task, configuration)
    k, n = lqr_law(configuration, TABLE_I, gains.lqr, "position")
    return np.asarray(k), n


def test_design_is_a_gain_set_only_lqr_has():
    assert GAIN_SETS == ("paper", "design", "tuned")
    g = resolve("lqr", "design", "balance", "upright")
    assert g.lqr.Q_diag == paper.LQR_Q_DIAG == (1.0, 9.0, 230.0, 180.0) and g.lqr.R == paper.LQR_R == 1.5
    for family in FAMILIES:
        if family == "lqr":
            continue
        with pytest.raises(ValueError, match=r"^gain set 'design' exists only for lqr: the paper gives only numbers "
                                             rf"for .*{family}.* \(use paper or tuned\)") as info:
            resolve(family, "design", "position", "hanging")
        assert "\n" not in str(info.value)
        with pytest.raises(ValueError, match="exists only for lqr"):
            Scenario(controller=family, task="position", gains="design")
    assert check_gain_set("design") == "design"  # without a family: only the name is checked


@pytest.mark.parametrize("configuration", CONFIGS)
def test_K_is_the_riccati_solution_of_the_configurations_model(configuration):
    a, b = independent_linear_model(configuration)
    q, r = np.diag(paper.LQR_Q_DIAG), np.array([[paper.LQR_R]])
    k_ref, _s, _e = control.lqr(a, b, q, r)
    k, _n = design(configuration)
    np.testing.assert_allclose(k, np.asarray(k_ref).ravel(), rtol=1e-9, atol=0)
    # The printed K is not it (erratum 4): only its position entry, sqrt(230 / 1.5) in size.
    assert not np.allclose(k, paper.K_REPORTED, rtol=1e-2)
    assert abs(k[2]) == pytest.approx((230 / 1.5) ** 0.5, rel=1e-9)
    assert np.all(np.linalg.eigvals(a - b @ k.reshape(1, 4)).real < 0)


@pytest.mark.parametrize("configuration", CONFIGS)
def test_N_is_equation_11_and_its_closed_form(configuration):
    a, b = independent_linear_model(configuration)
    k, n = design(configuration)
    c = np.array([[0.0, 0.0, 1.0, 0.0]])
    eq11 = -1.0 / (c @ np.linalg.solve(a - b @ k.reshape(1, 4), b)).item()
    assert n == pytest.approx(eq11, rel=1e-9)
    # At rest at x = r with theta = 0 the force is 0, so -K x + N r = 0: N is K's position entry.
    assert n == pytest.approx(k[2], rel=1e-9)


@pytest.mark.parametrize("configuration", CONFIGS)
def test_closed_loop_step_on_the_linear_model(configuration):
    a, b = independent_linear_model(configuration)
    k, n = design(configuration)
    acl, bcl = a - b @ k.reshape(1, 4), b * n
    c = np.array([[0.0, 0.0, 1.0, 0.0]])
    closed = control.ss(acl, bcl, c, 0.0)
    assert np.asarray(control.dcgain(closed)).item() == pytest.approx(1.0, abs=1e-9)
    t = np.arange(0.0, 60.0, 0.01)
    resp = control.step_response(closed, T=t)
    y = np.asarray(resp.outputs).ravel()
    assert y[-1] == pytest.approx(1.0, abs=1e-9)

    # Our LQR controller (built from the design gain set) on the ZOH model of the plant, one
    # tick at a time, against python-control's own discrete closed loop.
    reference, steps = 0.3, 8000
    ctrl = build_controller("lqr", resolve("lqr", "design", "position", configuration),
                            task_name="position", configuration=configuration)
    plant_d = control.c2d(control.ss(a, b, np.eye(4), 0.0), DT, method="zoh")
    ad, bd = np.asarray(plant_d.A), np.asarray(plant_d.B)
    x = np.zeros(4)
    ours = np.empty(steps)
    for i in range(steps):
        u = ctrl(i * DT, x, reference)
        x = ad @ x + bd[:, 0] * u
        ours[i] = x[2]
    loop_d = control.ss(ad - bd @ k.reshape(1, 4), bd * n, c, 0.0, DT)
    ref = control.forced_response(loop_d, T=np.arange(steps + 1) * DT, U=np.full(steps + 1, reference))
    np.testing.assert_allclose(ours, np.asarray(ref.outputs).ravel()[1:], rtol=0, atol=1e-9)
    assert ours[-1] == pytest.approx(reference, abs=1e-4)


@pytest.mark.parametrize("configuration", CONFIGS)
def test_cli_runs_the_design_lqr_on_both_configurations(configuration, tmp_path, capsys):
    code = main(["run", "--controller", "lqr", "--gains", "design", "--task", "position",
                 "--configuration", configuration, "--duration", "8", "--out", str(tmp_path)])
    assert code == 0
    assert f"lqr (design gains), task position, nominal, {configuration}: completed" in capsys.readouterr().out
    (result_file,) = tmp_path.glob("*.json")
    data = json.loads(result_file.read_text())
    assert data["scenario"]["gains"] == "design"
    assert data["measures"]["cart position"]["settling_time"] is not None
    run = run_scenario(Scenario("lqr", "position", configuration=configuration, gains="design", duration=8))
    assert run.metadata["gains"] == {"family": "lqr", "Q_diag": list(paper.LQR_Q_DIAG), "R": paper.LQR_R}


def test_cli_refuses_design_for_other_families_in_one_line(tmp_path, capsys):
    code = main(["run", "--controller", "pid", "--gains", "design", "--out", str(tmp_path)])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "gain set 'design' exists only for lqr" in err
    assert not list(tmp_path.iterdir())
