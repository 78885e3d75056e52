"""The native engine: a lowered controller run as MuJoCo's native control callback.

``NativeLoop`` holds one run's context (``ipmj.loop.native.layout``): the addresses of MuJoCo's
``qpos``/``qvel``/``ctrl`` and step counter, of the pre-sampled reference and disturbance, of
the preallocated records, and of the lowered controller (``ipmj.loop.native.lower``). Inside its
``with`` block the compiled callback (``ipmj.loop.native.kernel``) is installed through
``ipmj.loop.callbacks.control_callback``: directly, as a native function pointer, while no other
handler or previous callback is active (MuJoCo then calls it without entering Python);
otherwise through the dispatcher, by a Python handler that calls the same compiled code.

``NativeLoop.run`` steps the whole run in C, ``mj_step(model, data, nstep)`` in batches that
grow from ``FIRST_BATCH_TICKS`` to ``BATCH_TICKS`` ticks. A run that stops (at a tick) stops
evaluating; MuJoCo finishes the batch; the batch is then rewound (``mj_copyData`` from a copy
taken at its start, and the controller's memory) and stepped again exactly to the end of the
stop tick, so that the plant's data, its warning counters and the ``Run`` are what the Python
engine leaves.
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
import sys
import threading
import weakref

import mujoco
import numpy as np

from ipmj.loop.callbacks import control_callback
from ipmj.loop.native import kernel
from ipmj.loop.native import layout as L
from ipmj.loop.native.compiling import cache_directory
from ipmj.loop.native.lower import Program
from ipmj.plant.mjcf import CartPolePlant
from ipmj.plant.sensors import SensorModel

__all__ = ["NativeLoop", "CallbackScope", "RunContext", "NativeResult", "take_trampoline", "give_back_trampoline",
           "BATCH_TICKS", "FIRST_BATCH_TICKS", "compile_note"]

#: Ticks stepped per ``mj_step(..., nstep)`` call at most: large enough that the Python
#: between two batches (a copy of mjData among it) is lost in the physics.
BATCH_TICKS = 2000
#: The first batch, doubled batch after batch up to ``BATCH_TICKS``: a run that falls early
#: (the paper's upright gains fall within a second) rewinds and repeats little physics.
FIRST_BATCH_TICKS = 250

_TIMER_STEP = int(mujoco.mjtTimer.mjTIMER_STEP)
_CALLBACK_TYPE = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)
#: The compiled callback, callable from Python: ``(slot address, mjData address)``.
_KERNEL = _CALLBACK_TYPE(kernel.callback.address)


class _Trampoline:
    """``void ipmj_control(const mjModel*, mjData*)`` calling the compiled callback at
    ``target`` as ``callback(slot, d)``: the address of its own ``slot`` (int64[1], the run's
    context address) is baked in. Built by
    llvmlite at run time (numba's cached callback cannot hold a per-process address)."""

    def __init__(self, target: int) -> None:
        import llvmlite.binding as llvm
        from llvmlite import ir

        self.slot = np.zeros(1, dtype=np.int64)
        self.target = int(target)
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i8p])
        module = ir.Module(name="ipmj_native_trampoline")
        fn = ir.Function(module, fnty, name="ipmj_control")
        b = ir.IRBuilder(fn.append_basic_block())
        target = b.inttoptr(ir.Constant(ir.IntType(64), target), fnty.as_pointer())
        slot = b.inttoptr(ir.Constant(ir.IntType(64), self.slot.ctypes.data), i8p)
        b.call(target, [slot, fn.args[1]])
        b.ret_void()
        llvm.initialize_native_target()
        llvm.initialize_native_asmprinter()
        parsed = llvm.parse_assembly(str(module))
        parsed.verify()
        machine = llvm.Target.from_default_triple().create_target_machine()
        self._engine = llvm.create_mcjit_compiler(parsed, machine)  # owns the machine code
        self._engine.finalize_object()
        self.pointer = _CALLBACK_TYPE(self._engine.get_function_address("ipmj_control"))


_NO_BYTES = ctypes.c_char * 0


def address(array: np.ndarray) -> int:
    """``array.ctypes.data`` (the address of its first element) at a fraction of the cost: the
    address of a zero-length ctypes view of its buffer, which needs a writable C-contiguous
    array; any other is asked the slow way. A run's set-up takes about twenty."""
    try:
        return ctypes.addressof(_NO_BYTES.from_buffer(array))
    except (TypeError, ValueError, BufferError):
        return array.ctypes.data


_free: dict[int, list[_Trampoline]] = {}
_lock = threading.Lock()


