"""Borrowed views for compiled stages: an array view that counts no references.

numba counts a reference to an array's memory each time compiled code reads an array field of
a bundle (a named tuple) or makes a view of a counted array, and releases it after: each an
atomic add in a function LLVM may not inline. Its pass that removes matched pairs does not see
through branches, so a loop that reads a bundle's arrays inside an ``if`` pays a few of them
per iteration. A law's loop over its inbox (``inbox[0].used[d]``, ``inbox[0].payload[d, f]``) is
such a loop. The law's own code is the user's, so the stage hands it borrowed views instead:
their meminfo is NULL, and numba's count of a NULL meminfo is a test and a return.

A borrowed view must not outlive the array it views. That holds for a stage's views of its
part: compiled code keeps no array past the call that made it, and the part lives for the
whole run. It does not hold for an array a function allocates and returns, which must stay
counted (never borrow what ``np.empty`` made).
"""
from __future__ import annotations

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


def _borrow(context, builder, ty, value):
    """``value`` of numba type ``ty`` with the meminfo and parent of every array in it NULL
    (arrays, and tuples and named tuples of them, nested; anything else as it is)."""
    if isinstance(ty, types.Array):
        view = context.make_array(ty)(context, builder, value=value)
        view.meminfo = cgutils.get_null_value(view.meminfo.type)
        view.parent = cgutils.get_null_value(view.parent.type)
        return view._getvalue()
    if isinstance(ty, types.BaseTuple) and any(_holds_array(t) for t in ty.types):
        items = [_borrow(context, builder, t, builder.extract_value(value, i)) for i, t in enumerate(ty.types)]
        return context.make_tuple(builder, ty, items)
    return value


def _holds_array(ty) -> bool:
    if isinstance(ty, types.Array):
        return True
    return isinstance(ty, types.BaseTuple) and any(_holds_array(t) for t in ty.types)


@intrinsic
def borrowed(typingctx, value):
    """``value`` (an array, or a tuple or named tuple holding arrays, nested) with every array
    a view of the same memory, shape and strides that holds no reference: its meminfo and parent
    NULL (see the module's text for when that is safe). Compiled code only; the type is
    ``value``'s own."""
    if not _holds_array(value):
        return None

    def codegen(context, builder, signature, args):
        return _borrow(context, builder, value, args[0])

    return value(value), codegen
