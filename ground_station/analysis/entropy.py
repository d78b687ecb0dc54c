"""Correlation entropy K2 over increasing embedding dimension (thesis 4.3.4, eqs. 4.24, 4.25).

From the correlation sums of dimensions ``m`` and ``m + 1`` (same lag ``tau``,
same radii, same reference times; :func:`~ground_station.analysis.correlation.correlation_sums`):

    K2,r(m) = (1 / (tau dt)) ln( C_m(r) / C_{m+1}(r) )                  (4.25)
    K2 = lim_{m -> inf} lim_{r -> 0} K2,r(m)                              (4.24)

Both limits are taken, as far as a finite series allows: ``K2,r(m)`` is averaged
over the *small* radii of the scaling region of ``C_m`` (its lower half, where
``C_{m+1}`` still has enough pairs), for every ``m`` of the correlation
analysis from the embedding dimension on. K2 is the mean of the last
``plateau_len`` values when they agree within ``plateau_tol``; otherwise the
values are extrapolated as ``K2(m) = K2 + c / m`` (least squares), and K2 is
left out when that gives no positive limit. Units: nats per sample step when
``fs = 1``, nats per second with ``fs`` in Hz. For a single positive Lyapunov
exponent ``K2 <= K1 = lambda1`` (Pesin); a larger K2 has not converged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ground_station.analysis._common import AnalysisError, check_rate
from ground_station.analysis.correlation import CorrelationDimensionResult

__all__ = ["CorrelationEntropyResult", "correlation_entropy"]


@dataclass(frozen=True)
class CorrelationEntropyResult:
    """K2 per dimension and its limit.

    Attributes
    ----------
    radii : ndarray
    dims : ndarray of int
        ``m`` of each ``k2_by_dim`` value.
    k2 : ndarray, shape (len(dims), len(radii))
        ``K2,r(m)`` per radius (NaN where either sum is zero).
    k2_by_dim : ndarray
        Mean over the small radii, per ``m``.
    ranges : list of (int, int)
        Radii ``radii[lo:hi]`` averaged at each ``m``.
    value : float or None
        K2 (per second if ``fs`` was given, else per step); None when not converged.
    method : str
        ``"plateau"``, ``"extrapolated"`` or ``"none"``.
    dim, lag : int
    reason : str
    """

    radii: np.ndarray
    dims: np.ndarray
    k2: np.ndarray
    k2_by_dim: np.ndarray
    ranges: list[tuple[int, int]]
    value: float | None
    method: str
    dim: int
    lag: int
    reason: str

    @property
    def mean(self) -> float:
        """K2 (NaN when not converged)."""
        return float("nan") if self.value is None else self.value


def correlation_entropy(
    gp: CorrelationDimensionResult,
    fs: float = 1.0,
    min_pairs: int = 200,
    plateau_len: int = 3,
    plateau_tol: float = 0.1,
) -> CorrelationEntropyResult:
    """Correlation entropy K2 (thesis eqs. 4.24, 4.25) from a correlation-dimension analysis.

    Parameters
    ----------
    gp : CorrelationDimensionResult
        Correlation sums over at least two dimensions from ``gp.dim`` on.
    fs : float
        Sampling rate (Hz); ``1`` gives nats per step.
    min_pairs : int
        Fewest pairs of ``C_{m+1}`` at a radius averaged.
    plateau_len, plateau_tol : int, float
        The last this many ``K2(m)`` within this fraction of their mean make a plateau.
    """
    check_rate(fs)
    rows = np.flatnonzero(gp.dims[:-1] >= gp.dim)
    if rows.size == 0:
        raise AnalysisError(
            f"K2 needs correlation sums of dimensions {gp.dim} and {gp.dim + 1}; "
            f"the analysis has {gp.dims.tolist()}"
        )
    with np.errstate(divide="ignore", invalid="ignore"):
        k2 = np.log(gp.C[:-1] / gp.C[1:]) * fs / gp.lag
    used, dims, by_dim, ranges = [], [], [], []
    for row in rows:
        fit = gp.fits[row]
        lo, hi = fit.lo, max(fit.lo + 2, (fit.lo + fit.hi + 1) // 2)  # the small radii
        sel = np.arange(lo, hi)
        sel = sel[(gp.pairs[row + 1, sel] >= min_pairs) & np.isfinite(k2[row, sel])]
        if sel.size == 0:
            continue
        used.append(int(row))
        dims.append(int(gp.dims[row]))
        by_dim.append(float(np.mean(k2[row, sel])))
        ranges.append((int(lo), int(hi)))
    if not dims:
        raise AnalysisError(
            "no small radius of the scaling region has enough pairs in the next dimension "
            "to form K2: the series is too short"
        )
    d, v = np.array(dims), np.array(by_dim)
    shown = ", ".join(f"{a:.3g}" for a in v)
    last = v[-plateau_len:]
    value: float | None
    if v.size >= plateau_len and np.mean(last) > 0 and np.all(
        np.abs(last - np.mean(last)) <= plateau_tol * np.mean(last)
    ):
        value, method = float(np.mean(last)), "plateau"
        reason = (f"K2,r(m) settles on {value:.4g} over m = {d[-plateau_len]}..{d[-1]} "
                  f"(small radii; values {shown})")
    elif v.size >= 3:
        # K2(m) = K2 + c / m through the values (the usual 1/m approach to the limit)
        c, k_inf = np.polyfit(1.0 / d, v, 1)
        if k_inf > 0:
            value, method = float(k_inf), "extrapolated"
            reason = (f"K2,r(m) still changes with m ({shown}); extrapolated as K2 + c/m "
                      f"to {value:.4g}")
        else:
            value, method = None, "none"
            reason = (f"K2,r(m) does not converge with m ({shown}) and extrapolates to "
                      f"{k_inf:.3g} <= 0")
    else:
        value, method = None, "none"
        reason = f"K2,r(m) over too few dimensions to judge convergence ({shown})"
    return CorrelationEntropyResult(gp.radii, d, k2[used], v, ranges, value, method, gp.dim,
                                    gp.lag, reason)
