"""The MuJoCo plant: the MJCF cart-pole in an MjModel/MjData, parametric edits, state read-out.

Two ways to get a model for given parameters, proven equal by the tests:

- ``build_xml(params)`` rewrites the shipped MJCF's text (``xml.etree``) and MuJoCo compiles it:
  used once per plant, and for the model attached to run logs;
- ``CartPolePlant.set_params(params)`` edits an existing MjModel in place, far cheaper than a
  recompile (``benchmarks/bench_closed_loop.py`` measures a run's set-up), and recomputes
  every derived quantity with ``mj_setConst``: used for the paper's conditions.
"""

from __future__ import annotations

import copy
import functools
import importlib.resources
import math
import threading
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

from ipmj.plant.equations import controller_angle, hinge_offset
from ipmj.plant.parameters import TABLE_I, CartPoleParams, check_configuration

__all__ = ["model_path", "build_xml", "compile_xml", "compile_model", "element_ids", "write_params", "CartPolePlant", "shared_plant",
           "ROD_RADIUS", "INTEGRATORS"]

#: Radius of the rod's visual capsule, m (it has no mass).
ROD_RADIUS = 0.008

#: Integrators a plant accepts; RK4 is the default (see models/cartpole.xml for why).
INTEGRATORS = {
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}


def model_path(name: str = "scene.xml") -> Path:
    """Path of an MJCF file shipped with ipmj (``scene.xml`` or ``cartpole.xml``)."""
    try:
        path = Path(str(importlib.resources.files("ipmj.models").joinpath(name)))
    except (ModuleNotFoundError, TypeError):
        path = Path(__file__).resolve().parents[2] / "models" / name
    if not path.is_file():  # a source checkout without an install
        path = Path(__file__).resolve().parents[2] / "models" / name
    if not path.is_file():
        raise FileNotFoundError(f"MJCF file {name!r} not found (looked in {path.parent})")
    return path


def _number(value: float) -> str:
    """``value`` as MJCF text: Python's shortest exact repr (so the number reads back bit for
    bit), a whole number without its ``.0``."""
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


def _numbers(*values: float) -> str:
    return " ".join(_number(v) for v in values)


@functools.cache
def _template(scene: bool) -> ET.Element:
    """The shipped MJCF as one element tree, its ``<include>`` elements replaced by the
    included file's top-level elements (what MuJoCo's include does). Parsed once."""
    path = model_path("scene.xml" if scene else "cartpole.xml")
    root = ET.parse(path).getroot()

    def inline(parent: ET.Element) -> None:
        for i, child in reversed(list(enumerate(parent))):
            if child.tag == "include":
                included = ET.parse(path.parent / child.get("file", "")).getroot()
                inline(included)
                parent[i:i + 1] = list(included)
            else:
                inline(child)

    inline(root)
    return root


def _element(root: ET.Element, tag: str, name: str) -> ET.Element:
    element = root.find(f".//{tag}[@name='{name}']")
    if element is None:
        raise ValueError(f"the MJCF has no {tag} named {name!r}")
    return element


def _set(element: ET.Element, attribute: str, value: str | None) -> None:
    """Set ``attribute`` (None: remove it, so the default class's value applies)."""
    if value is None:
        element.attrib.pop(attribute, None)
    else:
        element.set(attribute, value)


#: The custom numerics a pendulum with a rod carries in its MJCF, read back by ``params_in_model``.
ROD_NUMERICS = ("rod_fraction", "bob_inertia")


