"""Step, segment and tracking metrics of a response (settling, overshoot, IAE, ...)."""

from __future__ import annotations

from math import isfinite
from typing import Any

import numpy as np

from ground_station.metrics._checks import (
    _check_min_band,
    _fraction,
    _hold,
    _time,
    _trapz_abs,
    _valve,
    _vector,
)
from ground_station.metrics.results import SegmentMetrics, StepMetrics, TrackingMetrics

__all__ = ["segment_metrics", "settling_time", "step_metrics", "tracking_metrics"]


def _step_window(
    t: np.ndarray,
    r: np.ndarray,
    y: np.ndarray,
    u: np.ndarray | None,
    r0: float,
    band: float,
    steady_frac: float,
    u_max: float,
    min_band_m: float = 0.0,
    min_hold_frac: float = 0.0,
) -> StepMetrics:
    """Metrics of a window that starts at the step (``t[0]`` = t0, ``r`` constant = r1)."""
    r1 = float(r[-1])
    d = r1 - r0
    if d == 0.0:
        raise ValueError("the step has zero size: the reference equals the level before it")
    t0 = float(t[0])
    err = r - y
    settling = settling_time(t, y, r1, max(band * abs(d), min_band_m),
                             min_hold_s=min_hold_frac * float(t[-1] - t[0]))
    settled = isfinite(settling)
    sign = 1.0 if d > 0 else -1.0
    overshoot = max(0.0, float(np.max(sign * (y - r1))) / abs(d) * 100.0)
    n_ss = max(1, int(round(steady_frac * t.size)))
    steady = float(np.mean(err[-n_ss:]))
    progress = sign * (y - r0) / abs(d)  # 0 at the start level, 1 at the final reference
    hit10 = np.flatnonzero(progress >= 0.1)
    hit90 = np.flatnonzero(progress >= 0.9)
    rise = float(t[hit90[0]] - t[hit10[0]]) if hit90.size else float("nan")
    u_rms, sat = _valve(t, u, u_max)
    return StepMetrics(
        t_step=t0,
        r_initial=float(r0),
        r_final=r1,
        settled=settled,
        settling_s=settling,
        overshoot_pct=overshoot,
        steady_error_m=steady,
        iae=_trapz_abs(t, err),
        rise_s=rise,
        u_rms=u_rms,
        saturation_s=sat,
    )


def settling_time(
    t: Any, y: Any, target: float, tol: float, *, min_hold_s: float = 0.0
) -> float:
    """Time from ``t[0]`` after which ``|y - target| <= tol`` holds to the end.

    Parameters
    ----------
    t, y : array_like, shape (n,)
        Time (s) and signal.
    target : float
        Value settled to.
    tol : float
        Half-width of the band, in the units of ``y`` (> 0).
    min_hold_s : float
        The band must hold at least this long before the end (s); a signal that
        enters it just before the record ends (e.g. a limit cycle wider than the
        band caught at the right instant) has not settled.

    Returns
    -------
    float
        Seconds from ``t[0]``; 0 when ``y`` never leaves the band, NaN when the
        last sample is outside it or the band held less than ``min_hold_s``.
    """
    tt = _time(t, min_len=1)
    yy = _vector("y", y, tt.size)
    if not (tol > 0 and isfinite(tol)):
        raise ValueError(f"tol must be a positive finite number, got {tol!r}")
    if not (min_hold_s >= 0 and isfinite(min_hold_s)):
        raise ValueError(f"min_hold_s must be a finite number >= 0 (s), got {min_hold_s!r}")
    outside = np.abs(yy - target) > tol
    if outside[-1]:
        return float("nan")
    if not outside.any():
        return 0.0
    t_in = tt[int(np.flatnonzero(outside)[-1]) + 1]
    if tt[-1] - t_in < min_hold_s:
        return float("nan")
    return float(t_in - tt[0])


def _change_points(r: np.ndarray, tol: float) -> np.ndarray:
    """Indices ``i`` with ``|r[i] - r[i-1]| > tol`` (the first sample of a new level)."""
    return np.flatnonzero(np.abs(np.diff(r)) > tol) + 1


def step_metrics(
    t: Any,
    r: Any,
    y: Any,
    u: Any = None,
    *,
    band: float = 0.02,
    steady_frac: float = 0.1,
    u_max: float = 10.0,
    min_band_m: float = 0.0,
    min_hold_frac: float = 0.0,
) -> StepMetrics:
    """Metrics of a single step response.

    Parameters
    ----------
    t : array_like, shape (n,)
        Time (s), strictly increasing.
    r : array_like, shape (n,)
        Reference (m): constant, or one level followed by one step. If it changes
        more than once, use :func:`segment_metrics`.
    y : array_like, shape (n,)
        Measured output (m).
    u : array_like, shape (n,), optional
        Valve command (V); gives ``u_rms`` and ``saturation_s``.
    band : float
        Settling band as a fraction of the step size (0.02 = 2 %).
    steady_frac : float
        Fraction of the window (from the step to the end) averaged for the
        steady-state error.
    u_max : float
        Valve command limit (V).
    min_band_m : float
        Smallest half-width of the settling band (m). Pass the encoder count
        when a small step's 2 % band would be narrower than the sensor resolves.
    min_hold_frac : float
        Fraction of the window (step to end) that the band must hold at the end
        for the response to count as settled (0: the last sample suffices).

    Returns
    -------
    StepMetrics
        The window analysed runs from the step to the end of the record.

    Raises
    ------
    ValueError
        On bad shapes, non-finite samples, a reference with more than one step,
        or no step at all.
    """
    tt = _time(t)
    rr = _vector("r", r, tt.size)
    yy = _vector("y", y, tt.size)
    uu = None if u is None else _vector("u", u, tt.size)
    _fraction("band", band)
    _fraction("steady_frac", steady_frac)
    _check_min_band(min_band_m)
    scale = max(float(np.max(np.abs(rr))), float(np.max(np.abs(yy))), 1e-300)
    cps = _change_points(rr, 1e-9 * scale)
    if cps.size > 1:
        raise ValueError(
            f"r must hold at most one step for step_metrics, got {cps.size} changes "
            f"(first at t={tt[cps[0]]:g} s); use segment_metrics for multi-step references"
        )
    if cps.size == 1:
        i0, r0 = int(cps[0]), float(rr[cps[0] - 1])
    else:
        i0, r0 = 0, float(yy[0])
    if tt.size - i0 < 2:
        raise ValueError(f"the step at t={tt[i0]:g} s leaves fewer than 2 samples to analyse")
    if rr[i0] == r0:
        raise ValueError(
            f"no step to analyse: r is constant at {r0:g} and the output starts there"
        )
    sl = slice(i0, None)
    return _step_window(
        tt[sl], rr[sl], yy[sl], None if uu is None else uu[sl],
        r0, band, steady_frac, u_max, min_band_m, _hold(min_hold_frac),
    )


