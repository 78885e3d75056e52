"""Every derived constant of an in-place edit equals a recompile, not only the dynamics.

``tests/test_plant.py`` checks the dynamics (mass matrix, bias, accelerations) and the edited
geom fields of ``CartPolePlant.set_params`` against a recompiled model. Here every numeric
array of the ``MjModel`` (and every number of ``opt`` and ``stat``) after an edit is compared
with ``compile_xml(build_xml(params))``: subtree masses, inverse weights, ``dof_M0``, bounding
volumes, sites, model statistics, actuator constants... to 1e-12 relative (zeros exactly).
"""

import mujoco
import numpy as np
import pytest

from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import CartPolePlant, build_xml, compile_xml

#: The only fields allowed to differ, and why.
EXCEPTIONS = {
    # CartPolePlant disables MuJoCo's automatic reset on purpose (a blow-up must end a run with
    # a status): a plant's own setting, not something derived from the parameters.
    "opt.disableflags": "CartPolePlant sets mjDSBL_AUTORESET",
}

VARIATIONS = [
    TABLE_I.scaled(M=1.2),                      # the paper's VI.A condition
    TABLE_I.scaled(l=1.05, M=1.15),             # the paper's VI.B condition
    TABLE_I.scaled(m=1.7, g=0.6),
    TABLE_I.scaled(l=0.5),
    TABLE_I.scaled(l=2.0, m=0.3),
    TABLE_I.scaled(bob_inertia=1e4),            # a bob with a real inertia (1e-5 kg m^2)
    TABLE_I.scaled(M=1.7, m=0.6, l=1.2, g=1.3, bob_inertia=50.0),
    # The plant options (issue 12): damping, dry friction, a force limit, alone and together.
    TABLE_I.replace(cart_damping=0.45, pivot_damping=0.05),
    TABLE_I.replace(cart_coulomb=0.7),
    TABLE_I.replace(force_limit=10.0),
    TABLE_I.scaled(M=1.15, l=1.05).replace(cart_damping=2.0 / 3, pivot_damping=1e-3, cart_coulomb=0.2,
                                           force_limit=12.5),
]


def _id(params):
    return ",".join(f"{k}={v:.6g}" for k, v in params.as_dict().items() if v is not None)


def numeric_fields(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Every numeric array attribute of ``model``, and the numbers of ``opt`` and ``stat``."""
    out = {}
    for name in dir(model):
        if name.startswith("_"):
            continue
        try:
            value = getattr(model, name)
        except Exception:  # some accessors raise for structures this model does not have
            continue
        if isinstance(value, np.ndarray) and value.dtype.kind in "biuf":
            out[name] = np.array(value, copy=True)
    for group in ("opt", "stat"):
        obj = getattr(model, group)
        for name in dir(obj):
            if name.startswith("_"):
                continue
            value = getattr(obj, name)
            if isinstance(value, (np.ndarray, float, int)) and not isinstance(value, bool):
                out[f"{group}.{name}"] = np.array(value, copy=True)
    return out


def differences(edited: mujoco.MjModel, fresh: mujoco.MjModel) -> list[str]:
    a, b = numeric_fields(edited), numeric_fields(fresh)
    assert a.keys() == b.keys()
    bad = []
    for name in sorted(a):
        x, y = a[name], b[name]
        if x.shape != y.shape:
            bad.append(f"{name}: shape {x.shape} vs {y.shape}")
        elif x.dtype.kind == "f":
            if not np.all(np.abs(x - y) <= 1e-12 * np.abs(y)):
                bad.append(f"{name}: {x.ravel()[:6]} vs {y.ravel()[:6]}")
        elif not np.array_equal(x, y):
            bad.append(f"{name}: {x.ravel()[:6]} vs {y.ravel()[:6]}")
    return [d for d in bad if d.split(":")[0] not in EXCEPTIONS]


def test_the_comparison_sees_many_fields_and_the_exceptions_are_real():
    plant = CartPolePlant()
    fields = numeric_fields(plant.model)
    assert len(fields) > 300
    for name in ("body_subtreemass", "body_invweight0", "dof_invweight0", "dof_M0", "geom_rbound",
                 "geom_aabb", "site_pos", "actuator_acc0", "stat.meaninertia", "stat.meanmass",
                 "stat.meansize", "stat.extent", "stat.center", "opt.gravity"):
        assert name in fields, name
    fresh = compile_xml(build_xml(TABLE_I))
    assert not np.array_equal(fields["opt.disableflags"], numeric_fields(fresh)["opt.disableflags"])
    assert differences(plant.model, fresh) == []


@pytest.mark.parametrize("params", VARIATIONS, ids=_id)
def test_every_derived_constant_of_an_edit_equals_a_recompile(params):
    plant = CartPolePlant()
    plant.set_params(params)
    fresh = compile_xml(build_xml(params))
    assert differences(plant.model, fresh) == []
    # The edit did change the constants that depend on it (the comparison is not vacuous).
    assert differences(CartPolePlant().model, fresh) != []


def test_chained_edits_from_another_model_equal_a_recompile():
    # Start from an edited plant, edit again several times: each state equals its recompile.
    plant = CartPolePlant(VARIATIONS[-1], configuration="hanging")
    for params in (VARIATIONS[0], VARIATIONS[-1], VARIATIONS[4], TABLE_I, VARIATIONS[-2], VARIATIONS[5]):
        plant.set_params(params)
        assert differences(plant.model, compile_xml(build_xml(params))) == [], params


def test_changed_fields_are_the_expected_ones():
    # Which derived constants a length and mass edit moves: a list that documents the edit.
    before = numeric_fields(CartPolePlant().model)
    plant = CartPolePlant()
    plant.set_params(TABLE_I.scaled(M=1.7, m=0.6, l=1.2, g=1.3, bob_inertia=50.0))
    after = numeric_fields(plant.model)
    changed = {k for k in before if not np.array_equal(before[k], after[k])}
    for name in ("body_mass", "body_inertia", "body_ipos", "body_subtreemass", "body_invweight0",
                 "dof_invweight0", "dof_M0", "geom_pos", "geom_size", "geom_rbound", "geom_aabb",
                 "site_pos", "actuator_acc0", "opt.gravity", "stat.meaninertia", "stat.meanmass",
                 "stat.meansize"):
        assert name in changed, name


def test_changed_fields_of_an_options_edit_are_the_expected_ones():
    # The plant options move four arrays and nothing derived from them (mj_setConst's
    # constants depend on masses and geometry only).
    before = numeric_fields(CartPolePlant().model)
    plant = CartPolePlant()
    plant.set_params(TABLE_I.replace(cart_damping=0.3, pivot_damping=0.01, cart_coulomb=0.5, force_limit=10.0))
    after = numeric_fields(plant.model)
    changed = {k for k in before if not np.array_equal(before[k], after[k])}
    assert changed == {"dof_damping", "dof_frictionloss", "actuator_ctrllimited", "actuator_ctrlrange"}
    assert np.array_equal(after["actuator_ctrlrange"], [[-10.0, 10.0]])
    plant.set_params(TABLE_I)  # and back to no limit: the compiler's [0, 0]
    assert differences(plant.model, compile_xml(build_xml(TABLE_I))) == []
