"""Shared pieces of the multiscale analysis: input checks, the error type and log-log fits.

Every measure of thesis chapter 4 ends in a straight-line fit over a *scaling
region* of some log-log (or semi-log) curve. :class:`LogLogFit` keeps the whole
curve and the index range that was fitted, so a plot can show both; the
selectors here choose that range the same way for every measure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ground_station.errors import GcsError

__all__ = [
    "AnalysisError",
    "LogLogFit",
    "as_series",
    "best_linear_window",
    "check_positive_int",
    "check_rate",
    "fit_line",
]


class AnalysisError(GcsError, ValueError):
    """Bad input to an analysis routine (wrong shape, NaN, too short, bad option)."""


def as_series(x: object, name: str = "x", min_length: int = 2) -> np.ndarray:
    """Return ``x`` as a finite one-dimensional float64 array or raise :class:`AnalysisError`.

    Parameters
    ----------
    x : array_like
        The time series.
    name : str
        Name used in error messages.
    min_length : int
        Fewest samples the caller can work with.
    """
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise AnalysisError(f"{name} must be an array of numbers: {exc}") from None
    if arr.ndim != 1:
        raise AnalysisError(f"{name} must be one-dimensional, got shape {arr.shape}")
    if arr.size < min_length:
        raise AnalysisError(f"{name} needs at least {min_length} samples, got {arr.size}")
    bad = ~np.isfinite(arr)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise AnalysisError(
            f"{name} must be finite, got {int(bad.sum())} NaN/Inf values (first at index {first})"
        )
    return arr


def check_positive_int(value: object, name: str, minimum: int = 1) -> int:
    """Return ``value`` as an int >= ``minimum`` or raise :class:`AnalysisError`."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise AnalysisError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise AnalysisError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def check_rate(fs: object, name: str = "fs") -> object:
    """Return ``fs`` unchanged if it is a finite positive sampling rate, else raise.

    Raises
    ------
    AnalysisError
        If ``fs`` is not finite or not > 0.
    """
    if not np.isfinite(fs) or fs <= 0:
        raise AnalysisError(f"{name} must be a positive sampling rate in Hz, got {fs}")
    return fs


@dataclass(frozen=True)
class LogLogFit:
    """A straight line fitted to part of a curve.

    Attributes
    ----------
    x, y : ndarray
        The whole curve (already in log or semi-log coordinates).
    lo, hi : int
        The fit used points ``x[lo:hi]``.
    slope, intercept : float
        ``y ~ slope * x + intercept`` on that range.
    r2 : float
        Coefficient of determination of the fit on that range.
    xlabel, ylabel : str
        Axis names for plots.
    """

    x: np.ndarray
    y: np.ndarray
    lo: int
    hi: int
    slope: float
    intercept: float
    r2: float
    xlabel: str = "x"
    ylabel: str = "y"


def _line(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares line through (x, y): slope, intercept, R^2."""
    slope, intercept = np.polyfit(x, y, 1)
    resid = y - (slope * x + intercept)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0 else 1.0
    return float(slope), float(intercept), r2


def fit_line(
    x: np.ndarray, y: np.ndarray, lo: int, hi: int, xlabel: str = "x", ylabel: str = "y"
) -> LogLogFit:
    """Fit ``y[lo:hi]`` against ``x[lo:hi]`` (at least two points)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if not 0 <= lo < hi <= x.size or hi - lo < 2:
        raise AnalysisError(f"fit range [{lo}, {hi}) must hold at least 2 of {x.size} points")
    slope, intercept, r2 = _line(x[lo:hi], y[lo:hi])
    return LogLogFit(x, y, lo, hi, slope, intercept, r2, xlabel, ylabel)


def best_linear_window(
    x: np.ndarray,
    y: np.ndarray,
    valid: np.ndarray | None = None,
    width: int | None = None,
    xlabel: str = "x",
    ylabel: str = "y",
) -> LogLogFit:
    """Fit the most nearly straight run of ``width`` consecutive valid points.

    The scaling region of a correlation sum or a variance plot is where the
    curve is straight; among all runs of ``width`` consecutive points that are
    all ``valid`` the one with the smallest mean squared residual is fitted.

    Parameters
    ----------
    x, y : ndarray, shape (n,)
        The curve; non-finite ``y`` points are never valid.
    valid : ndarray of bool, optional
        Points allowed in the fit (e.g. enough pairs counted, not saturated).
    width : int, optional
        Points per run; default half of the valid points, at least 4.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(y) & np.isfinite(x)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool)
    n_ok = int(ok.sum())
    if width is None:
        width = max(4, n_ok // 2)
    width = max(2, int(width))
    best: tuple[float, int] | None = None
    for lo in range(0, x.size - width + 1):
        hi = lo + width
        if not ok[lo:hi].all():
            continue
        xs, ys = x[lo:hi], y[lo:hi]
        slope, intercept = np.polyfit(xs, ys, 1)
        mse = float(np.mean((ys - slope * xs - intercept) ** 2))
        if best is None or mse < best[0]:
            best = (mse, lo)
    if best is None:
        raise AnalysisError(
            f"no run of {width} consecutive usable points to fit (only {n_ok} of {x.size} "
            "usable): the series is too short or too coarse for this measure"
        )
    lo = best[1]
    return fit_line(x, y, lo, lo + width, xlabel, ylabel)
