"""Plant options (issue 12, part A): viscous damping, dry friction and a force limit.

MuJoCo (joint ``damping``, ``frictionloss``, the motor's ``ctrlrange``) against the analytic
model (``ipmj.plant.equations``: damping as generalised forces, the force clipped to the limit):
accelerations, linearisation, one RK4 step, a closed loop; what MuJoCo's dry friction does;
and the parameters' round trip through a real run log.
"""

import json
import math

import mujoco
import numpy as np
import pytest

from ipmj.plant import equations as dyn
from ipmj import log
from ipmj.paper import printed as paper
from ipmj.controllers.lqr import LQRController, lqr_design, reference_gain
from ipmj.plant.parameters import TABLE_I, CartPoleParams
from ipmj.plant.mjcf import CartPolePlant, build_xml
from ipmj.problem.tasks import Step
from ipmj.loop.simulation import simulate, simulate_analytic

CONFIGS = ("upright", "hanging")
#: Damping large enough to matter (the cart's time constant (M+m)/b is ~3 s, the hinge's
#: I/c ~0.5 s), on Table I and on a varied plant with a force limit that the forces exceed.
DAMPED = {
    "damped": TABLE_I.replace(cart_damping=0.45, pivot_damping=0.05),
    "damped_varied_limited": TABLE_I.scaled(M=1.15, l=1.05, m=1.3).replace(
        cart_damping=2.0, pivot_damping=0.003, force_limit=10.0),
}


def random_states(rng, n):
    return rng.uniform([-np.pi, -8.0, -2.0, -3.0], [np.pi, 8.0, 2.0, 3.0], size=(n, 4))


def mujoco_accelerations(plant, state, ctrl):
    """``[theta_ddot, x_ddot]`` of ``mj_forward`` at ``state`` (paper order) with ``ctrl``."""
    plant.set_state(state)
    plant.data.ctrl[0] = ctrl
    mujoco.mj_forward(plant.model, plant.data)
    return np.array([plant.data.qacc[plant.dof_theta], plant.data.qacc[plant.dof_x]])


# --- viscous damping: accelerations and linearisation ---------------------------------------


@pytest.mark.parametrize("configuration", CONFIGS)
@pytest.mark.parametrize("name", list(DAMPED))
def test_accelerations_with_damping_equal_analytic(configuration, name, rng):
    params = DAMPED[name]
    plant = CartPolePlant(params, configuration=configuration)
    d = plant.data
    states = random_states(rng, 1000)
    forces = rng.uniform(-30.0, 30.0, size=1000)
    analytic = dyn.accelerations(states, forces, params, configuration)
    passive = dyn.passive_force(states[:, 1], states[:, 3], params)
    worst_acc = worst_passive = 0.0
    for state, force, acc, p in zip(states, forces, analytic, passive):
        mj = mujoco_accelerations(plant, state, force)
        worst_acc = max(worst_acc, np.max(np.abs(mj - acc)) / max(1.0, np.max(np.abs(acc))))
        worst_passive = max(worst_passive, np.max(np.abs(d.qfrc_passive[[plant.dof_x, plant.dof_theta]] - p)))
    assert worst_acc < 1e-9  # measured ~1e-14
    assert worst_passive < 1e-12
    # The damping is really there: without it the accelerations differ.
    undamped = dyn.accelerations(states, forces, params.replace(cart_damping=0.0, pivot_damping=0.0), configuration)
    assert np.max(np.abs(undamped - analytic)) > 0.1


def _paper_order(plant):
    """MuJoCo's tangent order [x, q, x_dot, q_dot] -> paper order [theta, theta_dot, x, x_dot]."""
    nv = plant.model.nv
    return [plant.dof_theta, nv + plant.dof_theta, plant.dof_x, nv + plant.dof_x]


@pytest.mark.parametrize("configuration", CONFIGS)
@pytest.mark.parametrize("name", list(DAMPED))
def test_linearisation_with_damping_equals_finite_differences_of_mujoco(configuration, name):
    # Central differences of mj_forward's qacc at the equilibrium: the continuous (A, B).
    params = DAMPED[name]
    plant = CartPolePlant(params, configuration=configuration)
    lin = dyn.linearise(params, configuration)
    eps = 1e-6
    jac = np.zeros((4, 5))
    for i in range(5):
        z = np.zeros(5)
        z[i] = eps
        up, down = mujoco_accelerations(plant, z[:4], z[4]), mujoco_accelerations(plant, -z[:4], -z[4])
        jac[[1, 3], i] = (up - down) / (2 * eps)
    jac[0, 1] = jac[2, 3] = 1.0  # theta_dot and x_dot: the kinematic rows
    assert np.max(np.abs(jac[:, :4] - lin.A)) < 1e-6
    assert np.max(np.abs(jac[:, 4:] - lin.B)) < 1e-6
    # Every damping entry is present and non-zero.
    for row, col in ((1, 1), (1, 3), (3, 1), (3, 3)):
        assert abs(lin.A[row, col]) > 1e-3, (row, col)


