"""The monotonic clock, deadline sleeps and memory ordering, callable from compiled code.

The realtime loop (:mod:`firmware_sim.rt.kernel`) runs without the GIL and must
sleep until each tick's deadline and publish what it wrote to the Python side.
These numba intrinsics give it, with no Python object and no allocation:

``now_ns()``
    ``clock_gettime(CLOCK_MONOTONIC)`` in nanoseconds. ``time.monotonic()`` reads
    the same clock on Linux, so the two sides agree on deadlines.
``sleep_until_ns(t)``
    ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, t)``, repeated after a
    signal (EINTR); an absolute deadline does not drift however late a wake-up was.
``load_acquire(a, i)`` / ``store_release(a, i, v)``
    An int64 array element read with acquire / written with release ordering (LLVM
    atomics). A ring's producer writes its rows, then stores the new head with
    release; the consumer loads the head with acquire, then reads the rows: it never
    sees a head ahead of the rows it covers, on any CPU, and the compiler can neither
    keep the head in a register nor move the row writes past it.

The timespecs live on the stack of the compiled function (``alloca``). Linux x86-64 /
aarch64 only: ``timespec`` is two 64-bit words and ``CLOCK_MONOTONIC``,
``TIMER_ABSTIME`` are 1 there.

:func:`setup_thread` prepares the calling OS thread before it enters the loop:
a 1 ns timer slack (the default 50 us would add up to 50 us to every wake-up) and,
when asked, the ``SCHED_FIFO`` policy (what a firmware's control task gets on a
Linux board, e.g. ArduPilot's and PX4's main loops), so that the other programs on
a shared machine cannot hold the core when a tick is due.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["load_acquire", "now_ns", "setup_thread", "sleep_until_ns", "store_release"]

_CLOCK_MONOTONIC = 1
_TIMER_ABSTIME = 1
_EINTR = 4
_PR_SET_TIMERSLACK = 29
_I32 = ir.IntType(32)
_I64 = ir.IntType(64)
_TIMESPEC = ir.LiteralStructType([_I64, _I64])


def _libc_function(builder, name: str, args: list) -> ir.Function:
    fnty = ir.FunctionType(_I32, args)
    return cgutils.get_or_insert_function(builder.module, fnty, name)


@intrinsic
def _clock_gettime_ns(typingctx):
    def codegen(context, builder, signature, args):
        ts = cgutils.alloca_once(builder, _TIMESPEC)
        fn = _libc_function(builder, "clock_gettime", [_I32, _TIMESPEC.as_pointer()])
        builder.call(fn, [ir.Constant(_I32, _CLOCK_MONOTONIC), ts])
        sec = builder.load(builder.gep(ts, [ir.Constant(_I32, 0), ir.Constant(_I32, 0)]))
        nsec = builder.load(builder.gep(ts, [ir.Constant(_I32, 0), ir.Constant(_I32, 1)]))
        return builder.add(builder.mul(sec, ir.Constant(_I64, 1_000_000_000)), nsec)

    return types.int64(), codegen


@intrinsic
def _clock_nanosleep_abs(typingctx, t_ns):
    def codegen(context, builder, signature, args):
        ts = cgutils.alloca_once(builder, _TIMESPEC)
        billion = ir.Constant(_I64, 1_000_000_000)
        builder.store(builder.sdiv(args[0], billion),
                      builder.gep(ts, [ir.Constant(_I32, 0), ir.Constant(_I32, 0)]))
        builder.store(builder.srem(args[0], billion),
                      builder.gep(ts, [ir.Constant(_I32, 0), ir.Constant(_I32, 1)]))
        fn = _libc_function(builder, "clock_nanosleep",
                            [_I32, _I32, _TIMESPEC.as_pointer(), _TIMESPEC.as_pointer()])
        null = ir.Constant(_TIMESPEC.as_pointer(), None)
        return builder.call(fn, [ir.Constant(_I32, _CLOCK_MONOTONIC),
                                 ir.Constant(_I32, _TIMER_ABSTIME), ts, null])

    return types.int32(types.int64), codegen


def _element_pointer(context, builder, arrty, arr, idx):
    ary = context.make_array(arrty)(context, builder, arr)
    return builder.gep(ary.data, [idx])


@intrinsic
def load_acquire(typingctx, arr, idx):
    """``arr[idx]`` of a 1-D C-contiguous int64 array, loaded with acquire ordering."""
    if not (isinstance(arr, types.Array) and arr.dtype == types.int64 and arr.ndim == 1
            and arr.layout == "C" and isinstance(idx, types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        ptr = _element_pointer(context, builder, arr, args[0],
                               context.cast(builder, args[1], idx, types.intp))
        return builder.load_atomic(ptr, "acquire", 8)

    return types.int64(arr, idx), codegen


@intrinsic
def store_release(typingctx, arr, idx, value):
    """``arr[idx] = value`` of a 1-D C-contiguous int64 array, with release ordering."""
    if not (isinstance(arr, types.Array) and arr.dtype == types.int64 and arr.ndim == 1
            and arr.layout == "C" and isinstance(idx, types.Integer)
            and isinstance(value, types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        ptr = _element_pointer(context, builder, arr, args[0],
                               context.cast(builder, args[1], idx, types.intp))
        val = context.cast(builder, args[2], value, types.int64)
        builder.store_atomic(val, ptr, "release", 8)
        return context.get_dummy_value()

    return types.void(arr, idx, value), codegen


@njit(cache=True, nogil=True)
def now_ns() -> int:
    """``CLOCK_MONOTONIC`` in nanoseconds (``time.monotonic_ns()`` on Linux)."""
    return _clock_gettime_ns()


@njit(cache=True, nogil=True)
def sleep_until_ns(deadline_ns: int, spin_ns: int) -> int:
    """Sleep until ``deadline_ns`` (monotonic); return how late the wake-up was, ns (>= 0).

    With ``spin_ns > 0`` the thread sleeps until ``deadline_ns - spin_ns`` and then
    reads the clock in a loop until the deadline: a wake-up on a busy machine can be
    tens of microseconds late, the spin absorbs that at the cost of the CPU it burns.
    A deadline already past returns at once (the loop then catches up).
    """
    wake = deadline_ns - spin_ns if spin_ns > 0 else deadline_ns
    while _clock_nanosleep_abs(wake) == _EINTR:
        pass
    t = _clock_gettime_ns()
    while t < deadline_ns:
        t = _clock_gettime_ns()
    return t - deadline_ns


def setup_thread(priority: int = 0) -> str:
    """Prepare the calling OS thread for the realtime loop; returns what it got.

    Parameters
    ----------
    priority : int
        ``SCHED_FIFO`` priority 1..99 to ask for; 0 keeps the normal policy.

    Returns
    -------
    str
        ``"SCHED_FIFO 50"`` or ``"SCHED_OTHER"``, with the reason when the
        real-time policy was asked for and refused (no privilege, no RT budget).
    """
    if not 0 <= int(priority) <= 99:
        raise ValueError(f"priority: expected 0 (normal) or a SCHED_FIFO priority 1..99, "
                         f"got {priority!r}")
    libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
    libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(1), 0, 0, 0)
    if priority == 0:
        return "SCHED_OTHER"
    try:
        # pid 0 is the calling thread on Linux (threads are tasks), not the process
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (OSError, AttributeError) as exc:
        return f"SCHED_OTHER (SCHED_FIFO {priority} refused: {exc})"
    return f"SCHED_FIFO {priority}"