def build_xml(params: CartPoleParams = TABLE_I, *, scene: bool = True) -> str:
    """The MJCF (one self-contained string) of the cart-pole with ``params``.

    The shipped file's text is edited as XML (``xml.etree``; no MuJoCo or dm_control call, so
    no OpenGL is loaded) and its numbers written exactly (``repr``), so the string compiles
    to the very model ``set_params`` makes.

    Args:
        params: physical parameters; M, m, l, g, the bob inertia and the rod fraction (the
            pendulum's centre and central inertia) are written into the
            inertials, geoms, site and gravity of the shipped MJCF; the plant options into
            the joints (``damping`` of ``cart_slide`` and ``pole_hinge``, ``frictionloss``
            of ``cart_slide``) and the motor (``ctrllimited``/``ctrlrange`` ``-F F``). An
            option at its default (0, no limit) is left unwritten, so that Table I's MJCF
            is the shipped file's.
        scene: include the floor, lights and cameras of ``scene.xml`` (no effect on dynamics).
    """
    root = copy.deepcopy(_template(scene))
    option = root.find("option")
    if option is None:
        raise ValueError("the MJCF has no <option> element")
    option.set("gravity", _numbers(0.0, 0.0, -params.g))
    _element(root, "body", "cart").find("inertial").set("mass", _number(params.M))
    pole = _element(root, "body", "pole").find("inertial")
    pole.set("mass", _number(params.m))
    pole.set("pos", _numbers(0.0, 0.0, params.centre_distance))
    inertia = params.central_inertia
    pole.set("diaginertia", _numbers(inertia, inertia, inertia))
    rod = _element(root, "geom", "rod")
    rod.set("pos", _numbers(0.0, 0.0, params.l / 2))
    rod.set("size", _numbers(ROD_RADIUS, params.l / 2))
    _element(root, "geom", "bob").set("pos", _numbers(0.0, 0.0, params.l))
    _element(root, "site", "bob_site").set("pos", _numbers(0.0, 0.0, params.l))
    slide, hinge = _element(root, "joint", "cart_slide"), _element(root, "joint", "pole_hinge")
    _set(slide, "damping", _number(params.cart_damping) if params.cart_damping else None)
    _set(hinge, "damping", _number(params.pivot_damping) if params.pivot_damping else None)
    _set(slide, "frictionloss", _number(params.cart_coulomb) if params.cart_coulomb else None)
    if params.rod_fraction:  # what the inertial cannot say exactly: the split of the mass, the bob's own inertia
        custom = ET.SubElement(root, "custom")
        for name in ROD_NUMERICS:
            ET.SubElement(custom, "numeric", name=name, data=_number(getattr(params, name)))
    motor = _element(root, "motor", "cart_force")
    limited = math.isfinite(params.force_limit)
    _set(motor, "ctrllimited", "true" if limited else None)
    _set(motor, "ctrlrange", _numbers(-params.force_limit, params.force_limit) if limited else None)
    return ET.tostring(root, encoding="unicode")


def compile_xml(xml: str) -> mujoco.MjModel:
    """Compile MJCF text (``compile_model``)."""
    return compile_model(lambda: mujoco.MjModel.from_xml_string(xml))


def compile_model(build: Callable[[], mujoco.MjModel]) -> mujoco.MjModel:
    """``build()`` (a compile: ``MjModel.from_xml_string``, ``MjSpec.compile``). MuJoCo cannot
    compile while a control callback is installed, so a callback present now is set aside for
    the compile and put back afterwards."""
    previous = mujoco.get_mjcb_control()
    if previous is None:
        return build()
    mujoco.set_mjcb_control(None)
    try:
        return build()
    finally:
        mujoco.set_mjcb_control(previous)


def element_ids(model: mujoco.MjModel, prefix: str = "") -> dict[str, int]:
    """The indices of one cart-pole's named elements in ``model`` (names ``prefix`` + the
    MJCF's: a batch model holds several, ``ipmj.loop.native.batch``), and its joints' qpos and dof
    addresses (``qpos_x``, ``qpos_theta``, ``dof_x``, ``dof_theta``)."""
    def find(kind: mujoco.mjtObj, name: str) -> int:
        index = mujoco.mj_name2id(model, kind, prefix + name)
        if index < 0:
            raise ValueError(f"the MJCF has no {kind.name[6:].lower()} named {prefix + name!r}")
        return index

    ids = {"cart": find(mujoco.mjtObj.mjOBJ_BODY, "cart"), "pole": find(mujoco.mjtObj.mjOBJ_BODY, "pole"),
           "rod": find(mujoco.mjtObj.mjOBJ_GEOM, "rod"), "bob": find(mujoco.mjtObj.mjOBJ_GEOM, "bob"),
           "bob_site": find(mujoco.mjtObj.mjOBJ_SITE, "bob_site"),
           "slide": find(mujoco.mjtObj.mjOBJ_JOINT, "cart_slide"),
           "hinge": find(mujoco.mjtObj.mjOBJ_JOINT, "pole_hinge"),
           "motor": find(mujoco.mjtObj.mjOBJ_ACTUATOR, "cart_force")}
    ids.update(qpos_x=int(model.jnt_qposadr[ids["slide"]]), qpos_theta=int(model.jnt_qposadr[ids["hinge"]]),
               dof_x=int(model.jnt_dofadr[ids["slide"]]), dof_theta=int(model.jnt_dofadr[ids["hinge"]]))
    return ids


