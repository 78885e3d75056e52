"""MuJoCo against the analytic Lagrange model (issue 2, done-when 1-3)."""

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ipmj.plant import equations as dyn
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import CartPolePlant

CONFIGS = ("upright", "hanging")
PARAM_SETS = {
    "table_i": TABLE_I,
    "cart_x1.2": TABLE_I.scaled(M=1.2),
    "length_x1.05_cart_x1.15": TABLE_I.scaled(l=1.05, M=1.15),
    "heavy_short": TABLE_I.scaled(m=3.0, l=0.7, g=1.1),
}


def random_states(rng, n):
    return rng.uniform([-np.pi, -8.0, -2.0, -3.0], [np.pi, 8.0, 2.0, 3.0], size=(n, 4))


@pytest.mark.parametrize("configuration", CONFIGS)
@pytest.mark.parametrize("name", list(PARAM_SETS))
def test_accelerations_and_mass_matrix_equal_analytic(configuration, name, rng):
    params = PARAM_SETS[name]
    plant = CartPolePlant(params, configuration=configuration)
    m, d = plant.model, plant.data
    states = random_states(rng, 1000)
    forces = rng.uniform(-20.0, 20.0, size=1000)
    analytic = dyn.accelerations(states, forces, params, configuration)
    q = dyn.hinge_angle(states[:, 0], configuration)
    h_analytic = dyn.mass_matrix(q, params)
    bias_analytic = dyn.bias_force(q, states[:, 1], params)
    full = np.zeros((2, 2))
    worst_acc = worst_h = worst_b = 0.0
    for state, force, acc, h, b in zip(states, forces, analytic, h_analytic, bias_analytic):
        plant.set_state(state)
        d.ctrl[0] = force
        mujoco.mj_forward(m, d)
        mj_acc = np.array([d.qacc[plant.dof_theta], d.qacc[plant.dof_x]])
        worst_acc = max(worst_acc, np.max(np.abs(mj_acc - acc)) / max(1.0, np.max(np.abs(acc))))
        mujoco.mj_fullM(m, d, full)
        worst_h = max(worst_h, np.max(np.abs(full - h)) / np.max(np.abs(h)))
        worst_b = max(worst_b, np.max(np.abs(d.qfrc_bias - b)) / max(1.0, np.max(np.abs(b))))
    assert worst_acc < 1e-9
    assert worst_h < 1e-12
    assert worst_b < 1e-12


def _paper_order(plant):
    """MuJoCo's tangent order [x, q, x_dot, q_dot] -> paper order [theta, theta_dot, x, x_dot]."""
    nv = plant.model.nv
    return [plant.dof_theta, nv + plant.dof_theta, plant.dof_x, nv + plant.dof_x]


@pytest.mark.parametrize("configuration", CONFIGS)
def test_mjd_transition_fd_equals_discretised_analytic(configuration):
    # mjd_transitionFD does not support RK4, so this runs MuJoCo's semi-implicit Euler and
    # compares with the analytic (A, B) discretised by the same scheme.
    plant = CartPolePlant(configuration=configuration, integrator="Euler")
    assert mujoco.get_mjcb_control() is None
    m, d = plant.model, plant.data
    a = np.zeros((2 * m.nv, 2 * m.nv))
    b = np.zeros((2 * m.nv, m.nu))
    mujoco.mjd_transitionFD(m, d, 1e-6, True, a, b, None, None)
    order = _paper_order(plant)
    ad, bd = dyn.discretise(dyn.linearise(TABLE_I, configuration), m.opt.timestep, method="euler")
    assert np.max(np.abs(a[np.ix_(order, order)] - ad)) < 1e-6
    assert np.max(np.abs(b[order] - bd)) < 1e-6


