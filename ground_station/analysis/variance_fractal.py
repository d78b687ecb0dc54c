"""Variance fractal dimension (Kinsner; thesis 4.3.2, eqs. 4.20-4.22).

For increments over a time step ``k`` (samples)

    (Delta x)_k = x_{i+k} - x_i,   Var[(Delta x)_k] ~ k^(2H)            (4.20)
    H = (1/2) d log Var[(Delta x)_k] / d log k                          (4.21)
    D_sigma = E + 1 - H   (E = 1 for a time series)                    (4.22)

so Brownian motion (H = 1/2) has ``D_sigma = 1.5``, white noise (H = 0) 2 and
a smooth curve (H = 1) 1. Steps are dyadic, ``k = 1, 2, 4, ...``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ground_station.analysis._common import (
    AnalysisError,
    LogLogFit,
    as_series,
    best_linear_window,
    check_positive_int,
    fit_line,
)

__all__ = [
    "VarianceFractalResult",
    "dyadic_steps",
    "growth_end",
    "increment_variance",
    "variance_fractal_dimension",
]


def dyadic_steps(n: int, min_increments: int = 32) -> np.ndarray:
    """Steps ``1, 2, 4, ...`` that leave at least ``min_increments`` increments of ``n`` samples."""
    steps = []
    k = 1
    while n - k >= min_increments:
        steps.append(k)
        k *= 2
    if len(steps) < 3:
        raise AnalysisError(
            f"a series of {n} samples gives only {len(steps)} dyadic steps with "
            f"{min_increments} increments each; at least 3 are needed"
        )
    return np.array(steps)


def increment_variance(x: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """``Var[x_{i+k} - x_i]`` over all ``i``, for each step ``k`` (eq. 4.20)."""
    x = as_series(x)
    steps = np.asarray(steps, dtype=np.int64)
    if steps.size == 0 or steps.min() < 1 or steps.max() >= x.size:
        raise AnalysisError(f"steps must lie in 1..{x.size - 1}, got {steps}")
    return np.array([np.var(x[k:] - x[:-k]) for k in steps])


@dataclass(frozen=True)
class VarianceFractalResult:
    """Variance fractal dimension and its log-log fit.

    Attributes
    ----------
    steps : ndarray of int
    variance : ndarray
        ``Var[(Delta x)_k]``.
    fit : LogLogFit
        ``log2 Var`` against ``log2 k``; slope ``2H``.
    hurst : float
    dimension : float
        ``D_sigma = 2 - H``.
    """

    steps: np.ndarray
    variance: np.ndarray
    fit: LogLogFit
    hurst: float
    dimension: float


def growth_end(var: np.ndarray, ceiling: float, frac: float = 0.25, min_points: int = 3) -> int:
    """Points ``[0, end)`` over which the increment variance is still growing.

    The variance of increments of a stationary series levels off at twice its
    variance (``2 sigma^2 (1 - rho(k))`` with ``rho -> 0``; it overshoots at the
    half period of an oscillation). The fit stops before the first step whose
    variance has reached ``frac`` of that ceiling, or that is no larger than the
    step before; at least ``min_points`` are kept (a series whose variance never
    grows, white noise, is fitted over its first steps and has ``H ~ 0``).
    """
    grown = np.flatnonzero(var >= frac * ceiling)
    end = int(grown[0]) if grown.size else var.size
    flat = np.flatnonzero(np.diff(var) <= 0) + 1
    if flat.size:
        end = min(end, int(flat[0]))
    return int(min(var.size, max(end, min_points)))


def variance_fractal_dimension(
    x: np.ndarray,
    steps: np.ndarray | None = None,
    width: int | None = None,
    fit_all: bool = False,
) -> VarianceFractalResult:
    """Variance fractal dimension ``D_sigma`` (thesis eqs. 4.20-4.22).

    The slope ``2H`` is fitted from ``k = 1`` up to where the increment variance
    stops growing (:func:`growth_end`): beyond it the curve is the saturated
    plateau of a smooth or oscillating signal, whose slope 0 would read as
    ``D_sigma = 2``.

    Parameters
    ----------
    x : array_like, shape (n,)
    steps : ndarray of int, optional
        Time steps in samples; default :func:`dyadic_steps`.
    width : int, optional
        Fit the straightest run of this many steps instead (the former rule).
    fit_all : bool
        Fit every step instead.
    """
    x = as_series(x, min_length=40)
    steps = dyadic_steps(x.size) if steps is None else np.asarray(steps, dtype=np.int64)
    var = increment_variance(x, steps)
    if np.any(var <= 0):
        raise AnalysisError("the series has zero increment variance at some step (constant?)")
    lx, ly = np.log2(steps.astype(float)), np.log2(var)
    if fit_all:
        fit = fit_line(lx, ly, 0, lx.size, "log2 k", "log2 Var")
    elif width is not None:
        fit = best_linear_window(
            lx, ly, None, check_positive_int(width, "width", 2), "log2 k", "log2 Var"
        )
    else:
        fit = fit_line(lx, ly, 0, growth_end(var, 2.0 * float(np.var(x))), "log2 k", "log2 Var")
    hurst = fit.slope / 2.0
    return VarianceFractalResult(steps, var, fit, hurst, 2.0 - hurst)