def write_params(model: mujoco.MjModel, ids: dict[str, int], params: CartPoleParams) -> None:
    """Write one cart-pole's ``params`` into ``model`` in place (the elements ``ids``, from
    ``element_ids``): everything ``CartPolePlant.set_params`` edits but gravity, which belongs
    to the whole model. The caller then runs ``mj_setConst``."""
    model.body_mass[ids["cart"]] = params.M
    model.body_mass[ids["pole"]] = params.m
    model.body_inertia[ids["pole"]] = params.central_inertia
    model.body_ipos[ids["pole"]] = (0.0, 0.0, params.centre_distance)
    half = params.l / 2
    model.geom_pos[ids["rod"]] = (0.0, 0.0, half)
    model.geom_size[ids["rod"], 1] = half
    model.geom_rbound[ids["rod"]] = ROD_RADIUS + half
    model.geom_aabb[ids["rod"], 5] = ROD_RADIUS + half
    model.geom_pos[ids["bob"]] = (0.0, 0.0, params.l)
    model.site_pos[ids["bob_site"]] = (0.0, 0.0, params.l)
    model.dof_damping[ids["dof_x"]] = params.cart_damping
    model.dof_damping[ids["dof_theta"]] = params.pivot_damping
    model.dof_frictionloss[ids["dof_x"]] = params.cart_coulomb
    act = ids["motor"]
    limited = math.isfinite(params.force_limit)
    model.actuator_ctrllimited[act] = limited
    model.actuator_ctrlrange[act] = (-params.force_limit, params.force_limit) if limited else (0.0, 0.0)


def _update_statistics(model: mujoco.MjModel, scratch: mujoco.MjData, cache: dict | None = None,
                       key: object = None) -> None:
    """Recompute ``model.stat``'s meanmass, meaninertia and meansize after an in-place edit.

    The compiler derives them (MuJoCo's heuristics, reproduced here) but ``mj_setConst``
    does not redo them in MuJoCo 4.0.1. They carry no dynamics here (no constraints to scale,
    no perturbations) but scale rendering, so an edited model must hold a recompile's values.
    ``extent`` only gets the compiler's lower bound ``2 * meansize``: its bounding-box part is
    set by the 4 m rail, which no parameter moves. ``scratch`` is an ``MjData`` of ``model``
    whose state is overwritten (kinematics at qpos0).

    ``cache`` (a dict) and ``key``: the three numbers computed for ``key`` are kept in
    ``cache`` and reused the next time ``key`` is given (``CartPolePlant.set_params``: the
    key is the parameters, which fix everything the statistics are computed from).
    """
    kept = None if cache is None else cache.get(key)
    if kept is not None:
        meansize, meanmass, meaninertia = kept
        stat = model.stat
        stat.meansize = meansize
        stat.extent = max(stat.extent, 2 * meansize)
        stat.meanmass = meanmass
        if meaninertia is not None:
            stat.meaninertia = meaninertia
        return
    _compute_statistics(model, scratch)
    if cache is not None and model.nbody > 1:
        if len(cache) >= _STATISTICS_KEPT:
            del cache[next(iter(cache))]  # the oldest: a sweep's thousands of plants stay a bounded cost
        s = model.stat
        cache[key] = (float(s.meansize), float(s.meanmass), float(s.meaninertia) if model.nv else None)


#: Parameter sets whose statistics a plant keeps (``_update_statistics``).
_STATISTICS_KEPT = 64


def _compute_statistics(model: mujoco.MjModel, scratch: mujoco.MjData) -> None:
    scratch.qpos[:] = model.qpos0
    mujoco.mj_fwdPosition(model, scratch)
    nbody = model.nbody
    if nbody <= 1:
        return
    # Body size: the largest com-joint distance (own and child joints), then geom reach.
    size = [0.0] * nbody
    for j in range(model.njnt):
        child = int(model.jnt_bodyid[j])
        for b in (child, int(model.body_parentid[child])):
            size[b] = max(size[b], float(np.linalg.norm(scratch.xipos[b] - scratch.xanchor[j])))
    size[0] = 0.0
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        if b > 0 and model.geom_rbound[g] > 0:
            reach = float(model.geom_rbound[g] + np.linalg.norm(scratch.xipos[b] - scratch.geom_xpos[g]))
            size[b] = max(size[b], reach)
    meansize = 0.0
    for b in range(1, nbody):
        meansize += max(size[b], 1e-5) / (nbody - 1)
    model.stat.meansize = meansize
    model.stat.extent = max(model.stat.extent, 2 * meansize)
    model.stat.meanmass = float(sum(model.body_mass[1:])) / (nbody - 1)
    if model.nv:
        full = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, scratch, full)
        model.stat.meaninertia = float(np.sum(np.diag(full))) / model.nv


