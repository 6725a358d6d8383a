"""Flags that compiled kernels on two threads share: atomic loads, stores and compare-and-swap.

Two kernels that run at once without the GIL (sdhs.loops.ideal's stepping and its row pump)
hand work to each other through a small int64 array. Plain array accesses are not enough for
that: the compiler may keep a value it has loaded in a register (a wait loop would then never
see the other thread's store) and may move stores across each other. These intrinsics emit
LLVM's atomic operations on one int64 element:

* :func:`load_acquire` ``(a, i)``: a[i]; no later load or store moves before it;
* :func:`store_release` ``(a, i, v)``: a[i] = v; no earlier load or store moves after it;
* :func:`compare_swap` ``(a, i, expected, new)``: a[i] = new if a[i] == expected, in one
  indivisible step; returns the value a[i] had (== expected: the swap took place);
* :func:`spin_pause` ``()``: the CPU's hint for a wait loop (x86 ``pause``; nothing elsewhere).

A thread that fills an array and then stores a flag with store_release, and a thread that sees
that flag with load_acquire, sees the array filled (the C++ memory model's release/acquire
pair, which LLVM implements). The index is not checked: the caller passes one inside a.
"""

from __future__ import annotations

import platform

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

_X86 = platform.machine().lower() in ("x86_64", "amd64", "i686", "i386")


def _element_pointer(context, builder, aryty, ary, idx):
    a = context.make_array(aryty)(context, builder, ary)
    return cgutils.get_item_pointer(context, builder, aryty, a, [idx], wraparound=False)


def _check(arr):
    if not (isinstance(arr, types.Array) and arr.dtype == types.int64 and arr.ndim == 1):
        raise TypeError("sdhs.loops.sync: the flags are a 1-D int64 array")


@intrinsic
def load_acquire(typingctx, arr, idx):
    _check(arr)

    def codegen(context, builder, sig, args):
        ptr = _element_pointer(context, builder, sig.args[0], args[0], args[1])
        return builder.load_atomic(ptr, ordering="acquire", align=8)

    return types.int64(arr, idx), codegen


@intrinsic
def store_release(typingctx, arr, idx, val):
    _check(arr)

    def codegen(context, builder, sig, args):
        ptr = _element_pointer(context, builder, sig.args[0], args[0], args[1])
        v = context.cast(builder, args[2], sig.args[2], types.int64)
        builder.store_atomic(v, ptr, ordering="release", align=8)
        return context.get_dummy_value()

    return types.void(arr, idx, val), codegen


@intrinsic
def compare_swap(typingctx, arr, idx, expected, new):
    _check(arr)

    def codegen(context, builder, sig, args):
        ptr = _element_pointer(context, builder, sig.args[0], args[0], args[1])
        e = context.cast(builder, args[2], sig.args[2], types.int64)
        n = context.cast(builder, args[3], sig.args[3], types.int64)
        pair = builder.cmpxchg(ptr, e, n, ordering="acq_rel", failordering="acquire")
        return builder.extract_value(pair, 0)

    return types.int64(arr, idx, expected, new), codegen


@intrinsic
def spin_pause(typingctx):
    def codegen(context, builder, sig, args):
        if _X86:  # elsewhere nothing: the wait loop's atomic load alone keeps it correct
            fnty = ir.FunctionType(ir.VoidType(), [])
            fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.x86.sse2.pause")
            builder.call(fn, [])
        return context.get_dummy_value()

    return types.void(), codegen


