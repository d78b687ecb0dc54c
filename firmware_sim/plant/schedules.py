"""Schedules of the load actuator and the leakage: per tick, and one tick at a time.

The lockstep engine evaluates :func:`load_schedule` / :func:`leak_schedule` once per
experiment on its tick-time array and feeds one value per tick to
:func:`~firmware_sim.plant.integrator.plant_tick`. The realtime loop, which runs
without end, evaluates the same compiled scalar formulas :func:`load_at` /
:func:`leak_at` tick by tick (the array functions are loops over them, so the two
never differ).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .config import PlantConfig

__all__ = ["leak_at", "leak_schedule", "load_at", "load_schedule"]


@njit(cache=True, nogil=True)
def load_at(t, mode, amp, freq, t0):
    """Load-actuator force at time ``t`` (s), N: see :func:`load_schedule`."""
    if mode == 0 or t < t0:
        return 0.0
    if mode == 1:
        return amp
    return amp * math.sin(2.0 * math.pi * freq * (t - t0))


@njit(cache=True, nogil=True)
def leak_at(t, k_from, k_to, t0, ramp):
    """Leakage coefficient at time ``t`` (s): ``k_from`` before ``t0``, then a step
    (``ramp`` 0) or a linear ramp over ``ramp`` s to ``k_to``; m^3/(s sqrt(Pa))."""
    if ramp == 0.0:
        return k_to if t >= t0 else k_from
    f = min(max((t - t0) / ramp, 0.0), 1.0)  # a ramp of a few ulp: inf, clipped to 1
    if k_from == 0.0:
        return k_to * f
    return k_from + (k_to - k_from) * f


@njit(cache=True)
def _load_array(t, mode, amp, freq, t0):
    out = np.empty(t.size)
    for i in range(t.size):
        out[i] = load_at(t[i], mode, amp, freq, t0)
    return out


@njit(cache=True)
def _leak_array(t, k_to, t0, ramp):
    out = np.empty(t.size)
    for i in range(t.size):
        out[i] = leak_at(t[i], 0.0, k_to, t0, ramp)
    return out


def _times(t: np.ndarray) -> np.ndarray:
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"schedule: expected a 1-D time array, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("schedule: expected finite times, got NaN or inf")
    return t


def load_schedule(cfg: PlantConfig, t: np.ndarray) -> np.ndarray:
    """Load-actuator force per tick, N (positive opposes positive motion).

    ``load_mode`` 0: none; 1: a step of ``load_amp`` at ``load_t0``; 2: a sine
    ``load_amp sin(2 pi load_freq (t - load_t0))`` starting at ``load_t0``.

    Parameters
    ----------
    cfg
        Plant configuration.
    t
        Tick times, s (1-D).

    Returns
    -------
    numpy.ndarray
        float64 forces, same shape as ``t``.
    """
    return _load_array(_times(t), int(cfg.load_mode), float(cfg.load_amp),
                       float(cfg.load_freq), float(cfg.load_t0))


def leak_schedule(cfg: PlantConfig, t: np.ndarray, leak_ki: float | None = None) -> np.ndarray:
    """Leakage coefficient K_i per tick, m^3/(s sqrt(Pa)).

    ``leak_ramp`` 0: zero before ``leak_t0``, ``leak_ki`` from then on (with the
    default ``leak_t0 = 0`` a constant fault); ``leak_ramp > 0``: a linear ramp
    from 0 at ``leak_t0`` to ``leak_ki`` at ``leak_t0 + leak_ramp`` (thesis Fig. 6.10).

    Parameters
    ----------
    cfg
        Plant configuration.
    t
        Tick times, s (1-D).
    leak_ki
        Final level overriding ``cfg.leak_ki`` (RUN_EXPERIMENT p7); None keeps it.

    Returns
    -------
    numpy.ndarray
        float64 coefficients, same shape as ``t``.
    """
    t = _times(t)
    ki = cfg.leak_ki if leak_ki is None else float(leak_ki)
    if not np.isfinite(ki) or ki < 0.0:
        raise ValueError(f"leak_schedule: expected a finite K_i >= 0, got {ki}")
    return _leak_array(t, float(ki), float(cfg.leak_t0), float(cfg.leak_ramp))
