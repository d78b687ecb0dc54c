"""Argument checks and small shared steps of the metrics (messages name what came)."""

from __future__ import annotations

from math import isfinite
from typing import Any

import numpy as np

__all__: list[str] = []  # package-private helpers


def _vector(name: str, x: Any, n: int | None = None) -> np.ndarray:
    """A finite 1-D float64 array, or a ValueError that says what came."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array, got shape {a.shape}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{name} must have the length of t ({n}), got {a.shape[0]}")
    if not np.all(np.isfinite(a)):
        bad = int(np.flatnonzero(~np.isfinite(a))[0])
        raise ValueError(f"{name} must be finite, got {a[bad]} at index {bad}")
    return a


def _time(t: Any, min_len: int = 2) -> np.ndarray:
    a = _vector("t", t)
    if a.shape[0] < min_len:
        raise ValueError(f"t must have at least {min_len} samples, got {a.shape[0]}")
    if np.any(np.diff(a) <= 0):
        i = int(np.flatnonzero(np.diff(a) <= 0)[0])
        raise ValueError(
            f"t must be strictly increasing, got t[{i}]={a[i]} >= t[{i + 1}]={a[i + 1]}"
        )
    return a


def _fraction(name: str, value: float) -> float:
    v = float(value)
    if not (0.0 < v <= 1.0):
        raise ValueError(f"{name} must be in (0, 1], got {value!r}")
    return v


def _check_min_band(value: float) -> None:
    if not (value >= 0 and isfinite(value)):
        raise ValueError(f"min_band_m must be a finite number >= 0 (m), got {value!r}")


def _hold(value: float) -> float:
    if not (0.0 <= value < 1.0):
        raise ValueError(f"min_hold_frac must be in [0, 1), got {value!r}")
    return float(value)


def _valve(t: np.ndarray, u: np.ndarray | None, u_max: float) -> tuple[float, float]:
    """RMS of ``u`` and the time spent at ``|u| >= u_max`` (NaN, NaN without u)."""
    if u is None:
        return float("nan"), float("nan")
    if not (u_max > 0 and isfinite(u_max)):
        raise ValueError(f"u_max must be a positive finite number, got {u_max!r}")
    # Sample-and-hold: sample k lasts dt[k]; the last sample lasts like the one before.
    dt = np.diff(t, append=2 * t[-1] - t[-2]) if t.size > 1 else np.ones(1)
    u_rms = float(np.sqrt(np.sum(u * u * dt) / np.sum(dt)))
    sat = np.abs(u) >= u_max * (1.0 - 1e-6)
    return u_rms, float(np.sum(dt[sat]))


def _trapz_abs(t: np.ndarray, e: np.ndarray) -> float:
    return float(np.trapezoid(np.abs(e), t)) if t.size > 1 else 0.0
