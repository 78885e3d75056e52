"""Lowering: a controller object becomes the flat arrays the compiled callback reads.

Only the exact classes of ``ipmj.controllers`` are lowered (a subclass may override the
law): ``LQRController``, ``PID``, ``AdaptivePID``, ``FuzzyPIDController`` (with a
``CompiledFuzzyInference``), ``HybridLoop``, and a ``LoopSum`` of the four loop classes; and
a plug-in controller (``ipmj.gains.plugins``) with a compiled step: its ``compiled_step`` (a numba
``njit`` function), ``parameters`` and ``memory`` (1-D float64), ``layout.TOP_PLUGIN``.
Everything is read from the objects' public attributes (gains, settings, the discretised
reference model, the rule base); the memory starts where each class's ``reset()`` puts it.
This module does not import numba (a plug-in's compiled step does: ``ipmj.loop.native.steps``).
"""

from __future__ import annotations

import dataclasses
import weakref

import numpy as np

from ipmj.controllers.fuzzy import CompiledFuzzyInference, FuzzyPIDController, LinguisticVariable
from ipmj.controllers.hybrid import HybridLoop
from ipmj.controllers.lqr import LQRController
from ipmj.controllers.mrac import AdaptivePID
from ipmj.controllers.pid import PID, LoopSum
from ipmj.loop.native import layout as L

__all__ = ["Program", "lower", "supports", "has_compiled_step", "fuzzy_block"]

_LOOP_CLASSES = (PID, AdaptivePID, FuzzyPIDController, HybridLoop)
_LOOP_KINDS = {PID: L.LOOP_PID, AdaptivePID: L.LOOP_ADAPTIVE, FuzzyPIDController: L.LOOP_FUZZY,
               HybridLoop: L.LOOP_HYBRID}


@dataclasses.dataclass(frozen=True)
class Program:
    """A lowered controller.

    Attributes:
        program: (P,) int64, ``[top kind, loops, LOOP_FIELDS per loop]``.
        parameters: (Q,) float64, gains and settings.
        memory: (S,) float64, the internal state as ``reset()`` leaves it.
        fuzzy: (F,) float64, the rule bases (at least one element).
        width: number of internal signals per tick (``len(controller.signal_names)``).
    """

    program: np.ndarray
    parameters: np.ndarray
    memory: np.ndarray
    fuzzy: np.ndarray
    width: int


def supports(controller: object) -> bool:
    """Whether ``controller`` has a compiled twin (its exact class, and its parts', are ipmj's)
    or a compiled step (a plug-in's ``compiled_step``)."""
    cls = type(controller)
    if getattr(controller, "compiled_step", None) is not None:
        return has_compiled_step(controller)
    if cls is LQRController:
        return True
    if cls is LoopSum:
        return all(_loop_supported(loop) for loop, _, _ in controller.loops)
    return _loop_supported(controller)


def has_compiled_step(controller: object) -> bool:
    """Whether ``controller.compiled_step`` is a numba ``njit`` function (``ipmj.loop.native.steps``)."""
    step = getattr(controller, "compiled_step", None)
    if step is None:
        return False
    from ipmj.loop.native.steps import is_compiled

    return is_compiled(step)


def _plugin_block(controller: object, name: str) -> np.ndarray:
    given = getattr(controller, name, None)
    value = None if given is None else np.asarray(given, dtype=np.float64)
    if value is None or value.ndim != 1:
        raise TypeError(f"{type(controller).__name__}.{name} must be a 1-D array of float64 for its compiled step, "
                        f"got {given!r}")
    return value


def _lower_plugin(controller: object, control_period: float) -> Program:
    from ipmj.loop.native.steps import step_address

    parameters, memory = _plugin_block(controller, "parameters"), _plugin_block(controller, "memory")
    width = len(controller.signal_names)
    program = [L.TOP_PLUGIN, 0, step_address(controller.compiled_step), len(parameters), len(memory), width]
    return Program(program=np.array(program, dtype=np.int64),
                   parameters=np.concatenate([[float(control_period)], parameters]),
                   memory=np.concatenate([[0.0], memory]), fuzzy=np.zeros(1), width=width)