class CartPolePlant:
    """The MJCF cart-pole compiled into an ``MjModel`` and ``MjData``.

    Args:
        params: physical parameters to compile with.
        configuration: ``upright`` or ``hanging``: which equilibrium the controller's angle
            is measured from, and the keyframe ``reset`` starts from.
        integrator: ``RK4`` (default), ``Euler`` or ``implicitfast``.
        timestep: physics step, s (default: the MJCF's 1 ms).
        xml: compile this MJCF (e.g. a run log's attachment) instead of building one from
            ``params``; the parameters are then read back from the compiled model.

    MuJoCo's automatic reset after an unstable step is disabled: a blow-up must end a run
    with a status, never restart it silently (``ipmj.loop.simulation`` detects non-finite states).
    """

    def __init__(
        self,
        params: CartPoleParams = TABLE_I,
        *,
        configuration: str = "upright",
        integrator: str = "RK4",
        timestep: float | None = None,
        xml: str | None = None,
    ) -> None:
        self.configuration = check_configuration(configuration)
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}; got {integrator!r}")
        self.model = compile_xml(build_xml(params) if xml is None else xml)
        self.model.opt.integrator = INTEGRATORS[integrator]
        if timestep is not None:
            if not (isinstance(timestep, (int, float)) and math.isfinite(timestep) and timestep > 0):
                raise ValueError(f"timestep must be positive and finite, got {timestep!r}")
            self.model.opt.timestep = float(timestep)
        self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        self.data = mujoco.MjData(self.model)
        self._scratch = mujoco.MjData(self.model)  # for quantities at qpos0 (set_params)
        self._statistics: dict[CartPoleParams, tuple] = {}  # set_params's, by parameters
        self.integrator = integrator
        self._ids = element_ids(self.model)
        self.qpos_x, self.qpos_theta = self._ids["qpos_x"], self._ids["qpos_theta"]
        self.dof_x, self.dof_theta = self._ids["dof_x"], self._ids["dof_theta"]
        self.offset = hinge_offset(configuration)
        self.params = params if xml is None else self.params_in_model()
        self._key = self._id(mujoco.mjtObj.mjOBJ_KEY, configuration)  # reset's keyframe
        # Derive constants once through the same routine that set_params uses, so that an
        # edit followed by a revert gives back this model bit for bit.
        mujoco.mj_setConst(self.model, self.data)
        self.reset()

    def _id(self, kind: mujoco.mjtObj, name: str) -> int:
        index = mujoco.mj_name2id(self.model, kind, name)
        if index < 0:
            raise ValueError(f"the MJCF has no {kind.name[6:].lower()} named {name!r}")
        return index

    @property
    def timestep(self) -> float:
        """Physics step, s."""
        return float(self.model.opt.timestep)

    def set_params(self, params: CartPoleParams) -> None:
        """Edit the model in place to ``params`` and recompute its derived quantities.

        Cart mass, bob mass and inertia, pendulum length (bob inertial, rod and bob geoms,
        bob site, bounding volumes), gravity, the joints' damping and dry friction and the
        motor's force limit (``actuator_ctrllimited``/``ctrlrange``; no limit is a range of
        ``[0, 0]``, the compiler's default); then ``mj_setConst``, the model statistics
        (``_update_statistics``) and ``mj_forward``.
        The state in ``data`` is kept.
        """
        if not isinstance(params, CartPoleParams):
            raise TypeError(f"params must be a CartPoleParams, got {type(params).__name__}")
        model = self.model
        write_params(model, self._ids, params)
        model.opt.gravity = (0.0, 0.0, -params.g)
        mujoco.mj_setConst(model, self.data)
        # The statistics are a function of the parameters alone: everything else they are
        # computed from was compiled and no edit moves it. Computed once per parameter set.
        _update_statistics(model, self._scratch, cache=self._statistics, key=params)
        self.params = params
        mujoco.mj_forward(model, self.data)

    def params_in_model(self) -> CartPoleParams:
        """The physical parameters the model holds now (read back from its arrays).

        Raises ``ValueError`` if the motor's control range is limited but not ``[-F, F]``."""
        m, ids = self.model, self._ids
        act = ids["motor"]
        force_limit = math.inf
        if m.actuator_ctrllimited[act]:
            low, high = (float(v) for v in m.actuator_ctrlrange[act])
            if low != -high:
                raise ValueError(f"the motor's ctrlrange must be symmetric [-F, F], got [{low!r}, {high!r}]")
            force_limit = high
        numerics = {n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, n) for n in ROD_NUMERICS}
        if all(i >= 0 for i in numerics.values()):  # a rod: the bob at l, the numerics' split and inertia
            rod = {n: float(m.numeric_data[m.numeric_adr[i]]) for n, i in numerics.items()}
            length = float(m.geom_pos[ids["bob"], 2])
        else:
            rod = {"bob_inertia": float(m.body_inertia[ids["pole"], 1])}
            length = float(m.body_ipos[ids["pole"], 2])
        params = CartPoleParams(
            M=float(m.body_mass[ids["cart"]]),
            m=float(m.body_mass[ids["pole"]]),
            l=length,
            g=float(-m.opt.gravity[2]),
            cart_damping=float(m.dof_damping[self.dof_x]),
            pivot_damping=float(m.dof_damping[self.dof_theta]),
            cart_coulomb=float(m.dof_frictionloss[self.dof_x]),
            force_limit=force_limit,
            **rod,
        )
        if (params.centre_distance, params.central_inertia) != (float(m.body_ipos[ids["pole"], 2]),
                                                                 float(m.body_inertia[ids["pole"], 1])):
            raise ValueError("the model's pendulum inertial is not the one its parameters give (ipmj.plant.mjcf.build_xml)")
        return params

    def xml(self) -> str:
        """The MJCF of the model as it is now (after edits): recompiles to the same dynamics."""
        return build_xml(self.params)

    # --- state in the paper's order -------------------------------------------------------

    def state(self) -> np.ndarray:
        """``[theta, theta_dot, x, x_dot]`` (rad, rad/s, m, m/s), shape (4,)."""
        d = self.data
        return np.array(
            [
                controller_angle(d.qpos[self.qpos_theta], self.configuration),
                d.qvel[self.dof_theta],
                d.qpos[self.qpos_x],
                d.qvel[self.dof_x],
            ]
        )

    def set_state(self, state: np.ndarray, *, time: float | None = None) -> None:
        """Set qpos/qvel from a paper-order ``state`` (shape (4,)), then ``mj_forward``."""
        state = np.asarray(state, dtype=float)
        if state.shape != (4,) or not np.all(np.isfinite(state)):
            raise ValueError(f"state must be 4 finite numbers [theta, theta_dot, x, x_dot], got {state!r}")
        d = self.data
        d.qpos[self.qpos_theta] = state[0] + self.offset
        d.qvel[self.dof_theta] = state[1]
        d.qpos[self.qpos_x] = state[2]
        d.qvel[self.dof_x] = state[3]
        if time is not None:
            d.time = time
        mujoco.mj_forward(self.model, d)

    def reset(self, state: np.ndarray | None = None) -> None:
        """Reset ``data`` to the configuration's keyframe, then to ``state`` if given."""
        mujoco.mj_resetDataKeyframe(self.model, self.data, self._key)
        if state is not None:
            self.set_state(state)
        else:
            mujoco.mj_forward(self.model, self.data)

    def warning_counts(self) -> dict[str, int]:
        """MuJoCo warnings raised so far in ``data``: name -> count (only non-zero ones)."""
        return warning_counts(self.data)