@pytest.mark.parametrize("configuration", CONFIGS)
def test_rk4_step_jacobian_with_damping_equals_zoh_discretisation(configuration):
    # MuJoCo's RK4 treats the damping explicitly, like the continuous model: one mj_step's
    # Jacobian equals the exact discretisation of the damped (A, B).
    params = DAMPED["damped"]
    plant = CartPolePlant(params, configuration=configuration)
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
    ad, bd = dyn.discretise(dyn.linearise(params, configuration), plant.timestep)
    assert np.max(np.abs(jac[:, :4] - ad)) < 1e-6
    assert np.max(np.abs(jac[:, 4:] - bd)) < 1e-6


@pytest.mark.parametrize("configuration", CONFIGS)
def test_euler_integrator_treats_damping_implicitly(configuration):
    # MuJoCo's Euler (mjDSBL_EULERDAMP off) solves (H + h D) qacc = H qacc_explicit: its
    # transition is not the explicit 'euler' discretisation once there is damping.
    params = DAMPED["damped"]
    plant = CartPolePlant(params, configuration=configuration, integrator="Euler")
    m, d, h = plant.model, plant.data, plant.timestep
    a = np.zeros((2 * m.nv, 2 * m.nv))
    b = np.zeros((2 * m.nv, m.nu))
    mujoco.mjd_transitionFD(m, d, 1e-6, True, a, b, None, None)
    order = _paper_order(plant)
    a, b = a[np.ix_(order, order)], b[order]
    lin = dyn.linearise(params, configuration)
    # Implicit damping: velocity rows of (A, B) premultiplied by (H + h D)^-1 H at the equilibrium.
    hq = dyn.mass_matrix(dyn.hinge_offset(configuration), params)[[1, 0]][:, [1, 0]]  # [theta, x]
    damp = np.diag([params.pivot_damping, params.cart_damping])
    scale = np.linalg.solve(hq + h * damp, hq)
    vel = [1, 3]
    implicit = dyn.LinearModel(A=lin.A.copy(), B=lin.B.copy(), C=lin.C, D=lin.D,
                               configuration=configuration, params=params)
    implicit.A[vel] = scale @ lin.A[vel]
    implicit.B[vel] = scale @ lin.B[vel]
    ad, bd = dyn.discretise(implicit, h, method="euler")
    assert np.max(np.abs(a - ad)) < 1e-6 and np.max(np.abs(b - bd)) < 1e-6
    explicit_ad, _ = dyn.discretise(lin, h, method="euler")
    assert np.max(np.abs(a - explicit_ad)) > 1e-6  # the difference is visible
    assert not (m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP))


# --- the force limit --------------------------------------------------------------------------


@pytest.mark.parametrize("integrator", ["RK4", "Euler", "implicitfast"])
def test_mujoco_applies_at_most_the_force_limit_whatever_the_control(integrator, rng):
    plant = CartPolePlant(TABLE_I.replace(force_limit=10.0), configuration="hanging", integrator=integrator)
    d = plant.data
    for ctrl in np.concatenate([rng.uniform(-1e3, 1e3, 50), [-1e12, 1e12, -10.0, 10.0, 9.5, -3.0]]):
        plant.set_state(np.array([0.1, -0.4, 0.2, 0.3]))
        d.ctrl[0] = ctrl
        mujoco.mj_step(plant.model, d)
        applied = min(10.0, max(-10.0, ctrl))
        assert d.ctrl[0] == ctrl  # MuJoCo keeps the command; it clips what it applies
        assert d.actuator_force[0] == applied
        assert d.qfrc_actuator[plant.dof_x] == applied and d.qfrc_actuator[plant.dof_theta] == 0.0
        assert dyn.applied_force(ctrl, plant.params) == applied
    # Without a limit the command is applied as it is.
    free = CartPolePlant(configuration="hanging", integrator=integrator)
    free.data.ctrl[0] = 1e3
    mujoco.mj_forward(free.model, free.data)
    assert free.data.actuator_force[0] == 1e3 and dyn.applied_force(1e3, TABLE_I) == 1e3


