"""The MuJoCo plant: structure, in-place edits against recompiled MJCF (issue 2, 4-5)."""

import mujoco
import numpy as np
import pytest

from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import CartPolePlant, build_xml


def dynamics_at(plant, states, forces):
    m, d = plant.model, plant.data
    full = np.zeros((m.nv, m.nv))
    out = []
    for s, f in zip(states, forces):
        plant.set_state(s)
        d.ctrl[0] = f
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        out.append(np.concatenate([full.ravel(), d.qfrc_bias, d.qacc]))
    return np.array(out)


def model_arrays(model):
    """Every numeric array of an MjModel, by name (for exact comparisons)."""
    out = {}
    for name in dir(model):
        if name.startswith("_"):
            continue
        try:
            value = getattr(model, name)
        except Exception:  # some attributes raise for empty structures
            continue
        if isinstance(value, np.ndarray):
            out[name] = value.copy()
    for group in ("opt", "stat"):
        obj = getattr(model, group)
        for name in dir(obj):
            if not name.startswith("_"):
                value = getattr(obj, name)
                if isinstance(value, (np.ndarray, float, int)):
                    out[f"{group}.{name}"] = np.array(value, copy=True)
    return out


@pytest.mark.parametrize("configuration", ["upright", "hanging"])
def test_in_place_edit_equals_recompiled_model(configuration, rng):
    plant = CartPolePlant(configuration=configuration)
    states = rng.uniform([-np.pi, -5, -1, -2], [np.pi, 5, 1, 2], size=(200, 4))
    forces = rng.uniform(-10, 10, size=200)
    for cart_factor in (0.5, 0.8, 1.2, 2.0):
        for length_factor in (0.8, 0.95, 1.05, 1.2):
            params = TABLE_I.scaled(M=cart_factor, l=length_factor)
            plant.set_params(params)
            edited = dynamics_at(plant, states, forces)
            fresh = CartPolePlant(params, configuration=configuration)
            recompiled = dynamics_at(fresh, states, forces)
            scale = np.maximum(1.0, np.abs(recompiled))
            assert np.max(np.abs(edited - recompiled) / scale) < 1e-12
            assert np.allclose(plant.model.geom_pos, fresh.model.geom_pos, rtol=0, atol=1e-15)
            assert np.allclose(plant.model.geom_size, fresh.model.geom_size, rtol=0, atol=1e-15)
            assert np.allclose(plant.model.geom_rbound, fresh.model.geom_rbound, rtol=0, atol=1e-15)


@pytest.mark.parametrize("configuration", ["upright", "hanging"])
def test_plant_option_edits_equal_recompiled(configuration, rng):
    # Damping, dry friction (a constraint: qfrc_constraint) and a force limit that the forces
    # exceed, edited in place from Table I and from another set of options.
    states = rng.uniform([-np.pi, -5, -1, -2], [np.pi, 5, 1, 2], size=(200, 4))
    forces = rng.uniform(-20, 20, size=200)
    plant = CartPolePlant(TABLE_I.replace(cart_damping=5.0, force_limit=1.0), configuration=configuration)
    for params in (TABLE_I.replace(cart_damping=0.45, pivot_damping=0.05, cart_coulomb=0.8, force_limit=10.0),
                   TABLE_I.scaled(M=1.2).replace(pivot_damping=0.01), TABLE_I):
        plant.set_params(params)
        edited = options_dynamics_at(plant, states, forces)
        recompiled = options_dynamics_at(CartPolePlant(params, configuration=configuration), states, forces)
        assert np.max(np.abs(edited - recompiled) / np.maximum(1.0, np.abs(recompiled))) < 1e-12
        assert plant.params_in_model() == params


def options_dynamics_at(plant, states, forces):
    """Accelerations and the forces the options add: passive, constraint, actuator."""
    d = plant.data
    out = []
    for s, f in zip(states, forces):
        plant.set_state(s)
        d.ctrl[0] = f
        mujoco.mj_forward(plant.model, d)
        out.append(np.concatenate([d.qacc, d.qfrc_passive, d.qfrc_constraint, d.actuator_force]))
    return np.array(out)


def test_bob_mass_and_gravity_edits_equal_recompiled(rng):
    plant = CartPolePlant()
    states = rng.uniform([-np.pi, -5, -1, -2], [np.pi, 5, 1, 2], size=(100, 4))
    forces = rng.uniform(-10, 10, size=100)
    params = TABLE_I.scaled(m=1.7, g=0.6)
    plant.set_params(params)
    edited = dynamics_at(plant, states, forces)
    recompiled = dynamics_at(CartPolePlant(params), states, forces)
    assert np.max(np.abs(edited - recompiled) / np.maximum(1.0, np.abs(recompiled))) < 1e-12


