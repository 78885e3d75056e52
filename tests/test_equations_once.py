"""The equations of motion written once (issue 41, item 2): every form comes from
``ipmj.plant.equations.lagrange_terms`` and equals MuJoCo.

The forms: numpy (``accelerations``), CasADi (``ipmj.bounds.model``), numba
(``ipmj.identification.model``) and the regressors (``regressors``, the identification's
equation error). Each is checked against MuJoCo's ``qacc`` on a compiled MJCF, on Table I, with
friction, and with the pendulum's mass spread along its rod (``rod_fraction``). Tolerances are
relative to the larger of 1 and the acceleration (rad/s^2, m/s^2): 1e-12.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from ipmj.bounds.model import state_derivative as casadi_derivative
from ipmj.identification import model as identification_model
from ipmj.plant import equations
from ipmj.plant.mjcf import CartPolePlant, build_xml
from ipmj.plant.parameters import TABLE_I

PLANTS = {
    "table_i": TABLE_I,
    "damped": TABLE_I.replace(cart_damping=0.3, pivot_damping=0.01),
    "rod_half": TABLE_I.replace(rod_fraction=0.5),
    "uniform_rod_damped": TABLE_I.replace(rod_fraction=1.0, cart_damping=0.2, pivot_damping=0.005),
}
TOL = 1e-12


def _states(n=200, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform([-math.pi, -8, -0.5, -3], [math.pi, 8, 0.5, 3], (n, 4)), rng.uniform(-20, 20, n)


def _mujoco_accelerations(params, configuration, states, forces):
    plant = CartPolePlant(params, configuration=configuration)
    out = np.empty((len(states), 2))
    for i, (state, force) in enumerate(zip(states, forces)):
        plant.set_state(state)
        plant.data.ctrl[0] = force
        mujoco.mj_forward(plant.model, plant.data)
        out[i] = plant.data.qacc[plant.dof_theta], plant.data.qacc[plant.dof_x]
    return out


def _close(got, want):
    scale = np.maximum(1.0, np.abs(want))
    return float(np.max(np.abs(np.asarray(got) - want) / scale))


@pytest.mark.parametrize("configuration", ["upright", "hanging"])
@pytest.mark.parametrize("name", list(PLANTS))
def test_numpy_casadi_and_numba_forms_equal_mujoco(name, configuration):
    import casadi as ca

    params = PLANTS[name]
    states, forces = _states()
    want = _mujoco_accelerations(params, configuration, states, forces)
    assert _close(equations.accelerations(states, forces, params, configuration), want) < TOL
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u")
    f = ca.Function("f", [x, u], [casadi_derivative(x, u, params, configuration)])
    got = np.array([np.asarray(f(s, F)).ravel()[[1, 3]] for s, F in zip(states, forces)])
    assert _close(got, want) < TOL
    if params.rod_fraction == 0.0:  # the identification's model: a point bob with Table I's bob inertia
        q = equations.hinge_angle(states[:, 0], configuration)
        got = np.array([identification_model._derivative(qi, s[1], s[3], F, params.M, params.m, params.l, params.g,
                                                         params.cart_damping, params.pivot_damping, 0.0, 1e-3)
                        for qi, s, F in zip(q, states, forces)])
        assert _close(got, want) < TOL


@pytest.mark.parametrize("name", list(PLANTS))
def test_the_regressors_are_the_equations_linear_in_their_coefficients(name):
    # The rows the identification fits: sum_i k_i row_i is the force on the cart, and zero on
    # the hinge, at MuJoCo's accelerations.
    params = PLANTS[name]
    states, forces = _states(seed=1)
    acc = _mujoco_accelerations(params, "upright", states, forces)
    q = states[:, 0]
    cart, hinge = equations.regressors(np.sin(q), np.cos(q), states[:, 1], states[:, 3], acc[:, 1], acc[:, 0])
    k = equations.coefficients(params)
    cart_force = sum(getattr(k, n) * cart[n] for n in k._fields)
    hinge_torque = sum(getattr(k, n) * hinge[n] for n in k._fields)
    assert _close(cart_force, forces) < 1e-11 and float(np.max(np.abs(hinge_torque))) < 1e-11


def test_a_damping_of_zero_adds_no_term_and_the_point_bob_keeps_its_numbers():
    k = equations.coefficients(TABLE_I)
    assert k.first_moment == TABLE_I.m * TABLE_I.l and k.gravity_moment == TABLE_I.m * TABLE_I.g * TABLE_I.l
    assert k.hinge_inertia == TABLE_I.m * TABLE_I.l**2 + TABLE_I.bob_inertia
    # A zero damping multiplies nothing: an infinite speed leaves the acceleration finite.
    qdd, xdd = equations.lagrange_accelerations(0.0, 1.0, 0.0, math.inf, 1.0, k)
    assert math.isfinite(qdd) and math.isfinite(xdd)
    damped = equations.coefficients(TABLE_I.replace(cart_damping=0.1))
    assert math.isnan(equations.lagrange_accelerations(0.0, 1.0, 0.0, math.inf, 1.0, damped)[1]) is False


@pytest.mark.parametrize("fraction", [0.0, 0.4, 1.0])
def test_the_linearisation_and_the_lqr_design_follow_the_rod(fraction):
    from ipmj.controllers.lqr import lqr_design

    params = TABLE_I.replace(rod_fraction=fraction)
    for configuration in ("upright", "hanging"):
        lin = equations.linearise(params, configuration)
        h, jac = 1e-6, np.zeros((4, 5))
        for i in range(5):
            z = np.zeros(5)
            z[i] = h
            jac[:, i] = (equations.state_derivative(z[:4], z[4], params, configuration)
                         - equations.state_derivative(-z[:4], -z[4], params, configuration)) / (2 * h)
        assert np.max(np.abs(jac[:, :4] - lin.A)) < 1e-7 and np.max(np.abs(jac[:, 4:] - lin.B)) < 1e-7
    k_rod = np.asarray(lqr_design(equations.linearise(params, "upright"), [1, 1, 1, 1], 0.1).K).ravel()
    k_bob = np.asarray(lqr_design(equations.linearise(TABLE_I, "upright"), [1, 1, 1, 1], 0.1).K).ravel()
    assert (fraction == 0.0) == bool(np.array_equal(k_rod, k_bob))


def test_a_uniform_rod_is_a_rod_in_mujoco():
    # m l^2 / 3 about the hinge, the centre at l / 2: MuJoCo's own composite inertia says so.
    params = TABLE_I.replace(rod_fraction=1.0)
    plant = CartPolePlant(params, configuration="upright")
    full = np.zeros((2, 2))
    plant.set_state(np.zeros(4))
    mujoco.mj_forward(plant.model, plant.data)
    mujoco.mj_fullM(plant.model, plant.data, full)
    m, l = params.m, params.l
    assert math.isclose(full[plant.dof_theta, plant.dof_theta], m * l**2 / 3 + params.bob_inertia, rel_tol=1e-14)
    assert math.isclose(full[plant.dof_x, plant.dof_theta], m * l / 2, rel_tol=1e-14)
    # The XML compiles to the model that set_params edits.
    edited = CartPolePlant(TABLE_I)
    edited.set_params(params)
    compiled = mujoco.MjModel.from_xml_string(build_xml(params))
    for field in ("body_mass", "body_inertia", "body_ipos"):
        assert np.array_equal(getattr(compiled, field), getattr(edited.model, field)), field


def test_the_rod_fraction_is_checked_and_left_out_of_keys_at_its_default():
    assert "rod_fraction" not in TABLE_I.key_values() and "rod_fraction" not in TABLE_I.as_dict()
    rod = TABLE_I.replace(rod_fraction=0.25)
    assert rod.key_values()["rod_fraction"] == 0.25
    assert type(TABLE_I).from_mapping(rod.as_dict()) == rod
    for bad in (-0.1, 1.5, math.nan, "half"):
        with pytest.raises(ValueError, match="rod_fraction"):
            TABLE_I.replace(rod_fraction=bad)
