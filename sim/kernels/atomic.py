"""An atomic counter for kernels that several threads run at once (``sim.threads``).

``take(counter)`` adds 1 to ``counter[0]`` (an int64 array) and returns the value before, as
one atomic instruction: threads that call it concurrently each get a different number. The
batch kernel takes its chunks of copies this way, so the threads share them out inside the
compiled code, without the GIL.
"""

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


@intrinsic
def take(typingctx, counter):
    """``counter[0]``, incremented atomically (sequentially consistent)."""
    if not (isinstance(counter, types.Array) and counter.dtype == types.int64):
        return None
    sig = types.int64(counter)

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, value=args[0])
        zero = context.get_constant(types.intp, 0)
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [zero])
        one = context.get_constant(types.int64, 1)
        return builder.atomic_rmw("add", ptr, one, "seq_cst")

    return sig, codegen


__all__ = ["take"]
