"""Raw memory access from compiled code: integer addresses become typed pointers.

The native control callback gets MuJoCo's ``mjData*`` and one context pointer; everything
else (MuJoCo's ``qpos``/``qvel``/``ctrl``, the run's records, the controller's parameters)
is reached through addresses stored in the context, turned into arrays with
``f64_ptr(address)`` and indexed like arrays (no bounds, no reference counts).
"""

from __future__ import annotations

from numba import types
from numba.extending import intrinsic

__all__ = ["f64_ptr", "i64_ptr", "i32_ptr", "void_to_i64_ptr", "address_of"]


def _int_to_pointer(address, target):
    if not isinstance(address, types.Integer):
        return None
    sig = types.CPointer(target)(address)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(types.CPointer(target)))

    return sig, codegen


@intrinsic
def f64_ptr(typingctx, address):
    """``double*`` at the integer ``address``."""
    return _int_to_pointer(address, types.float64)


@intrinsic
def i64_ptr(typingctx, address):
    """``int64_t*`` at the integer ``address``."""
    return _int_to_pointer(address, types.int64)


@intrinsic
def i32_ptr(typingctx, address):
    """``int32_t*`` at the integer ``address``."""
    return _int_to_pointer(address, types.int32)


@intrinsic
def void_to_i64_ptr(typingctx, pointer):
    """A ``void*`` argument seen as ``int64_t*``."""
    sig = types.CPointer(types.int64)(types.voidptr)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.CPointer(types.int64)))

    return sig, codegen


@intrinsic
def address_of(typingctx, pointer):
    """The integer address of a ``void*``."""
    sig = types.int64(types.voidptr)

    def codegen(context, builder, signature, args):
        return builder.ptrtoint(args[0], context.get_value_type(types.int64))

    return sig, codegen