def warning_counts(data: mujoco.MjData) -> dict[str, int]:
    """MuJoCo warnings raised so far in ``data``: name -> count (only non-zero ones)."""
    numbers = data.warning.number  # one read of every counter, not one struct per warning
    if not numbers.any():
        return {}
    return {name: n for name, n in zip(_WARNING_NAMES, numbers.tolist()) if n}


#: The names of MuJoCo's warnings, by index (``warning_counts``).
_WARNING_NAMES = tuple(mujoco.mjtWarning(i).name for i in range(int(mujoco.mjtWarning.mjNWARNING)))


_shared = threading.local()


def shared_plant(configuration: str) -> CartPolePlant:
    """This thread's Table I plant of ``configuration`` (default integrator and timestep),
    compiled on first use (with the MJCF rewrite) and reused by every later call.

    Whoever uses it sets its parameters (``set_params``, proven equal to a recompile) and
    resets its data first, as ``ipmj.runs.scenario.run_scenario`` and ``ipmj.loop.simulation.simulate`` do.
    """
    plants = getattr(_shared, "plants", None)
    if plants is None:
        plants = _shared.plants = {}
    plant = plants.get(configuration)
    if plant is None:
        plant = plants[check_configuration(configuration)] = CartPolePlant(TABLE_I, configuration=configuration)
    return plant