def test_reverting_an_edit_restores_the_model_exactly():
    plant = CartPolePlant()
    before = model_arrays(plant.model)
    plant.set_params(TABLE_I.scaled(M=1.7, m=0.6, l=1.2, g=1.3).replace(
        cart_damping=0.4, pivot_damping=0.02, cart_coulomb=0.6, force_limit=8.0))
    changed = model_arrays(plant.model)
    assert any(not np.array_equal(before[k], changed[k]) for k in before)
    plant.set_params(TABLE_I)
    after = model_arrays(plant.model)
    assert before.keys() == after.keys()
    different = [k for k in before if not np.array_equal(before[k], after[k], equal_nan=True)]
    assert different == []


def test_structure_and_names():
    plant = CartPolePlant()
    m = plant.model
    assert (m.nq, m.nv, m.nu) == (2, 2, 1)
    kinds = {
        mujoco.mjtObj.mjOBJ_BODY: m.nbody,
        mujoco.mjtObj.mjOBJ_JOINT: m.njnt,
        mujoco.mjtObj.mjOBJ_GEOM: m.ngeom,
        mujoco.mjtObj.mjOBJ_SITE: m.nsite,
        mujoco.mjtObj.mjOBJ_ACTUATOR: m.nu,
        mujoco.mjtObj.mjOBJ_CAMERA: m.ncam,
        mujoco.mjtObj.mjOBJ_LIGHT: m.nlight,
        mujoco.mjtObj.mjOBJ_KEY: m.nkey,
        mujoco.mjtObj.mjOBJ_MATERIAL: m.nmat,
    }
    for kind, count in kinds.items():
        for i in range(1 if kind == mujoco.mjtObj.mjOBJ_BODY else 0, count):  # body 0 is the world
            assert mujoco.mj_id2name(m, kind, i), f"unnamed {kind.name} {i}"
    assert m.body("cart").mass[0] == 1.2 and m.body("pole").mass[0] == 0.2
    assert m.body("pole").ipos[2] == 0.36
    assert m.actuator("cart_force").gear[0] == 1.0
    assert m.opt.timestep == 0.001 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    # No contacts from visual geoms, no passive forces.
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
    assert np.all(m.dof_damping == 0) and np.all(m.dof_armature == 0) and np.all(m.dof_frictionloss == 0)
    assert {m.key(i).name for i in range(m.nkey)} == {"upright", "hanging"}
    assert m.key("hanging").qpos[1] == pytest.approx(np.pi, abs=1e-15)


@pytest.mark.parametrize("configuration", ["upright", "hanging"])
def test_state_read_out_and_keyframes(configuration):
    plant = CartPolePlant(configuration=configuration)
    assert np.array_equal(plant.state(), np.zeros(4))
    plant.set_state(np.array([0.1, 0.2, 0.3, 0.4]))
    assert plant.state() == pytest.approx([0.1, 0.2, 0.3, 0.4], abs=1e-15)
    # The bob's x position: upright + l sin(theta), hanging - l sin(theta) (docs/design.md).
    sign = 1.0 if configuration == "upright" else -1.0
    bob_x = plant.data.site("bob_site").xpos[0]
    assert bob_x == pytest.approx(0.3 + sign * 0.36 * np.sin(0.1), abs=1e-12)
    plant.reset()
    assert np.array_equal(plant.state(), np.zeros(4))


def test_smoke_run_raises_no_warning(rng):
    plant = CartPolePlant()
    plant.reset(np.array([0.05, 0.0, 0.0, 0.0]))
    for _ in range(1000):
        plant.data.ctrl[0] = rng.uniform(-10, 10)
        mujoco.mj_step(plant.model, plant.data)
    assert plant.warning_counts() == {}
    assert np.all(np.isfinite(plant.state()))


def test_build_xml_recompiles_and_carries_params():
    xml = build_xml(TABLE_I.scaled(M=2.0))
    m = mujoco.MjModel.from_xml_string(xml)
    assert m.body("cart").mass[0] == pytest.approx(2.4, rel=1e-15)


def test_bad_plant_arguments():
    with pytest.raises(ValueError, match="configuration must be one of upright, hanging; got 'inverted'"):
        CartPolePlant(configuration="inverted")
    with pytest.raises(ValueError, match="integrator must be one of"):
        CartPolePlant(integrator="Verlet")
    with pytest.raises(ValueError, match="timestep must be positive and finite"):
        CartPolePlant(timestep=-1.0)
    with pytest.raises(ValueError, match="state must be 4 finite numbers"):
        CartPolePlant().set_state(np.array([0.0, np.nan, 0.0, 0.0]))
