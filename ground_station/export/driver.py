"""ctypes access to a compiled export (``toolchain.build_library``): whole arrays per call.

The library holds one controller instance (the driver's static ``ctl_fx_t``);
:meth:`CtlFx.reset` zeroes it. Signals come back in the engine's formats
(um Q32, V Q40) as int64 arrays.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

__all__ = ["CtlFx", "SIGNALS"]

#: columns of the per-tick signal array: the engine's r_f e_r e_syn e_c u, and saturated
SIGNALS = ("r_f", "e_r", "e_syn", "e_c", "u", "saturated")

_I64P = ctypes.POINTER(ctypes.c_int64)
_I32P = ctypes.POINTER(ctypes.c_int32)


def _ptr(a: np.ndarray, kind):
    return a.ctypes.data_as(kind)


class CtlFx:
    """One compiled export, loaded.

    Parameters
    ----------
    library : path
        The shared library from :func:`ground_station.export.toolchain.build_library`.
    """

    def __init__(self, library: str | Path) -> None:
        lib = ctypes.CDLL(str(library))
        lib.drv_reset.restype = None
        lib.drv_step_q.restype = ctypes.c_int64
        lib.drv_step_q.argtypes = [ctypes.c_int64, ctypes.c_int64, _I64P]
        lib.drv_run_q.restype = None
        lib.drv_run_q.argtypes = [_I64P, _I64P, ctypes.c_long, _I64P, _I64P]
        lib.drv_run_um.restype = None
        lib.drv_run_um.argtypes = [_I32P, _I32P, ctypes.c_long, _I32P]
        lib.drv_bench_ns.restype = ctypes.c_double
        lib.drv_bench_ns.argtypes = [_I64P, _I64P, ctypes.c_long, ctypes.c_int]
        self._lib = lib
        self._sig = np.zeros(6, dtype=np.int64)

    def reset(self) -> None:
        """``ctl_fx_init``: zero the state."""
        self._lib.drv_reset()

    def step_q(self, ref_q32: int, pos_q32: int) -> tuple[int, np.ndarray]:
        """One tick (``ctl_fx_step_q``): ``(u V Q40, signals)`` (:data:`SIGNALS`)."""
        u = self._lib.drv_step_q(int(ref_q32), int(pos_q32), _ptr(self._sig, _I64P))
        return int(u), self._sig.copy()

    def run_q(self, ref_q32, pos_q32) -> tuple[np.ndarray, np.ndarray]:
        """Ticks over arrays (um Q32) from the current state: ``u`` (V Q40), signals ``(n, 6)``."""
        r = np.ascontiguousarray(ref_q32, dtype=np.int64)
        y = np.ascontiguousarray(pos_q32, dtype=np.int64)
        if r.shape != y.shape or r.ndim != 1:
            raise ValueError(f"run_q: expected two 1-D arrays of one length, got {r.shape}, "
                             f"{y.shape}")
        u = np.zeros(r.size, dtype=np.int64)
        sig = np.zeros((r.size, 6), dtype=np.int64)
        self._lib.drv_run_q(_ptr(r, _I64P), _ptr(y, _I64P), r.size, _ptr(u, _I64P),
                            _ptr(sig, _I64P))
        return u, sig

    def run_um(self, ref_um, pos_um) -> np.ndarray:
        """Ticks through ``ctl_fx_step`` (int32 um in, uV out), from the current state."""
        r = np.ascontiguousarray(ref_um, dtype=np.int32)
        y = np.ascontiguousarray(pos_um, dtype=np.int32)
        if r.shape != y.shape or r.ndim != 1:
            raise ValueError(f"run_um: expected two 1-D arrays of one length, got {r.shape}, "
                             f"{y.shape}")
        u = np.zeros(r.size, dtype=np.int32)
        self._lib.drv_run_um(_ptr(r, _I32P), _ptr(y, _I32P), r.size, _ptr(u, _I32P))
        return u

    def bench_ns(self, ref_q32, pos_q32, repeats: int = 5) -> float:
        """Best of ``repeats`` C-timed loops over the arrays: ns per tick."""
        r = np.ascontiguousarray(ref_q32, dtype=np.int64)
        y = np.ascontiguousarray(pos_q32, dtype=np.int64)
        return float(self._lib.drv_bench_ns(_ptr(r, _I64P), _ptr(y, _I64P), r.size,
                                            int(repeats)))
