"""Native calls from numba-compiled code: numpy's own ``log`` loop, and the monotonic clock.

numpy's ``log``, so that compiled entropies are bit-identical to
:func:`metanav.agents.criteria.entropy_bits`.

numpy computes ``np.log`` of float64 with SIMD code of its own (AVX-512 / SVML where the CPU has
it), which differs from the C library's ``log`` — the one numba calls — in the last bit for about
one value in a thousand. An entropy one bit off changes the MC's expert values, and a trace can
then diverge at a later draw. So the compiled engine calls numpy's strided float64 loop itself,
through numpy's (experimental, NEP 43) ``ufunc._get_strided_loop``: the same function on the
same machine, whatever the CPU.

That API is private to numpy, so pyproject bounds numpy to the range it is tested on (numba's own,
``<2.6``; the call info capsule is named for numpy 1.24, where it appeared), and
:func:`log_loop` says so in one line if a numpy outside it lacks the call
(``tests/sim/test_engine.py`` checks the loop's doubles against ``np.log``). There is no fallback
to the C library's ``log``: it would give other traces, silently.

:func:`log_loop` returns the loop's (function, context, auxdata) addresses as an int64 array, to
be handed to compiled code as data (not a global, so numba's cache stays valid across
processes); :func:`ufunc_log` calls it on a contiguous float64 array from compiled code.

:func:`monotonic_ns` reads ``clock_gettime(CLOCK_MONOTONIC)``, the clock of CPython's
``time.perf_counter_ns`` on Linux, so that a compiled run times each inference with the clock the
Python loop uses.
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic
from numpy.typing import NDArray

from metanav.sim.errors import SimError

__all__ = ["log_loop", "monotonic_ns", "ufunc_log"]

_CAPSULE = b"numpy_1.24_ufunc_call_info"
_KEEP: list[object] = []  # the capsule owns the loop's context: keep it alive


def log_loop() -> NDArray[np.int64]:
    """Addresses of numpy's float64 ``log`` strided loop: [function, context, auxdata]."""
    if _KEEP:
        return np.asarray(_KEEP[1], dtype=np.int64)
    try:
        _dtypes, capsule = np.log._resolve_dtypes_and_context((np.dtype("f8"), None))  # type: ignore[attr-defined]
        np.log._get_strided_loop(capsule)  # type: ignore[attr-defined]
    except (AttributeError, TypeError) as err:
        msg = (
            f"numpy {np.__version__} does not give its log loop to compiled code "
            f"(ufunc._get_strided_loop: {err}); the engine is tested on numpy 1.26 to 2.5"
        )
        raise SimError(msg) from err
    get = ctypes.pythonapi.PyCapsule_GetPointer
    get.restype = ctypes.c_void_p
    get.argtypes = [ctypes.py_object, ctypes.c_char_p]
    address = get(capsule, _CAPSULE)
    # struct ufunc_call_info { strided_loop; context; auxdata; ... } (numpy's ufunc_object.c)
    loop, context, auxdata = (ctypes.c_void_p * 3).from_address(address)
    if not loop:
        msg = f"numpy {np.__version__}'s log loop could not be obtained (np.log._get_strided_loop)"
        raise SimError(msg)
    addresses = np.array([loop, context or 0, auxdata or 0], dtype=np.int64)
    _KEEP[:] = [capsule, addresses]
    return addresses.copy()


def _ufunc_log(typingctx: Any, loop: Any, x: Any, out: Any) -> tuple[Any, Any]:
    """``out[:] = np.log(x)`` through numpy's loop (``loop`` from :func:`log_loop`)."""
    sig = types.int32(loop, x, out)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        i8p = ir.IntType(8).as_pointer()
        i64 = ir.IntType(64)
        lp = context.make_array(signature.args[0])(context, builder, args[0])
        xa = context.make_array(signature.args[1])(context, builder, args[1])
        oa = context.make_array(signature.args[2])(context, builder, args[2])
        fn_addr = builder.load(builder.gep(lp.data, [ir.Constant(i64, 0)]))
        ctx_addr = builder.load(builder.gep(lp.data, [ir.Constant(i64, 1)]))
        aux_addr = builder.load(builder.gep(lp.data, [ir.Constant(i64, 2)]))
        data = builder.alloca(i8p, size=ir.Constant(i64, 2))
        builder.store(builder.bitcast(xa.data, i8p), builder.gep(data, [ir.Constant(i64, 0)]))
        builder.store(builder.bitcast(oa.data, i8p), builder.gep(data, [ir.Constant(i64, 1)]))
        dims = builder.alloca(i64, size=ir.Constant(i64, 1))
        n = builder.extract_value(xa.shape, 0)
        builder.store(n, dims)
        strides = builder.alloca(i64, size=ir.Constant(i64, 2))
        builder.store(ir.Constant(i64, 8), builder.gep(strides, [ir.Constant(i64, 0)]))
        builder.store(ir.Constant(i64, 8), builder.gep(strides, [ir.Constant(i64, 1)]))
        fnty = ir.FunctionType(ir.IntType(32), [i8p, i8p.as_pointer(), i64.as_pointer(),
                                                 i64.as_pointer(), i8p])  # fmt: skip
        fn = builder.inttoptr(fn_addr, fnty.as_pointer())
        return builder.call(
            fn,
            [
                builder.inttoptr(ctx_addr, i8p),
                data,
                dims,
                strides,
                builder.inttoptr(aux_addr, i8p),
            ],
        )

    return sig, codegen


#: ``ufunc_log(loop, x, out)`` in compiled code (typed Any: numba's intrinsic hides the call).
ufunc_log: Any = intrinsic(_ufunc_log)


_CLOCK_MONOTONIC = 1  # Linux's clockid_t, time.perf_counter's clock


def _monotonic_ns(typingctx: Any) -> tuple[Any, Any]:
    sig = types.int64()

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        i64, i32 = ir.IntType(64), ir.IntType(32)
        timespec = ir.LiteralStructType([i64, i64])
        fnty = ir.FunctionType(i32, [i32, timespec.as_pointer()])
        insert: Any = cgutils.get_or_insert_function  # untyped
        fn = insert(builder.module, fnty, "clock_gettime")
        now = builder.alloca(timespec)
        builder.call(fn, [ir.Constant(i32, _CLOCK_MONOTONIC), now])
        seconds = builder.load(builder.gep(now, [ir.Constant(i32, 0), ir.Constant(i32, 0)]))
        nanos = builder.load(builder.gep(now, [ir.Constant(i32, 0), ir.Constant(i32, 1)]))
        return builder.add(builder.mul(seconds, ir.Constant(i64, 1_000_000_000)), nanos)

    return sig, codegen


#: ``monotonic_ns()`` in compiled code: ``time.perf_counter_ns()``'s reading (Linux).
monotonic_ns: Any = intrinsic(_monotonic_ns)
