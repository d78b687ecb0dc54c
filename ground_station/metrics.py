"""Step-response metrics and a hunting (limit-cycle) detector.

Conventions
-----------
* Plain 1-D float arrays in (SI units: s, m, V), a frozen dataclass out; every
  result has ``as_dict()`` giving JSON-ready values (non-finite floats become
  ``None``, because JSON has no NaN).
* A *step* goes from the level ``r0`` before it to the final reference ``r1``
  at the step time ``t0``; its size is ``d = r1 - r0``. When the reference
  changes inside the record, ``t0`` is the first change and ``r0`` the value
  before it; when it is constant, the step is taken at ``t[0]`` from the first
  measured output ``y[0]`` to ``r[0]`` (a record that starts with the reference
  already applied).
* Settling time: the time, counted from ``t0``, after which ``|y - r1|`` stays
  within ``band * |d|`` (at least ``min_band_m``) to the end of the window (2 %
  band by default). A response that is outside the band at the last sample, or
  inside it for less than ``min_hold_frac`` of the window, has not settled:
  ``settled`` is False and ``settling_s`` is NaN.
* Overshoot: the largest excursion of ``y`` past ``r1`` in the direction of the
  step, in percent of ``|d|`` (0 when ``y`` never passes ``r1``).
* Steady-state error: the mean of ``r - y`` over the last ``steady_frac`` of
  the window (10 % by default).
* IAE: the trapezoidal integral of ``|r - y|`` over the window (m s).
* Rise time: from the first crossing of 10 % of the step to the first crossing
  of 90 % (NaN when 90 % is never reached).
* Valve: ``u_rms`` is the RMS of ``u`` over the window, ``saturation_s`` the time
  with ``|u| >= u_max`` (within a relative 1e-6, because the firmware saturates
  to exactly ``u_max``).

Hunting is a sustained oscillation of several encoder counts at steady state
(stick-slip against an integer-order integrator, thesis ch. 5). The detector
(:func:`detect_hunting`) tells it from quantisation flicker (+-1 count) and from
noise by asking for (i) a median per-cycle peak-to-peak swing of at least
``2 * min_counts`` counts, cycles being counted by a Schmitt trigger whose
hysteresis is wider than the flicker, (ii) at least ``min_cycles`` cycles and
(iii) regular cycles: the coefficient of variation of the cycle periods at
most ``max_period_cv``, which random crossings caused by noise do not meet.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from math import isfinite
from typing import Any

import numpy as np

from ground_station.jsonable import jsonable

__all__ = [
    "ENCODER_RESOLUTION_M",
    "Hunting",
    "SegmentMetrics",
    "StepMetrics",
    "TrackingMetrics",
    "detect_hunting",
    "segment_metrics",
    "settling_time",
    "step_metrics",
    "tracking_metrics",
]

#: encoder resolution of the rig, 0.032 mm per count (thesis ch. 5)
ENCODER_RESOLUTION_M = 32e-6



class _AsDict:
    """Mixin: ``as_dict()`` for frozen result dataclasses."""

    def as_dict(self) -> dict[str, Any]:
        """Fields as a JSON-ready dict (NaN and inf become ``None``)."""
        return {k: jsonable(v) for k, v in asdict(self).items()}  # type: ignore[call-overload]


@dataclass(frozen=True)
class StepMetrics(_AsDict):
    """Metrics of one step response (see the module docstring for definitions).

    Attributes
    ----------
    t_step : float
        Step time ``t0`` (s).
    r_initial, r_final : float
        Level before the step and the final reference (m).
    settled : bool
        Whether ``y`` ends inside the band and stays there.
    settling_s : float
        Settling time from ``t0`` (s); NaN when not settled.
    overshoot_pct : float
        Overshoot in percent of the step size.
    steady_error_m : float
        Mean of ``r - y`` over the last ``steady_frac`` of the window (m).
    iae : float
        Integral of ``|r - y|`` over the window (m s).
    rise_s : float
        10-90 % rise time (s); NaN when 90 % is never reached.
    u_rms : float
        RMS valve command (V); NaN when ``u`` was not given.
    saturation_s : float
        Time at the valve limit (s); NaN when ``u`` was not given.
    """

    t_step: float
    r_initial: float
    r_final: float
    settled: bool
    settling_s: float
    overshoot_pct: float
    steady_error_m: float
    iae: float
    rise_s: float
    u_rms: float
    saturation_s: float


@dataclass(frozen=True)
class SegmentMetrics(_AsDict):
    """Per-segment step metrics of a piecewise-constant reference, and a summary.

    Attributes
    ----------
    segments : tuple of StepMetrics
        One entry per constant-reference segment with a step larger than ``min_step``.
    n_segments : int
        ``len(segments)``.
    settled_fraction : float
        Fraction of segments that settled.
    settling_mean_s, settling_max_s : float
        Mean and largest settling time over the settled segments (NaN if none);
        ``settling_max_s`` is NaN too when any segment did not settle, so a
        summary never hides an unsettled step.
    overshoot_max_pct : float
        Largest overshoot of any segment.
    iae : float
        Sum of the segment IAEs (m s).
    steady_error_max_m : float
        Largest ``|steady_error_m|`` of any segment (m).
    rise_mean_s : float
        Mean rise time over segments that reached 90 % (NaN if none).
    u_rms : float
        RMS valve command over the analysed span (NaN when ``u`` not given).
    saturation_s : float
        Total time at the valve limit over the analysed span.
    """

    segments: tuple[StepMetrics, ...]
    n_segments: int
    settled_fraction: float
    settling_mean_s: float
    settling_max_s: float
    overshoot_max_pct: float
    iae: float
    steady_error_max_m: float
    rise_mean_s: float
    u_rms: float
    saturation_s: float


@dataclass(frozen=True)
class TrackingMetrics(_AsDict):
    """Tracking metrics for a continuously varying reference (e.g. a sine).

    Attributes
    ----------
    iae : float
        Integral of ``|r - y|`` (m s).
    rms_error_m, max_error_m : float
        RMS and largest ``|r - y|`` (m).
    u_rms, saturation_s : float
        As in :class:`StepMetrics`.
    """

    iae: float
    rms_error_m: float
    max_error_m: float
    u_rms: float
    saturation_s: float


@dataclass(frozen=True)
class Hunting(_AsDict):
    """Result of :func:`detect_hunting`.

    Attributes
    ----------
    hunting : bool
        True when a sustained limit cycle of several counts was found.
    amplitude_m : float
        Half the median per-cycle peak-to-peak swing (m); 0 when no full cycle was counted.
    frequency_hz : float
        Limit-cycle frequency, 1 / median cycle period (Hz); NaN with fewer than 1 cycle.
    cycles : float
        Full cycles counted by the Schmitt trigger (half-cycles count 0.5).
    period_cv : float
        Coefficient of variation of the cycle periods (NaN with fewer than 1 cycle).
    peak_to_peak_m : float
        Peak-to-peak of the window (m), flicker and noise included.
    window_s : float
        Length of the analysed window (s).
    """

    hunting: bool
    amplitude_m: float
    frequency_hz: float
    cycles: float
    period_cv: float
    peak_to_peak_m: float
    window_s: float


# ---------------------------------------------------------------- input checks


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


# ----------------------------------------------------------------- step metrics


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


# --------------------------------------------------------------------- hunting


def _schmitt_transitions(s: np.ndarray, h: float) -> np.ndarray:
    """Indices where ``s`` through a Schmitt trigger at ``+-h`` changes state.

    A transition is ``s`` passing ``+h`` after last having been below ``-h``, or
    passing ``-h`` after last having been above ``+h``; the first threshold met
    only sets the initial state.
    """
    state = 0  # 0 unknown, +1 high, -1 low
    out: list[int] = []
    for i in np.flatnonzero((s > h) | (s < -h)):
        new = 1 if s[i] > h else -1
        if new != state:
            if state != 0:
                out.append(int(i))
            state = new
    return np.asarray(out, dtype=np.int64)


def detect_hunting(
    t: Any,
    y: Any,
    r: Any = None,
    resolution: float = ENCODER_RESOLUTION_M,
    *,
    window_s: float | None = None,
    steady_frac: float = 0.3,
    min_counts: float = 1.5,
    min_cycles: float = 2.0,
    max_period_cv: float = 0.25,
) -> Hunting:
    """Detect a steady-state limit cycle (hunting) in a quantised position signal.

    The window analysed is the last ``window_s`` seconds, or the last
    ``steady_frac`` of the record; the caller passes a window that is at steady
    state (e.g. the second half of the last constant-reference segment). The
    signal is ``y - r`` when ``r`` is given (so a constant offset or a slow
    reference drift is not mistaken for motion), else ``y``; it is centred on the
    mid-point of its 1st and 99th percentiles. A trend is not removed: a
    monotone creep crosses the trigger at most once and is never a cycle, while
    a fitted line over a few cycles would tilt them and shift their crossings.

    Parameters
    ----------
    t : array_like, shape (n,)
        Time (s), strictly increasing.
    y : array_like, shape (n,)
        Measured position (m), encoder-quantised.
    r : array_like, shape (n,), optional
        Reference (m).
    resolution : float
        Encoder count (m); 32e-6 on the rig.
    window_s : float, optional
        Length of the steady-state window (s) ending at the last sample.
    steady_frac : float
        Fraction of the record used when ``window_s`` is not given.
    min_counts : float
        Smallest hunting amplitude in counts (half the peak-to-peak). The default
        1.5 (a swing of 3 counts) is above +-1-count flicker, which swings 2.
    min_cycles : float
        Full cycles (half-cycles count 0.5) needed to call an oscillation sustained.
    max_period_cv : float
        Largest coefficient of variation of the cycle periods for a limit cycle.

    Returns
    -------
    Hunting

    Raises
    ------
    ValueError
        On bad input, or a window with fewer than 8 samples.
    """
    tt = _time(t)
    yy = _vector("y", y, tt.size)
    s = yy if r is None else yy - _vector("r", r, tt.size)
    if not (resolution > 0 and isfinite(resolution)):
        raise ValueError(f"resolution must be a positive finite number (m), got {resolution!r}")
    if not (min_counts > 0.5 and isfinite(min_counts)):
        raise ValueError(f"min_counts must be > 0.5 (flicker swings 1 count), got {min_counts!r}")
    if not (min_cycles >= 1 and isfinite(min_cycles)):
        raise ValueError(f"min_cycles must be a finite number >= 1, got {min_cycles!r}")
    if window_s is None:
        start_t = tt[-1] - _fraction("steady_frac", steady_frac) * (tt[-1] - tt[0])
    else:
        if not (window_s > 0 and isfinite(window_s)):
            raise ValueError(f"window_s must be a positive finite number (s), got {window_s!r}")
        start_t = tt[-1] - window_s
    i0 = int(np.searchsorted(tt, start_t))
    tw, sw = tt[i0:], s[i0:]
    if tw.size < 8:
        raise ValueError(f"the hunting window holds {tw.size} samples; at least 8 are needed")
    lo, hi = np.percentile(sw, [1.0, 99.0])
    sw = sw - 0.5 * (lo + hi)
    # Hysteresis: a little below the smallest hunting amplitude (above the
    # half-count that two-level flicker reaches about its centre), and at least
    # half the window's half-range, so that noise riding on a large swing does
    # not re-trigger at each threshold.
    h = max(0.8 * min_counts * resolution, 0.25 * (hi - lo))
    trans = _schmitt_transitions(sw, h)
    cycles = max(0.0, (trans.size - 1) / 2.0)
    nan = float("nan")
    if trans.size >= 3:
        # Full periods from rising-to-rising and falling-to-falling transitions.
        periods = np.concatenate([np.diff(tw[trans[0::2]]), np.diff(tw[trans[1::2]])])
        freq = 1.0 / float(np.median(periods))
        cv = float(np.std(periods) / np.mean(periods))
        # Swing of each full cycle: two consecutive half-cycles.
        pp = np.array([np.ptp(sw[a:b]) for a, b in zip(trans[:-2], trans[2:], strict=True)])
        amplitude = 0.5 * float(np.median(pp))
    else:
        freq, cv, amplitude = nan, nan, 0.0
    # Quantised swings are whole counts: allow a tenth of a count of rounding.
    big_enough = 2.0 * amplitude >= (2.0 * min_counts - 0.1) * resolution
    regular = trans.size >= 3 and cv <= max_period_cv
    return Hunting(
        hunting=bool(big_enough and cycles >= min_cycles and regular),
        amplitude_m=amplitude,
        frequency_hz=freq,
        cycles=cycles,
        period_cv=cv,
        peak_to_peak_m=float(np.ptp(sw)),
        window_s=float(tw[-1] - tw[0]),
    )
