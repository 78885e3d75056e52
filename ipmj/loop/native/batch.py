"""Many runs in one MuJoCo model: each on its own copy of the cart-pole, stepped together.

MuJoCo's cost per step of a model this small is mostly fixed (the pipeline's passes, not the
two degrees of freedom): ``benchmarks/bench_batch.py`` measures K independent copies of the
cart-pole in one ``MjModel`` stepping at a fraction of K single models' cost. A batch of runs
(the candidates of a tuning generation) is therefore run as:

- ``BatchPlant``: K copies of the shipped MJCF attached to one world (``MjSpec``, names
  prefixed ``c<j>/``), each given its run's parameters by the same in-place edit as
  ``CartPolePlant.set_params`` (``ipmj.plant.mjcf.write_params``); gravity, the integrator and
  the timestep are the model's and must be the same for every run of a batch;
- ``NativeBatch``: one ``RunContext`` (``ipmj.loop.native.engine``) per run, addressing its copy's
  joints and motor, and the compiled ``batch_callback`` (``ipmj.loop.native.kernel``) calling the
  same tick for each. A run that stops leaves its copy unforced while the others go on; the
  batch ends at the horizon or when every run has stopped.

The copies are independent trees: MuJoCo computes each copy's dynamics with the operations
it uses for a single cart-pole, and a run's records are those of ``ipmj.loop.simulation.simulate`` bit
for bit (``tests/test_batch.py``). What would differ is global: MuJoCo's warnings are per
``mjData``, so a batch that raised any is run again one run at a time (``ipmj.loop.simulation``).
"""

from __future__ import annotations

import ctypes
import threading

import mujoco
import numpy as np

from ipmj.plant.equations import controller_angle, hinge_offset
from ipmj.loop.native import kernel
from ipmj.loop.native import layout as L
from ipmj.loop.native.engine import BATCH_TICKS, FIRST_BATCH_TICKS, CallbackScope, NativeResult, RunContext, address
from ipmj.plant.parameters import TABLE_I, CartPoleParams, check_configuration
from ipmj.plant.mjcf import INTEGRATORS, build_xml, compile_model, element_ids, warning_counts, write_params

__all__ = ["BatchPlant", "NativeBatch", "batch_plant", "prefix"]

#: The compiled batch callback, callable from Python: ``(slot address, mjData address)``.
_BATCH_KERNEL = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(kernel.batch_callback.address)


def prefix(j: int) -> str:
    """The name prefix of copy ``j`` in a batch model."""
    return f"c{j}/"


class BatchPlant:
    """``copies`` cart-poles in one ``MjModel``/``MjData`` (module docstring).

    Args:
        copies: how many (>= 1).
        configuration: ``upright`` or ``hanging``, for every copy.
        integrator: as ``CartPolePlant`` (default RK4); the timestep is the MJCF's.
    """

    def __init__(self, copies: int, *, configuration: str = "upright", integrator: str = "RK4") -> None:
        if isinstance(copies, bool) or not isinstance(copies, int) or copies < 1:
            raise ValueError(f"copies must be a positive integer, got {copies!r}")
        self.configuration = check_configuration(configuration)
        xml = build_xml(TABLE_I, scene=False)
        world = mujoco.MjSpec.from_string(xml)
        # Keep the options, defaults and assets; the copies bring their own bodies and motors.
        world.delete(world.body("cart"))
        for element in list(world.actuators) + list(world.keys):
            world.delete(element)
        for j in range(copies):
            child = mujoco.MjSpec.from_string(xml)
            for key in list(child.keys):
                child.delete(key)
            world.worldbody.add_frame().attach_body(child.body("cart"), prefix(j), "")
        self.model = compile_model(world.compile)
        self.model.opt.integrator = INTEGRATORS[integrator]
        self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)  # as CartPolePlant
        self.data = mujoco.MjData(self.model)
        self.integrator = integrator
        self.copies = copies
        self.ids = [element_ids(self.model, prefix(j)) for j in range(copies)]
        self.offset = hinge_offset(configuration)
        self.params: list[CartPoleParams] = [TABLE_I] * copies
        self.gravity = TABLE_I.g

    @property
    def timestep(self) -> float:
        """Physics step, s."""
        return float(self.model.opt.timestep)

    def set_params(self, params: list[CartPoleParams]) -> None:
        """Give copy ``j`` the parameters ``params[j]`` (one per copy, one gravity for all),
        then ``mj_setConst``; the state is reset by ``reset``."""
        if len(params) != self.copies:
            raise ValueError(f"params must have one entry per copy ({self.copies}), got {len(params)}")
        gravities = {p.g for p in params}
        if len(gravities) != 1:
            raise ValueError(f"the copies of a batch share gravity; got g = {sorted(gravities)}")
        for ids, p in zip(self.ids, params):
            write_params(self.model, ids, p)
        self.gravity = gravities.pop()
        self.model.opt.gravity = (0.0, 0.0, -self.gravity)
        mujoco.mj_setConst(self.model, self.data)
        self.params = list(params)

    def reset(self, states: list[np.ndarray | None] | None = None) -> None:
        """Every copy at the configuration's equilibrium (``states[j]``, paper order, where
        given), time 0, no force; then ``mj_forward``."""
        d = self.data
        if states is not None and len(states) != self.copies:
            raise ValueError(f"states must have one entry per copy ({self.copies}), got {len(states)}")
        for s in states or ():
            if s is not None and (np.shape(s) != (4,) or not np.all(np.isfinite(s))):
                raise ValueError(f"state must be 4 finite numbers [theta, theta_dot, x, x_dot], got {s!r}")
        mujoco.mj_resetData(self.model, d)
        for j, ids in enumerate(self.ids):
            s = None if states is None else states[j]
            theta, theta_dot, x, x_dot = (0.0, 0.0, 0.0, 0.0) if s is None else (float(v) for v in s)
            d.qpos[ids["qpos_theta"]] = theta + self.offset
            d.qpos[ids["qpos_x"]] = x
            d.qvel[ids["dof_theta"]] = theta_dot
            d.qvel[ids["dof_x"]] = x_dot
        mujoco.mj_forward(self.model, d)

    def state(self, j: int) -> np.ndarray:
        """Copy ``j``'s ``[theta, theta_dot, x, x_dot]`` (the controller's angle), shape (4,)."""
        ids, d = self.ids[j], self.data
        return np.array([controller_angle(d.qpos[ids["qpos_theta"]], self.configuration), d.qvel[ids["dof_theta"]],
                         d.qpos[ids["qpos_x"]], d.qvel[ids["dof_x"]]])

    def warning_counts(self) -> dict[str, int]:
        """MuJoCo warnings raised so far in the batch's ``data`` (non-zero ones)."""
        return warning_counts(self.data)