def test_rk4_step_with_limit_and_damping_matches_mujoco_step(rng):
    for configuration in CONFIGS:
        params = DAMPED["damped_varied_limited"]
        plant = CartPolePlant(params, configuration=configuration)
        clipped = 0
        for state in random_states(rng, 50):
            f = rng.uniform(-25.0, 25.0)
            clipped += abs(f) > params.force_limit
            plant.set_state(state)
            plant.data.ctrl[0] = f
            mujoco.mj_step(plant.model, plant.data)
            diff = plant.state() - dyn.rk4_step(state, f, plant.timestep, params, configuration)
            diff[0] = np.angle(np.exp(1j * diff[0]))
            assert np.max(np.abs(diff)) < 1e-12
        assert clipped > 10  # the limit was exercised


def _lqr(params, configuration):
    lin = dyn.linearise(params, configuration)
    design = lqr_design(lin, paper.LQR_Q_DIAG, paper.LQR_R)
    return LQRController(design.K, N=reference_gain(lin, design.K, 2))


@pytest.mark.parametrize("configuration", CONFIGS)
def test_closed_loop_with_options_agrees_between_mujoco_and_analytic_plants(configuration):
    # The same controller on both plants, with damping and a force limit that the step
    # saturates: the plant, not the loop, enforces the limit (sim's own force_limit unset).
    params = DAMPED["damped"].replace(force_limit=3.0)
    controller = _lqr(params, configuration)
    x0 = np.array([0.1, 0.0, 0.0, 0.0])
    mj = simulate(CartPolePlant(params, configuration=configuration), controller, reference=Step(0.3),
                  duration=3.0, initial_state=x0)
    an = simulate_analytic(params, controller, configuration=configuration, reference=Step(0.3),
                           duration=3.0, initial_state=x0)
    assert mj.status == an.status == "completed"
    assert np.max(np.abs(mj.state - an.state)) < 1e-6
    assert np.max(np.abs(mj.force_commanded)) > params.force_limit  # the command exceeded the limit
    # ... and the recorded applied force is what the plant applied (both plants record it so).
    assert np.max(np.abs(mj.force_applied)) == np.max(np.abs(an.force_applied)) == params.force_limit


# --- dry friction (MuJoCo only) ---------------------------------------------------------------


def _push(params, force, seconds=1.0):
    """Cart at rest, pendulum hanging, ``force`` held: the final ``[theta, theta_dot, x, x_dot]``."""
    plant = CartPolePlant(params, configuration="hanging")
    plant.data.ctrl[0] = force
    for _ in range(round(seconds / plant.timestep)):
        mujoco.mj_step(plant.model, plant.data)
    return plant.state()


def test_dry_friction_holds_the_cart_below_it_and_lets_it_move_above_it():
    params = TABLE_I.replace(cart_coulomb=2.0)
    frictionless = _push(TABLE_I, 1.0)[2]  # ~0.36 m in 1 s
    for force in (1.0, -1.9):
        held = _push(params, force)
        # The soft constraint lets the cart creep (~0.9 mm/s per N here): under 1% of the
        # frictionless travel.
        assert abs(held[2]) < 0.01 * abs(frictionless) and abs(held[3]) < 3e-3, (force, held)
        assert np.sign(held[2]) == np.sign(force)
    for force in (3.0, -4.0):
        moved = _push(params, force)
        # Kinetic friction is the full 2 N: the cart covers ~(F - 2 sign F)/(M + m) t^2 / 2.
        expected = 0.5 * (force - 2.0 * np.sign(force)) / (TABLE_I.M + TABLE_I.m)
        assert moved[2] == pytest.approx(expected, rel=0.02)