def take_trampoline(target: int) -> _Trampoline:
    """A free trampoline to the compiled callback at ``target`` (built on first need)."""
    with _lock:
        free = _free.setdefault(target, [])
        return free.pop() if free else _Trampoline(target)


def give_back_trampoline(trampoline: _Trampoline) -> None:
    """Return ``trampoline`` (its slot cleared) to the free list of its target."""
    trampoline.slot[0] = 0
    with _lock:
        _free.setdefault(trampoline.target, []).append(trampoline)
_noted = False


def compile_note() -> str | None:
    """One line on stderr, once per process, if this process compiled the callback (the
    first run after an install or an edit of ``ipmj.loop.native``); returns it, or None."""
    global _noted
    if _noted or not kernel.COMPILED_NOW:
        return None
    _noted = True
    note = (f"ipmj: compiled the native engine in {kernel.COMPILE_SECONDS:.1f} s "
            f"(cached in {cache_directory()}; later processes load it)")
    print(note, file=sys.stderr)
    return note


_backups: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _backup(plant: CartPolePlant) -> mujoco.MjData:
    """A second MjData of the plant's model, for rewinding a batch (kept: allocating one is slow)."""
    entry = _backups.get(plant)
    if entry is None or entry[0] is not plant.model:
        entry = (plant.model, mujoco.MjData(plant.model))
        _backups[plant] = entry
    return entry[1]


@dataclasses.dataclass
class NativeResult:
    """What a native run recorded: ``count`` ticks (the stop tick included).

    Attributes:
        count: ticks recorded.
        state: (count, 4); commanded, applied: (count,) N; internals: (count, width).
        stop: ``layout.STOP_*`` (``STOP_NONE`` for a run that went through).
        stop_force: the non-finite force that stopped the run (``STOP_NONFINITE_FORCE``).
        evaluations: ticks at which the controller was evaluated.
        measured: (count, 4) what the controller saw, or None without a sensor model.
    """

    count: int
    state: np.ndarray
    commanded: np.ndarray
    applied: np.ndarray
    internals: np.ndarray
    stop: int
    stop_force: float
    evaluations: int
    measured: np.ndarray | None = None


