"""The shipped MJCF (models/cartpole.xml) holds Table I's values, read without ipmj.plant.mjcf.

``ipmj.plant.mjcf.build_xml`` rewrites masses, length and gravity from the parameters, so tests
of ``CartPolePlant`` cannot see what the file itself says. Here the file is parsed with plain
``xml.etree`` and compiled by MuJoCo directly.
"""

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest

from ipmj.plant.parameters import BOB_INERTIA, TABLE_I

MJCF = Path(__file__).resolve().parents[1] / "models" / "cartpole.xml"


def floats(text):
    return [float(v) for v in text.split()]


@pytest.fixture(scope="module")
def root():
    return ET.parse(MJCF).getroot()


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(MJCF))


def test_table_i_values_in_the_file(root):
    assert TABLE_I.M == 1.2 and TABLE_I.m == 0.2 and TABLE_I.l == 0.36 and TABLE_I.g == 9.8
    option = root.find("option")
    assert floats(option.get("gravity")) == [0.0, 0.0, -TABLE_I.g]
    assert float(option.get("timestep")) == 0.001 and option.get("integrator") == "RK4"
    cart = root.find(".//body[@name='cart']")
    pole = cart.find("body[@name='pole']")
    assert float(cart.find("inertial").get("mass")) == TABLE_I.M
    inertial = pole.find("inertial")
    assert float(inertial.get("mass")) == TABLE_I.m
    assert floats(inertial.get("pos")) == [0.0, 0.0, TABLE_I.l]
    assert floats(inertial.get("diaginertia")) == [BOB_INERTIA] * 3 == [TABLE_I.bob_inertia] * 3
    # The visuals that set_params edits sit where the length says.
    rod = pole.find("geom[@name='rod']")
    assert floats(rod.get("pos")) == [0.0, 0.0, TABLE_I.l / 2] and floats(rod.get("size"))[1] == TABLE_I.l / 2
    assert floats(pole.find("geom[@name='bob']").get("pos")) == [0.0, 0.0, TABLE_I.l]
    assert floats(pole.find("site[@name='bob_site']").get("pos")) == [0.0, 0.0, TABLE_I.l]
    # Masses come from the inertials only.
    assert root.find("compiler").get("inertiafromgeom") == "false"


def test_joints_actuator_and_keyframes_in_the_file(root):
    joints = {j.get("name"): j for j in root.iter("joint") if j.get("name")}
    assert set(joints) == {"cart_slide", "pole_hinge"}
    assert joints["cart_slide"].get("type") == "slide" and floats(joints["cart_slide"].get("axis")) == [1, 0, 0]
    assert joints["pole_hinge"].get("type") == "hinge" and floats(joints["pole_hinge"].get("axis")) == [0, 1, 0]
    for j in root.iter("joint"):  # the default class and both joints: nothing passive
        for attr in ("damping", "armature", "frictionloss", "stiffness"):
            assert float(j.get(attr, "0")) == 0.0, (j.get("name"), attr)
    # ... which is what Table I's plant options say (ipmj.plant.parameters: default 0, no force limit).
    assert (TABLE_I.cart_damping, TABLE_I.pivot_damping, TABLE_I.cart_coulomb) == (0.0, 0.0, 0.0)
    motors = list(root.find("actuator"))
    assert [(a.tag, a.get("name"), a.get("joint")) for a in motors] == [("motor", "cart_force", "cart_slide")]
    assert float(motors[0].get("gear")) == 1.0 and motors[0].get("ctrlrange") is None
    assert motors[0].get("ctrllimited") in (None, "false") and TABLE_I.force_limit == math.inf
    keys = {k.get("name"): (floats(k.get("qpos")), floats(k.get("qvel"))) for k in root.iter("key")}
    assert keys == {"upright": ([0.0, 0.0], [0.0, 0.0]), "hanging": ([0.0, math.pi], [0.0, 0.0])}


def test_compiled_file_holds_table_i(model):
    m = model
    assert (m.nq, m.nv, m.nu, m.njnt, m.nbody) == (2, 2, 1, 2, 3)
    assert m.body("cart").mass[0] == TABLE_I.M and m.body("pole").mass[0] == TABLE_I.m
    assert np.array_equal(m.body("pole").ipos, [0.0, 0.0, TABLE_I.l])
    assert np.array_equal(m.body("pole").inertia, [BOB_INERTIA] * 3)
    assert np.array_equal(m.opt.gravity, [0.0, 0.0, -TABLE_I.g])
    assert m.opt.timestep == 0.001 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert m.body_mass[0] == 0.0  # the world carries nothing
    # Total mass and the pendulum's inertia about the hinge: Table I's.
    assert m.body_subtreemass[1] == pytest.approx(TABLE_I.M + TABLE_I.m, rel=1e-15)
    # Joints, actuator, keyframes by name.
    slide, hinge = m.joint("cart_slide"), m.joint("pole_hinge")
    assert slide.type[0] == mujoco.mjtJoint.mjJNT_SLIDE and np.array_equal(slide.axis, [1, 0, 0])
    assert hinge.type[0] == mujoco.mjtJoint.mjJNT_HINGE and np.array_equal(hinge.axis, [0, 1, 0])
    act = m.actuator("cart_force")
    assert act.trntype[0] == mujoco.mjtTrn.mjTRN_JOINT and act.trnid[0] == slide.id
    assert act.gear[0] == 1.0 and not m.actuator_ctrllimited[0] and not m.actuator_forcelimited[0]
    assert m.actuator_dyntype[0] == mujoco.mjtDyn.mjDYN_NONE
    assert m.actuator_gaintype[0] == mujoco.mjtGain.mjGAIN_FIXED and m.actuator_gainprm[0, 0] == 1.0
    assert m.actuator_biastype[0] == mujoco.mjtBias.mjBIAS_NONE
    assert np.array_equal(m.key("upright").qpos, [0.0, 0.0]) and np.array_equal(m.key("upright").qvel, [0, 0])
    assert np.array_equal(m.key("hanging").qpos, [0.0, math.pi])
    # Nothing passive, nothing limited, nothing in contact.
    for name in ("dof_damping", "dof_armature", "dof_frictionloss", "jnt_stiffness", "jnt_limited"):
        assert np.all(getattr(m, name) == 0), name
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
    assert m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    assert np.all(m.opt.wind == 0) and m.opt.density == 0.0 and m.opt.viscosity == 0.0


def test_compiled_file_has_the_lagrangian_dynamics(model):
    # Mass matrix and bias of the compiled file at a few states equal H(q) and b(q, q_dot) of
    # docs/design.md with Table I (independent of ipmj.plant.equations: written out here).
    M, m_, l, g, J = TABLE_I.M, TABLE_I.m, TABLE_I.l, TABLE_I.g, BOB_INERTIA
    data = mujoco.MjData(model)
    full = np.zeros((2, 2))
    for q, qd in ((0.0, 0.0), (0.3, -1.2), (2.5, 4.0), (math.pi, 0.5)):
        data.qpos[:] = (0.1, q)
        data.qvel[:] = (0.7, qd)
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)
        h = np.array([[M + m_, m_ * l * math.cos(q)], [m_ * l * math.cos(q), m_ * l * l + J]])
        b = np.array([-m_ * l * qd**2 * math.sin(q), -m_ * g * l * math.sin(q)])
        assert np.allclose(full, h, rtol=1e-12, atol=1e-15)
        assert np.allclose(data.qfrc_bias, b, rtol=1e-12, atol=1e-14)