@pytest.mark.parametrize("configuration", CONFIGS)
def test_dry_friction_of_a_moving_cart_is_exactly_the_coulomb_force(configuration, rng):
    # Beyond the soft constraint's small band around rest, MuJoCo's friction force is
    # -cart_coulomb sign(x_dot): the analytic accelerations with that force added agree.
    params = DAMPED["damped_varied_limited"].replace(cart_coulomb=1.5)
    plant = CartPolePlant(params, configuration=configuration)
    states = random_states(rng, 300)
    states[:, 3] = np.where(states[:, 3] >= 0, 1.0, -1.0) * (0.5 + np.abs(states[:, 3]))
    forces = rng.uniform(-25.0, 25.0, size=300)
    coulomb = -params.cart_coulomb * np.sign(states[:, 3])
    expected = dyn.accelerations(states, dyn.applied_force(forces, params) + coulomb,
                                 params.replace(force_limit=math.inf), configuration)
    for state, force, acc, fc in zip(states, forces, expected, coulomb):
        mj = mujoco_accelerations(plant, state, force)
        assert abs(plant.data.qfrc_constraint[plant.dof_x] - fc) < 1e-9
        assert np.max(np.abs(mj - acc)) / max(1.0, np.max(np.abs(acc))) < 1e-9


def test_dry_friction_uses_mujocos_default_soft_constraint():
    # The README documents these: frictionloss is solved with the joints' solreffriction /
    # solimpfriction, MuJoCo's defaults.
    m = CartPolePlant(TABLE_I.replace(cart_coulomb=1.0)).model
    assert np.array_equal(m.dof_solref, [[0.02, 1.0]] * 2)
    assert np.array_equal(m.dof_solimp, [[0.9, 0.95, 0.001, 0.5, 2.0]] * 2)
    assert m.dof_frictionloss[0] == 1.0 and m.dof_frictionloss[1] == 0.0


# --- parameters in the model and in run logs ----------------------------------------------------


def test_the_options_are_in_the_mjcf_and_read_back(rng):
    for _ in range(10):
        params = TABLE_I.scaled(M=rng.uniform(0.5, 2.0)).replace(
            cart_damping=rng.uniform(0.0, 3.0) / 7, pivot_damping=rng.uniform(0.0, 0.1) / 3,
            cart_coulomb=rng.uniform(0.0, 2.0) / 3, force_limit=rng.uniform(1.0, 30.0) / 7)
        xml = build_xml(params, scene=False)
        assert CartPolePlant(xml=xml).params == params
        m = mujoco.MjModel.from_xml_string(xml)
        assert m.actuator_ctrllimited[0] and np.array_equal(m.actuator_ctrlrange[0],
                                                            [-params.force_limit, params.force_limit])
    # Defaults write nothing: Table I's MJCF has no option attributes.
    xml = build_xml(TABLE_I, scene=False)
    for attr in ("damping=", "frictionloss=", "ctrlrange=", "ctrllimited="):
        assert attr not in xml.split("<worldbody>")[1], attr
    assert CartPolePlant(xml=xml).params == TABLE_I


def test_an_asymmetric_control_range_is_refused_by_params_in_model():
    xml = build_xml(TABLE_I.replace(force_limit=5.0), scene=False).replace('ctrlrange="-5 5"', 'ctrlrange="-4 5"')
    with pytest.raises(ValueError, match=r"ctrlrange must be symmetric \[-F, F\], got \[-4.0, 5.0\]"):
        CartPolePlant(xml=xml)


@pytest.mark.parametrize("force_limit", [math.inf, 7.5])
def test_options_round_trip_through_a_real_run_log(force_limit, tmp_path):
    params = TABLE_I.replace(cart_damping=0.1 / 3, pivot_damping=0.002, cart_coulomb=0.3, force_limit=force_limit)
    plant = CartPolePlant(params, configuration="hanging")
    run = simulate(plant, _lqr(params, "hanging"), reference=Step(0.3), duration=0.05, seed=4)
    back = log.read(log.write(run, tmp_path / "run.mcap"))
    recorded = back.metadata["params"]
    assert (recorded["force_limit"] is None) == math.isinf(force_limit)
    assert CartPoleParams.from_mapping(recorded) == params
    assert CartPolePlant(xml=back.model_xml, configuration="hanging").params == params  # what replay checks
    json.dumps(params.as_dict(), allow_nan=False)  # strict JSON: no Infinity


def test_metadata_of_old_logs_without_the_options_reads_as_table_i_options():
    old = {"M": 1.38, "m": 0.2, "l": 0.378, "g": 9.8, "bob_inertia": 1e-9}  # a log from before the options
    params = CartPoleParams.from_mapping(old)
    assert params == CartPoleParams(M=1.38, l=0.378)
    assert (params.cart_damping, params.pivot_damping, params.cart_coulomb, params.force_limit) == (0, 0, 0, math.inf)