class RunContext:
    """One run's context (``ipmj.loop.native.layout``): the ``CTX_*``/``CTXF_*`` arrays the compiled
    tick reads, and the records and controller memory they point to.

    Args:
        data: the ``MjData`` the run steps in.
        indices: ``(qpos theta, qpos x, dof theta, dof x)`` of the run's cart-pole in ``data``.
        offset: the hinge angle of the configuration's equilibrium, rad.
        actuator: the index of the run's motor in ``data.ctrl``.
        program, reference, disturbance, steps_per_tick, angle_limit, track_limit,
        force_limit, sensors, noise: as ``NativeLoop`` (``force_limit`` already the smaller
        of the run's and the plant's).
    """

    def __init__(self, data: mujoco.MjData, indices: tuple[int, int, int, int], offset: float, actuator: int,
                 program: Program, reference: np.ndarray, disturbance: np.ndarray, *, steps_per_tick: int,
                 angle_limit: float, track_limit: float, force_limit: float, sensors: SensorModel | None = None,
                 noise: np.ndarray | None = None) -> None:
        n = len(reference)
        self.ticks = n
        self.keep = keep = {
            "reference": np.ascontiguousarray(reference, dtype=np.float64),
            "disturbance": np.ascontiguousarray(disturbance, dtype=np.float64),
            "state": np.empty((n, 4)), "commanded": np.empty(n), "applied": np.empty(n),
            "internals": np.empty((n, program.width)), "program": program.program,
            "parameters": program.parameters, "memory": program.memory.copy(), "fuzzy": program.fuzzy,
            "measured": np.empty((n, 4)),
            "noise": None if noise is None else np.ascontiguousarray(noise, dtype=np.float64).reshape(n, 4),
        }
        self.sensing = sensors is not None and sensors.active
        self.memory = keep["memory"]
        counter = data.timer.number
        ci = np.zeros(L.CTX_SIZE, dtype=np.int64)
        cf = np.zeros(L.CTXF_SIZE, dtype=np.float64)
        ci[L.CTX_DATA] = data._address
        ci[L.CTX_QPOS], ci[L.CTX_QVEL] = address(data.qpos), address(data.qvel)
        ci[L.CTX_CTRL] = address(data.ctrl) + data.ctrl.strides[0] * int(actuator)
        ci[L.CTX_STEP_COUNTER] = address(counter) + counter.strides[0] * _TIMER_STEP
        ci[L.CTX_START] = int(counter[_TIMER_STEP])
        ci[L.CTX_STEPS], ci[L.CTX_TICKS] = int(steps_per_tick), n
        ci[L.CTX_IQ], ci[L.CTX_IX], ci[L.CTX_DQ], ci[L.CTX_DX] = indices
        for field, name in ((L.CTX_REFERENCE, "reference"), (L.CTX_DISTURBANCE, "disturbance"),
                            (L.CTX_STATE, "state"), (L.CTX_COMMANDED, "commanded"), (L.CTX_APPLIED, "applied"),
                            (L.CTX_INTERNALS, "internals"), (L.CTX_PROGRAM, "program"),
                            (L.CTX_PARAMETERS, "parameters"), (L.CTX_MEMORY, "memory"), (L.CTX_FUZZY, "fuzzy")):
            ci[field] = address(keep[name])
        ci[L.CTX_WIDTH] = program.width
        ci[L.CTX_PROGRAM_SIZE], ci[L.CTX_PARAMETERS_SIZE] = len(program.program), len(program.parameters)
        ci[L.CTX_MEMORY_SIZE], ci[L.CTX_FUZZY_SIZE] = len(program.memory), len(program.fuzzy)
        ci[L.CTX_FLOATS] = address(cf)
        ci[L.CTX_SATURATES] = int(math.isfinite(force_limit))
        cf[L.CTXF_OFFSET] = offset
        if self.sensing:
            ci[L.CTX_SENSING], ci[L.CTX_DELAY] = 1, sensors.delay_ticks
            ci[L.CTX_MEASURED] = address(keep["measured"])
            ci[L.CTX_NOISE] = 0 if keep["noise"] is None else address(keep["noise"])
            cf[L.CTXF_QUANTIZATION:L.CTXF_QUANTIZATION + 4] = sensors.quantization
        cf[L.CTXF_ANGLE_LIMIT], cf[L.CTXF_TRACK_LIMIT], cf[L.CTXF_FORCE_LIMIT] = angle_limit, track_limit, force_limit
        self.ci, self.cf = ci, cf
        self.address = address(ci)  # of the context, what the compiled tick is given

    @property
    def stopped(self) -> bool:
        return bool(self.ci[L.CTX_STOP] != L.STOP_NONE)

    def result(self) -> NativeResult:
        """The records so far (copies where the run ended early)."""
        ci, keep = self.ci, self.keep
        stop, k = int(ci[L.CTX_STOP]), int(ci[L.CTX_NEXT])
        count = k + 1 if stop != L.STOP_NONE else k
        arrays = [keep[name] for name in ("state", "commanded", "applied", "internals", "measured")]
        if count < self.ticks:
            arrays = [a[:count].copy() for a in arrays]
        state, commanded, applied, internals, measured = arrays
        if stop != L.STOP_NONE:
            # The tick that ended the run has no force (NaN, as the Python engine records it),
            # and no signals unless the controller was evaluated there.
            commanded[k] = applied[k] = np.nan
            if stop != L.STOP_NONFINITE_FORCE:
                internals[k] = np.nan
        return NativeResult(count=count, state=state, commanded=commanded, applied=applied, internals=internals,
                            stop=stop, stop_force=float(self.cf[L.CTXF_STOP_FORCE]),
                            evaluations=int(ci[L.CTX_EVALUATIONS]), measured=measured if self.sensing else None)