@pytest.mark.parametrize("configuration", CONFIGS)
def test_rk4_step_jacobian_equals_zoh_discretisation(configuration):
    # The default RK4 plant: central differences of mj_step itself against the exact
    # zero-order-hold discretisation (RK4's own truncation is ~1e-13 at 1 ms).
    plant = CartPolePlant(configuration=configuration)
    eps = 1e-6
    jac = np.zeros((4, 5))
    for i in range(5):
        cols = []
        for sign in (1.0, -1.0):
            z = np.zeros(5)
            z[i] = sign * eps
            plant.set_state(z[:4])
            plant.data.ctrl[0] = z[4]
            mujoco.mj_step(plant.model, plant.data)
            cols.append(plant.state())
        jac[:, i] = (cols[0] - cols[1]) / (2 * eps)
    ad, bd = dyn.discretise(dyn.linearise(TABLE_I, configuration), plant.timestep)
    assert np.max(np.abs(jac[:, :4] - ad)) < 1e-6
    assert np.max(np.abs(jac[:, 4:] - bd)) < 1e-6
    ad4, bd4 = dyn.discretise(dyn.linearise(TABLE_I, configuration), plant.timestep, method="rk4")
    assert np.max(np.abs(ad4 - ad)) < 1e-12 and np.max(np.abs(bd4 - bd)) < 1e-12


def simulate_mujoco(plant, x0, forces, steps_per_segment):
    plant.reset(x0)
    out = [plant.state()]
    for f in forces:
        plant.data.ctrl[0] = f
        for _ in range(steps_per_segment):
            mujoco.mj_step(plant.model, plant.data)
            out.append(plant.state())
    return np.array(out)


def solve_analytic(x0, forces, steps_per_segment, dt, configuration):
    out = [np.asarray(x0, float)]
    y = np.asarray(x0, float)
    t_eval = np.arange(1, steps_per_segment + 1) * dt
    for f in forces:
        sol = solve_ivp(
            lambda t, s: dyn.state_derivative(s, f, TABLE_I, configuration),
            (0.0, steps_per_segment * dt), y, method="DOP853", rtol=1e-10, atol=1e-12, t_eval=t_eval,
        )
        out.extend(sol.y.T)
        y = sol.y[:, -1]
    return np.array(out)


#: The figures reached on this machine (mujoco 4.0.1): unforced ~4e-10, forced ~6e-8; the
#: README quotes them. The bound asserted is the issue's 1e-6.
TRAJECTORY_TOL = 1e-6


@pytest.mark.parametrize("configuration", CONFIGS)
@pytest.mark.parametrize("forced", [False, True])
def test_trajectories_equal_tight_ode_solution(configuration, forced, rng):
    plant = CartPolePlant(configuration=configuration)
    x0 = np.array([0.3, -0.5, 0.1, 0.2])
    segments, per_segment = 50, 100  # 5 s, force held for 0.1 s at a time
    forces = rng.uniform(-5, 5, segments) if forced else np.zeros(segments)
    mj = simulate_mujoco(plant, x0, forces, per_segment)
    ref = solve_analytic(x0, forces, per_segment, plant.timestep, configuration)
    err = mj - ref
    err[:, 0] = np.angle(np.exp(1j * err[:, 0]))  # the controller's angle wraps at pi
    assert np.max(np.abs(err)) < TRAJECTORY_TOL
    if not forced:
        e = dyn.energy(mj, TABLE_I, configuration)
        assert np.max(np.abs(e - e[0])) < 1e-9  # J; measured ~5e-11


def test_rk4_step_matches_mujoco_step(rng):
    plant = CartPolePlant()
    for state in random_states(rng, 50):
        f = rng.uniform(-10, 10)
        plant.set_state(state)
        plant.data.ctrl[0] = f
        mujoco.mj_step(plant.model, plant.data)
        ours = dyn.rk4_step(state, f, plant.timestep)
        got = plant.state()
        diff = got - ours
        diff[0] = np.angle(np.exp(1j * diff[0]))
        assert np.max(np.abs(diff)) < 1e-12


def test_linearise_equals_jacobian_of_nonlinear_model():
    for configuration in CONFIGS:
        lin = dyn.linearise(TABLE_I, configuration)
        h = 1e-6
        jac = np.zeros((4, 5))
        for i in range(5):
            z = np.zeros(5)
            z[i] = h
            fp = dyn.state_derivative(z[:4], z[4], TABLE_I, configuration)
            fm = dyn.state_derivative(-z[:4], -z[4], TABLE_I, configuration)
            jac[:, i] = (fp - fm) / (2 * h)
        assert np.max(np.abs(jac[:, :4] - lin.A)) < 1e-7
        assert np.max(np.abs(jac[:, 4:] - lin.B)) < 1e-7
