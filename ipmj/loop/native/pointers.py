"""Raw memory access from compiled code: integer addresses become typed pointers.

The native control callback gets MuJoCo's ``mjData*`` and one context pointer; everything
else (MuJoCo's ``qpos``/``qvel``/``ctrl``, the run's records, the controller's parameters)
is reached through addresses stored in the context, turned into arrays with
``f64_ptr(address)`` and indexed like arrays (no bounds, no reference counts).
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

__all__ = ["f64_ptr", "i64_ptr", "i32_ptr", "void_to_i64_ptr", "address_of", "call_step"]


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


@intrinsic
def call_step(typingctx, address, parameters, n_parameters, memory, n_memory, state, t, reference, signals,
              n_signals):
    """Call the C function at ``address`` (a plug-in's adapter, ``ipmj.loop.native.steps``):
    ``double f(double *parameters, int64 n, double *memory, int64 n, double *state, double t,
    double reference, double *signals, int64 n)``, with ``parameters`` and ``memory`` past their
    first entry (the period and the tick's index, ``ipmj.loop.native.layout.TOP_PLUGIN``)."""
    f64p = types.CPointer(types.float64)
    sig = types.float64(types.int64, f64p, types.int64, f64p, types.int64, f64p, types.float64, types.float64,
                        f64p, types.int64)

    def codegen(context, builder, signature, args):
        fn_address, par, n_par, mem, n_mem, st, time, ref, sg, n_sig = args
        double, i64 = ir.DoubleType(), ir.IntType(64)
        dp = double.as_pointer()
        fnty = ir.FunctionType(double, [dp, i64, dp, i64, dp, double, double, dp, i64])
        fn = builder.inttoptr(fn_address, fnty.as_pointer())
        one = ir.Constant(i64, 1)
        return builder.call(fn, [builder.gep(par, [one]), n_par, builder.gep(mem, [one]), n_mem, st, time, ref, sg,
                                 n_sig])

    return sig, codegen