def _loop_supported(loop: object) -> bool:
    cls = type(loop)
    if cls is FuzzyPIDController:
        return type(loop.inference) is CompiledFuzzyInference
    if cls is HybridLoop:
        return _loop_supported(loop.fuzzy) and type(loop.adaptive) is AdaptivePID
    return cls in (PID, AdaptivePID)


class _Builder:
    def __init__(self) -> None:
        self.program: list[int] = []
        self.parameters: list[float] = []
        self.memory: list[float] = []
        self.fuzzy: list[np.ndarray] = []  # the blocks, joined at the end
        self.fuzzy_size = 0
        self.blocks: dict[int, int] = {}  # id(inference) -> offset in fuzzy
        self.width = 0

    def fuzzy_offset(self, inference: CompiledFuzzyInference) -> int:
        key = id(inference)
        if key not in self.blocks:
            self.blocks[key] = self.fuzzy_size
            block = _block_array(inference)
            self.fuzzy.append(block)
            self.fuzzy_size += len(block)
        return self.blocks[key]

    def pid(self, c: PID) -> None:
        self.parameters += [c.kp, c.ki, c.kd, c.dt, c.dt / (c.tf + c.dt), c.output_limit]
        self.memory += [0.0, 0.0, 0.0, 1.0]  # e, integral, derivative, first sample

    def adaptive(self, c: AdaptivePID) -> None:
        self.parameters += [c.kp, c.ki, c.kd, c.dt, c.dt / (c.tf + c.dt), c.gamma_p, c.gamma_i, c.gamma_d,
                            c.gamma_feedback, c.parameter_limit, float(c.normalised), c.normalisation_constant,
                            float(c.feedback_sensitivity == "filtered")]
        for model in (c.model, c.output_filter):
            ad, bd = model.Ad.tolist(), model.Bd.tolist()  # Python floats, as float() of each gives
            self.parameters += [ad[0][0], ad[0][1], ad[1][0], ad[1][1], bd[0][0], bd[1][0]]
        # theta1..3, theta_fb, integral, derivative, lambda3, first, model, filter, signals
        self.memory += [1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

    def fuzzy_pid(self, c: FuzzyPIDController) -> None:
        block = self.fuzzy_offset(c.inference)
        self.parameters += [c.kp, c.ki, c.kd, c.sample_time, c.pi_scale, c.de_scale, c.output_scale, c.sign,
                            float(block)]
        n_out = len(c.inference.rule_base.output.terms)
        self.memory += [0.0, 0.0, 0.0] + [0.0] * n_out  # integral, previous error, has one; cuts

    def block(self, add, part, parameters: int, memory: int) -> None:
        """Append ``part``'s blocks; their sizes must be the layout's (the kernel's offsets)."""
        p, m = len(self.parameters), len(self.memory)
        add(part)
        if len(self.parameters) - p != parameters or len(self.memory) - m != memory:
            raise RuntimeError(f"the {type(part).__name__} block does not match ipmj.loop.native.layout")

    def loop(self, loop: object, sign: float, tracks: bool, direct: bool) -> None:
        kind = _LOOP_KINDS[type(loop)]
        self.program += [kind, loop.output_index, int(tracks), int(direct), len(self.parameters),
                         len(self.memory), self.width]
        self.parameters.append(float(sign))
        fuzzy = loop.fuzzy if kind == L.LOOP_HYBRID else loop
        if kind == L.LOOP_PID:
            self.block(self.pid, loop, L.PID_PARAMETERS, L.PID_MEMORY)
        elif kind == L.LOOP_ADAPTIVE:
            self.block(self.adaptive, loop, L.AD_PARAMETERS, L.AD_MEMORY)
        if kind in (L.LOOP_FUZZY, L.LOOP_HYBRID):
            n_out = len(fuzzy.inference.rule_base.output.terms)
            self.block(self.fuzzy_pid, fuzzy, L.FZ_PARAMETERS, L.FZ_MEMORY_BASE + n_out)
        if kind == L.LOOP_HYBRID:
            self.block(self.adaptive, loop.adaptive, L.AD_PARAMETERS, L.AD_MEMORY)
        self.width += len(loop.signal_names)


def lower(controller: object, *, control_period: float = 0.001) -> Program:
    """The flat arrays of ``controller``; ``TypeError`` if it has no compiled twin (``supports``).
    ``control_period`` (s) gives a plug-in's compiled step its time (``layout.TOP_PLUGIN``)."""
    if not supports(controller):
        raise TypeError(f"{type(controller).__name__} has no compiled twin in ipmj.loop.native")
    if has_compiled_step(controller):
        return _lower_plugin(controller, control_period)
    b = _Builder()
    if type(controller) is LQRController:
        velocity = controller.task_output == "velocity"
        b.program += [L.TOP_LQR_VELOCITY if velocity else L.TOP_LQR_POSITION, 0]
        b.parameters += [float(v) for v in controller.K] + [controller.N, float(controller.dt)]
        b.memory.append(0.0)  # x_ref
        b.width = 1 if velocity else 0
    elif type(controller) is LoopSum:
        b.program += [L.TOP_LOOPS, len(controller.loops)]
        for loop, sign, tracks in controller.loops:
            b.loop(loop, sign, tracks, direct=False)
    else:
        b.program += [L.TOP_LOOPS, 1]
        b.loop(controller, 1.0, True, direct=True)
    if b.width != len(controller.signal_names):
        raise RuntimeError(f"lowered {b.width} signals for the {len(controller.signal_names)} signal_names "
                           f"of {type(controller).__name__}")
    return Program(
        program=np.array(b.program, dtype=np.int64),
        parameters=np.array(b.parameters or [0.0], dtype=np.float64),
        memory=np.array(b.memory or [0.0], dtype=np.float64),
        fuzzy=np.concatenate(b.fuzzy) if b.fuzzy else np.zeros(1),
        width=b.width,
    )


def _partition(var: LinguisticVariable) -> list[float]:
    # The same numbers as CompiledFuzzyInference's partitions (which it has validated).
    corners = [t.corners for t in var.terms]
    n = len(corners)
    ov_lo = [corners[k][2] for k in range(n - 1)]
    ov_hi = [corners[k][3] for k in range(n - 1)]
    return [var.universe[0], var.universe[1], *ov_lo, *ov_hi, *[h - lo for lo, h in zip(ov_lo, ov_hi)]]


_BLOCKS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def fuzzy_block(inference: CompiledFuzzyInference) -> list[float]:
    """The rule base of ``inference`` as a ``fuzzy`` block (``layout.FB_*``); cached per
    object, since an evaluator and its frozen rule base never change."""
    cached = _BLOCKS.get(inference)
    if cached is not None:
        return cached
    rb = inference.rule_base
    out = rb.output
    cores = [(k, t.corners[1], t.corners[2]) for k, t in enumerate(out.terms) if t.corners[2] > t.corners[1]]
    grid = rb.grid(out).tolist()
    block = [float(len(rb.pi_error.terms)), float(len(rb.error_change.terms)), float(len(out.terms)),
             float(len(cores)), float(len(grid)), (len(grid) - 1) / (grid[-1] - grid[0])]
    block += _partition(rb.pi_error) + _partition(rb.error_change) + _partition(out)
    for k, lo, hi in cores:
        block += [float(k), lo, hi]
    block += [float(m) for row in rb.table for m in row]
    block += grid
    _BLOCKS[inference] = block
    return block


_BLOCK_ARRAYS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _block_array(inference: CompiledFuzzyInference) -> np.ndarray:
    """``fuzzy_block(inference)`` as a float64 array, cached like it (a rule base is a few
    hundred numbers: converting the list again for every run would cost more than the copy
    ``lower`` joins the blocks into). Read only: every program gets its own copy."""
    cached = _BLOCK_ARRAYS.get(inference)
    if cached is None:
        cached = _BLOCK_ARRAYS[inference] = np.array(fuzzy_block(inference), dtype=np.float64)
        cached.flags.writeable = False
    return cached