_plants = threading.local()


def batch_plant(copies: int, configuration: str) -> BatchPlant:
    """This thread's batch plant of ``copies`` copies on ``configuration``, built on first use
    (a compile whose cost grows with the copies) and reused: its users set every copy's
    parameters and reset it."""
    cache = getattr(_plants, "cache", None)
    if cache is None:
        cache = _plants.cache = {}
    key = (int(copies), check_configuration(configuration))
    plant = cache.get(key)
    if plant is None:
        plant = cache[key] = BatchPlant(int(copies), configuration=configuration)
    return plant


class NativeBatch(CallbackScope):
    """The runs of ``contexts`` (one ``RunContext`` per copy of ``plant``, all of the same
    length and steps per tick) stepped together, as a context manager like ``NativeLoop``."""

    def __init__(self, plant: BatchPlant, contexts: list[RunContext], *, steps_per_tick: int) -> None:
        if len(contexts) != plant.copies:
            raise ValueError(f"one context per copy: {plant.copies} copies, {len(contexts)} contexts")
        if len({c.ticks for c in contexts}) != 1:
            raise ValueError("the runs of a batch must have the same number of ticks")
        self.plant, self.contexts, self.steps = plant, contexts, int(steps_per_tick)
        self.ticks = contexts[0].ticks
        self.table = np.array([len(contexts)] + [c.address for c in contexts], dtype=np.int64)
        self._table_address = address(self.table)
        self._slot = np.array([self._table_address], dtype=np.int64)
        self._slot_address = address(self._slot)

    def _handler(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        _BATCH_KERNEL(self._slot_address, self.plant.data._address)

    def callback_scope(self) -> tuple[mujoco.MjData, int, int]:
        return self.plant.data, kernel.batch_callback.address, self._table_address

    def run(self, batch_ticks: int = BATCH_TICKS) -> list[NativeResult]:
        """Step (inside the ``with`` block) until the horizon or until every run has stopped,
        ``mj_step(..., nstep)`` in chunks growing from ``FIRST_BATCH_TICKS`` to
        ``batch_ticks`` ticks; the records of each run, in the contexts' order."""
        model, data = self.plant.model, self.plant.data
        total = self.ticks * self.steps
        largest = max(1, int(batch_ticks))
        chunk = min(FIRST_BATCH_TICKS, largest)
        done = 0
        stops = [c.ci[L.CTX_STOP:L.CTX_STOP + 1] for c in self.contexts]
        while done < total:
            nstep = min(chunk * self.steps, total - done)
            chunk = min(2 * chunk, largest)
            mujoco.mj_step(model, data, nstep=nstep)
            done += nstep
            if all(s[0] != L.STOP_NONE for s in stops):
                break
        return [c.result() for c in self.contexts]
