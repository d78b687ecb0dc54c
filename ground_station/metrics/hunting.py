"""The hunting (limit-cycle) detector: sustained multi-count oscillation, not flicker."""

from __future__ import annotations

from math import isfinite
from typing import Any

import numpy as np

from ground_station.metrics._checks import _fraction, _time, _vector
from ground_station.metrics.results import ENCODER_RESOLUTION_M, Hunting

__all__ = ["detect_hunting"]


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
