"""Plug-in controllers' compiled steps: a user's numba ``njit`` step becomes a C function that
the native kernel calls from MuJoCo's control callback (``ipmj.loop.native.layout.TOP_PLUGIN``).

The step's signature (``ipmj.gains.plugins``, the contract)::

    step(parameters, memory, state, t, reference, signals) -> force

on C-contiguous float64 arrays of shapes (P,), (S,), (4,) and (len(signal_names),), with
``t`` (s) and ``reference`` floats; it returns the force (N), advances ``memory`` and writes
``signals``. The adapter made here (``step_address``) is a ``cfunc`` that views the kernel's
pointers as those arrays and calls the step; it is compiled once per step function and
process (a closure: numba cannot cache it on disk).
"""

from __future__ import annotations

from typing import Any

import numba
from numba import types

__all__ = ["ADAPTER_SIGNATURE", "step_address", "is_compiled"]

_F64P = types.CPointer(types.float64)
#: ``double adapter(double *parameters, int64 n, double *memory, int64 n, double *state,
#: double t, double reference, double *signals, int64 n)``.
ADAPTER_SIGNATURE = types.float64(_F64P, types.int64, _F64P, types.int64, _F64P, types.float64, types.float64,
                                  _F64P, types.int64)

_ADAPTERS: dict[int, tuple[Any, Any]] = {}


def is_compiled(step: Any) -> bool:
    """Whether ``step`` is a numba-compiled function (a dispatcher of ``numba.njit``)."""
    return isinstance(step, numba.core.registry.CPUDispatcher)


def step_address(step: Any) -> int:
    """The address of the C adapter of ``step`` (compiled on the first call per process)."""
    entry = _ADAPTERS.get(id(step))
    if entry is None or entry[0] is not step:
        carray = numba.carray

        def adapter(parameters, n_parameters, memory, n_memory, state, t, reference, signals, n_signals):
            return step(carray(parameters, n_parameters), carray(memory, n_memory), carray(state, 4), t, reference,
                        carray(signals, n_signals))

        entry = _ADAPTERS[id(step)] = (step, numba.cfunc(ADAPTER_SIGNATURE, nopython=True)(adapter))
    return int(entry[1].address)
