"""Calling a user force field from compiled code through its C address.

A user field ``fn(t, x, v, f)`` is compiled once as a numba ``cfunc`` with the C signature
``void(double t, double *x, double *v, double *f, int64 n, int64 d)`` (see
``sim.forces.ForceField``). The kernels receive only its address, an int64 (0: no field), so they
are compiled and cached once for every field, and calling them costs no more than without one.
"""

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

C_SIGNATURE = types.void(types.float64, types.CPointer(types.float64),
                         types.CPointer(types.float64), types.CPointer(types.float64),
                         types.int64, types.int64)


@intrinsic
def call_field(typingctx, addr, t, x, v, f):
    """Call the field at address ``addr`` on C-contiguous ``(n, d)`` arrays x, v, f."""
    sig = types.void(addr, t, x, v, f)

    def codegen(context, builder, signature, args):
        a, tt, xa, va, fa = args
        arrays = [context.make_array(ty)(context, builder, value=val)
                  for val, ty in zip((xa, va, fa), signature.args[2:], strict=True)]
        n, d = cgutils.unpack_tuple(builder, arrays[0].shape, 2)
        dbl = ir.DoubleType()
        i64 = ir.IntType(64)
        fnty = ir.FunctionType(ir.VoidType(), [dbl, dbl.as_pointer(), dbl.as_pointer(),
                                               dbl.as_pointer(), i64, i64])
        fptr = builder.inttoptr(a, fnty.as_pointer())
        builder.call(fptr, [tt, *(arr.data for arr in arrays), n, d])
        return context.get_dummy_value()

    return sig, codegen