def segment_metrics(
    t: Any,
    r: Any,
    y: Any,
    u: Any = None,
    *,
    band: float = 0.02,
    steady_frac: float = 0.1,
    u_max: float = 10.0,
    min_step: float = 1e-6,
    min_band_m: float = 0.0,
    min_hold_frac: float = 0.0,
) -> SegmentMetrics:
    """Step metrics per constant-reference segment of a multi-step reference.

    Each segment starts where ``r`` changes and ends just before the next change
    (the last one at the end of the record); its step goes from the previous level
    to the segment's level. The first segment, before any change, counts as a step
    from ``y[0]`` when ``|r[0] - y[0]| > min_step``.

    Parameters
    ----------
    t, r, y, u, band, steady_frac, u_max, min_band_m, min_hold_frac
        As in :func:`step_metrics` (``min_hold_frac`` of each segment).
    min_step : float
        Steps no larger than this (m) are not analysed (a reference that dithers
        by rounding must not produce empty segments).

    Returns
    -------
    SegmentMetrics
        Per-segment metrics and their summary.

    Raises
    ------
    ValueError
        On bad input, or when no segment has a step larger than ``min_step``.
    """
    tt = _time(t)
    rr = _vector("r", r, tt.size)
    yy = _vector("y", y, tt.size)
    uu = None if u is None else _vector("u", u, tt.size)
    _fraction("band", band)
    _fraction("steady_frac", steady_frac)
    if not (min_step >= 0 and isfinite(min_step)):
        raise ValueError(f"min_step must be a finite number >= 0, got {min_step!r}")
    _check_min_band(min_band_m)
    cps = _change_points(rr, min_step)
    starts = [0, *cps.tolist()]
    ends = [*cps.tolist(), tt.size]
    segs: list[StepMetrics] = []
    for k, (a, b) in enumerate(zip(starts, ends, strict=True)):
        r0 = float(yy[0]) if k == 0 else float(rr[a - 1])
        if abs(float(rr[a]) - r0) <= min_step or b - a < 2:
            continue
        sl = slice(a, b)
        segs.append(
            _step_window(
                tt[sl], rr[sl], yy[sl], None if uu is None else uu[sl],
                r0, band, steady_frac, u_max, min_band_m, _hold(min_hold_frac),
            )
        )
    if not segs:
        raise ValueError(f"r holds no step larger than min_step={min_step:g} m")
    nan = float("nan")
    settled = [s.settling_s for s in segs if s.settled]
    rises = [s.rise_s for s in segs if isfinite(s.rise_s)]
    span = slice(int(np.searchsorted(tt, segs[0].t_step)), None)
    u_rms, sat = _valve(tt[span], None if uu is None else uu[span], u_max)
    return SegmentMetrics(
        segments=tuple(segs),
        n_segments=len(segs),
        settled_fraction=len(settled) / len(segs),
        settling_mean_s=float(np.mean(settled)) if settled else nan,
        settling_max_s=float(np.max(settled)) if len(settled) == len(segs) else nan,
        overshoot_max_pct=max(s.overshoot_pct for s in segs),
        iae=float(sum(s.iae for s in segs)),
        steady_error_max_m=max(abs(s.steady_error_m) for s in segs),
        rise_mean_s=float(np.mean(rises)) if rises else nan,
        u_rms=u_rms,
        saturation_s=sat,
    )


def tracking_metrics(
    t: Any, r: Any, y: Any, u: Any = None, *, u_max: float = 10.0
) -> TrackingMetrics:
    """Tracking metrics for a continuously varying reference (sine).

    Parameters
    ----------
    t, r, y, u, u_max
        As in :func:`step_metrics`.

    Returns
    -------
    TrackingMetrics
    """
    tt = _time(t)
    rr = _vector("r", r, tt.size)
    yy = _vector("y", y, tt.size)
    uu = None if u is None else _vector("u", u, tt.size)
    e = rr - yy
    u_rms, sat = _valve(tt, uu, u_max)
    return TrackingMetrics(
        iae=_trapz_abs(tt, e),
        rms_error_m=float(np.sqrt(np.mean(e * e))),
        max_error_m=float(np.max(np.abs(e))),
        u_rms=u_rms,
        saturation_s=sat,
    )
