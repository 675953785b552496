"""Floating-point building blocks shared by the compiled kernels (numba).

NumPy's ``dot`` (OpenBLAS on x86-64 with FMA) forms each entry of a small matrix product as a chain
of fused multiply-adds in index order, c_ij = fma(a_i2, b_2j, fma(a_i1, b_1j, a_i0 b_0j)). Kernels
that replace such products use :func:`fma` in the same order, so a trial gives the same numbers to
the last bit as the NumPy code it replaced.
"""

from __future__ import annotations

from numba import types
from numba.extending import intrinsic


@intrinsic
def fma(typingctx, a, b, c):  # type: ignore[no-untyped-def]
    """a * b + c with one rounding (LLVM's fma: the CPU's instruction, or libm's exact fma without one)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.fma(*args)

    return sig, codegen