class CallbackScope:
    """Inside its ``with`` block, a compiled callback is MuJoCo's control callback for one
    ``MjData`` (``ipmj.loop.callbacks.control_callback``: directly as a native pointer through a
    trampoline, or through the subclass's Python ``_handler``), and it is removed on every exit
    path. ``NativeLoop`` and ``ipmj.loop.native.batch.NativeBatch`` are its two kinds."""

    _trampoline: _Trampoline | None = None
    _context = None

    def callback_scope(self) -> tuple[mujoco.MjData, int, int]:
        """``(data, address of the compiled callback, the value of its slot)``."""
        raise NotImplementedError

    def _handler(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        raise NotImplementedError

    def __enter__(self):
        data, target, slot = self.callback_scope()
        self._trampoline = take_trampoline(target)
        self._trampoline.slot[0] = slot
        self._context = control_callback(data, self._handler, handler_checks_data=True,
                                          native=self._trampoline.pointer)
        try:
            self._context.__enter__()
        except BaseException:
            self._release()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self._context.__exit__(*exc)
        finally:
            self._release()

    def _release(self) -> None:
        t, self._trampoline = self._trampoline, None
        if t is not None:
            give_back_trampoline(t)


class NativeLoop(CallbackScope):
    """One native run of ``program`` on ``plant`` (its data already reset), as a context manager.

    Args:
        plant: the MuJoCo plant.
        program: the lowered controller (``ipmj.loop.native.lower.lower``); its arrays are not changed.
        reference, disturbance: (ticks,) the pre-sampled reference and disturbance (N).
        steps_per_tick: physics steps per control tick.
        sensors, noise: the sensor model (``ipmj.plant.sensors``) and its (ticks, 4) pre-sampled
            noise (None: none).
        angle_limit, track_limit: rad, m; force_limit: N (``inf``: no saturation); the plant's
            own limit (``plant.params.force_limit``) applies too, so that the recorded applied
            force is the one MuJoCo's ``ctrlrange`` clamp would apply.
    """

    def __init__(self, plant: CartPolePlant, program: Program, reference: np.ndarray, disturbance: np.ndarray,
                 *, steps_per_tick: int, angle_limit: float, track_limit: float, force_limit: float,
                 sensors: SensorModel | None = None, noise: np.ndarray | None = None) -> None:
        self.plant, self.ticks, self.steps = plant, len(reference), int(steps_per_tick)
        self.context = RunContext(plant.data, (plant.qpos_theta, plant.qpos_x, plant.dof_theta, plant.dof_x),
                                  plant.offset, 0, program, reference, disturbance, steps_per_tick=steps_per_tick,
                                  angle_limit=angle_limit, track_limit=track_limit,
                                  force_limit=min(force_limit, plant.params.force_limit), sensors=sensors, noise=noise)
        self.ci, self.cf, self.memory = self.context.ci, self.context.cf, self.context.memory
        self._slot = np.array([self.context.address], dtype=np.int64)  # for the Python handler
        self._slot_address = address(self._slot)
        self._data_address = plant.data._address

    # --- installing the callback ---------------------------------------------------------

    def _handler(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        _KERNEL(self._slot_address, self._data_address)  # the dispatcher routes only our data here

    def callback_scope(self) -> tuple[mujoco.MjData, int, int]:
        return self.plant.data, kernel.callback.address, self.context.address

    # --- stepping ------------------------------------------------------------------------

    @property
    def stopped(self) -> bool:
        return bool(self.ci[L.CTX_STOP] != L.STOP_NONE)

    @property
    def evaluations(self) -> int:
        """Ticks at which the controller has been evaluated so far."""
        return int(self.ci[L.CTX_EVALUATIONS])

    def step(self, nstep: int) -> None:
        """``mj_step`` ``nstep`` times (inside the ``with`` block)."""
        mujoco.mj_step(self.plant.model, self.plant.data, nstep=int(nstep))

    def run(self, batch_ticks: int = BATCH_TICKS) -> NativeResult:
        """Step every tick (inside the ``with`` block), in batches of at most ``batch_ticks``
        ticks; the records (see the module docstring)."""
        model, data, ci, steps = self.plant.model, self.plant.data, self.ci, self.steps
        backup = _backup(self.plant)
        memory = self.memory
        saved = memory.copy()
        total = self.ticks * steps
        largest = max(1, int(batch_ticks))
        batch = min(FIRST_BATCH_TICKS, largest)
        done = 0
        step, copy = mujoco.mj_step, mujoco.mj_copyData
        while done < total:
            nstep = min(batch * steps, total - done)
            batch = min(2 * batch, largest)
            copy(backup, model, data)
            saved[:] = memory
            next_tick, evaluations = int(ci[L.CTX_NEXT]), int(ci[L.CTX_EVALUATIONS])
            step(model, data, nstep=nstep)
            if ci[L.CTX_STOP] != L.STOP_NONE:
                stop, k = int(ci[L.CTX_STOP]), int(ci[L.CTX_NEXT])
                target = (k + 1) * steps - done  # the Python engine stops after this tick's steps
                if target < nstep:
                    copy(data, model, backup)
                    memory[:] = saved
                    ci[L.CTX_NEXT], ci[L.CTX_EVALUATIONS], ci[L.CTX_STOP] = next_tick, evaluations, L.STOP_NONE
                    step(model, data, nstep=target)
                    if int(ci[L.CTX_STOP]) != stop or int(ci[L.CTX_NEXT]) != k:
                        raise RuntimeError("a rewound batch did not repeat itself: the physics is not deterministic")
                break
            done += nstep
        return self.result()

    def result(self) -> NativeResult:
        """The records so far (copies where the run ended early)."""
        return self.context.result()
