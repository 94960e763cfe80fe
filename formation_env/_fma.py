"""``fma(a, b, c) = a·b + c`` with one rounding, for compiled kernels.

Why explicit: numba's ``fastmath={"contract"}`` lets LLVM fuse any multiply and add into
an FMA, and where an expression offers two fusions (``a·b + c·d``) which one it picks
depends on the code around it: the same function then rounds differently when it is
compiled into the serial step and into the threaded one, and a robot's result depends on
the batch it runs in. An explicit FMA is fused the same way everywhere, and the code
says where the single rounding is.
"""

from __future__ import annotations

from typing import Any

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

__all__ = ["fma"]


@intrinsic
def fma(typingctx: Any, a: Any, b: Any, c: Any) -> Any:
    """``a·b + c`` rounded once (LLVM's ``llvm.fma.f64``); float64 arguments only."""
    if not all(isinstance(x, types.Float) for x in (a, b, c)):
        return None
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        values = [context.cast(builder, v, t, types.float64) for v, t in zip(args, signature.args)]
        double = ir.DoubleType()
        fnty = ir.FunctionType(double, [double, double, double])
        fn = builder.module.declare_intrinsic("llvm.fma", [double], fnty)
        return builder.call(fn, values)

    return sig, codegen
