"""Helpers of the C-export tests: the compiler or a clear skip, and an export loaded via ctypes.

The engine's integer formats are recovered from record columns exactly: ``u`` is
``u_q40 / 2^40`` (a power of two), the reference the engine quantised is
``round(r POS_SCALE)`` (as its ``_to_fx``), the position ``count * res_fx``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from firmware_sim.control.fixedpoint import POS_SCALE, SAT
from ground_station.export.driver import CtlFx
from ground_station.export.toolchain import build_library, find_cc

__all__ = ["need_cc", "load_export", "ref_q32", "pos_q32", "whole_um"]


def need_cc() -> str:
    """The system C compiler, or skip the test saying why."""
    cc = find_cc()
    if cc is None:
        pytest.skip("no C compiler (cc, gcc, clang or $CC) on this machine: the C export "
                    "cannot be compiled here")
    return cc


def load_export(folder: str | Path) -> CtlFx:
    """Compile the export in ``folder`` (the promised flags) and load it, reset."""
    need_cc()
    ctl = CtlFx(build_library(folder))
    ctl.reset()
    return ctl


def ref_q32(r_m) -> np.ndarray:
    """The engine's ``_to_fx(r, POS_SCALE)`` over an array (round half even, clamp)."""
    q = np.asarray(r_m, dtype=np.float64) * POS_SCALE
    return np.clip(np.round(q), -SAT, SAT).astype(np.int64)


def pos_q32(y_m, res_um: int = 32) -> np.ndarray:
    """An encoder column (m) as the engine's ``count * res_fx`` (um Q32)."""
    count = np.round(np.asarray(y_m) / (res_um * 1e-6)).astype(np.int64)
    return count * (res_um << 32)


def whole_um(r_m) -> np.ndarray | None:
    """``r`` as int32 um when the engine's Q32 value is exactly ``um 2^32``, else None."""
    um = np.round(np.asarray(r_m) * 1e6).astype(np.int64)
    return um.astype(np.int32) if np.array_equal(ref_q32(r_m), um << 32) else None
