"""On-board d4 wavelet leakage monitor (thesis ch. 4.4, eqs. 4.33 and 6.4).

The firmware feeds the displacement error ``e_r`` (metres) one sample per 1 kHz
tick into a streaming Daubechies-8 analysis filter bank with decimation by two
at every level. The RMS of the level-``level`` detail coefficients produced
during a window of ``window`` samples is the monitored figure ("d4" for the
default level 4). No whole-window transform is ever computed inside the tick:
each level keeps a 16-tap circular delay line and a decimation phase, so one
sample costs on average fewer than 32 multiply-adds.

Conventions
-----------
Difference equation. At level ``j`` (input ``a_{j-1}``, with ``a_0 = e_r``) the
filter bank computes, every second input sample ``m = 2 o + 1``,

    a_j[o] = sum_{k=0}^{15} h_lo[k] a_{j-1}[2 o + 1 - k]
    d_j[o] = sum_{k=0}^{15} h_hi[k] a_{j-1}[2 o + 1 - k]

with ``h_lo``/``h_hi`` the db8 decomposition filters of PyWavelets
(``pywt.Wavelet("db8").dec_lo / dec_hi``). This is exactly PyWavelets'
``downsampling_convolution``; only ``a_j`` is formed for ``j < level`` and only
``d_level`` at the deepest level.

Timing. The level-``L`` coefficient ``d_L[o]`` becomes available at input
sample ``n = 2^L o + 2^L - 1`` (counted from :func:`monitor_init`).

Boundary handling. The delay lines start at zero, so the stream from the first
sample after :func:`monitor_init` equals ``pywt.wavedec(x, "db8", mode="zero")``
of everything fed so far; after that the bank runs on across windows, so a
window's coefficients use the samples *before* the window as their left
context (no extension at window edges) and the coefficients whose support
reaches past the window's last sample are not yet formed (they fall in the next
window). The window RMS is over the ``d_L`` coefficients that became available
during the window's samples. A whole-window ``pywt.wavedec(window, "db8",
level=5)`` (symmetric extension) differs from this only in its ~14 boundary
coefficients; ``docs/monitor.md`` gives the measured difference.

Windows. ``hop = 0`` means non-overlapping windows (a result every ``window``
samples). ``0 < hop <= window`` gives a result every ``hop`` samples over the
last ``window`` samples (a ring of the last coefficients' squares).

State. One float64 vector made by :func:`monitor_init`; its layout is private
to this module (header, per-level delay lines and phases, coefficient ring).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np
import pywt

from shared.events import Kind, severity, text

__all__ = [
    "DB8_DEC_HI",
    "DB8_DEC_LO",
    "LeakMonitor",
    "MonitorEvent",
    "monitor_init",
    "monitor_restart",
    "monitor_rms",
    "monitor_size",
    "monitor_run",
    "monitor_step",
    "monitor_window_count",
    "window_rms",
]

# db8 analysis filters, taken once from PyWavelets so the on-board bank and the
# ground-station reference use the very same numbers. Global arrays are frozen
# into the compiled code by numba.
DB8_DEC_LO = np.array(pywt.Wavelet("db8").dec_lo, dtype=np.float64)
DB8_DEC_HI = np.array(pywt.Wavelet("db8").dec_hi, dtype=np.float64)
_TAPS = 16

# --- private state layout -------------------------------------------------
_LEVEL = 0  # decomposition level L
_WINDOW = 1  # window length W (samples)
_HOP = 2  # samples between results (W when non-overlapping)
_N = 3  # samples fed since init
_RMS = 4  # RMS of d_L over the last completed window
_NWIN = 5  # completed windows
_CAP = 6  # capacity of the coefficient ring
_RCOUNT = 7  # coefficients ever written to the ring
_VERSION = 8  # layout tag, so a state vector can be recognised in a dump
_HDR = 10
_LVL_STRIDE = 2 + _TAPS  # [write position, decimation phase, delay line x16]
_LAYOUT_TAG = 48.0  # "db8, layout 1"
MAX_LEVEL = 10


def monitor_init(level: int = 4, window: int = 1000, hop: int = 0) -> np.ndarray:
    """Make the state vector of a fresh monitor.

    Parameters
    ----------
    level : int
        Detail level watched (thesis: 4), 1..10.
    window : int
        Window length in samples (1 kHz ticks); at least ``2**level`` so every
        window holds a coefficient.
    hop : int
        Samples between results; 0 (default) for non-overlapping windows,
        otherwise ``1 <= hop <= window``.

    Returns
    -------
    ndarray of float64
        The state; pass it to :func:`monitor_step` / :func:`monitor_rms`.
    """
    level, window, hop = int(level), int(window), int(hop)
    if not 1 <= level <= MAX_LEVEL:
        raise ValueError(f"level must be in 1..{MAX_LEVEL}, got {level}")
    if window < 2**level:
        raise ValueError(
            f"window must be at least 2**level = {2**level} samples for level {level}, "
            f"got {window}"
        )
    if not 0 <= hop <= window:
        raise ValueError(f"hop must be 0 (non-overlapping) or 1..window={window}, got {hop}")
    hop_eff = window if hop == 0 else hop
    cap = window // 2**level + 2
    state = np.zeros(monitor_size(level, window), dtype=np.float64)
    state[_LEVEL] = level
    state[_WINDOW] = window
    state[_HOP] = hop_eff
    state[_CAP] = cap
    state[_VERSION] = _LAYOUT_TAG
    return state


def monitor_size(level: int, window: int) -> int:
    """Length of the state vector :func:`monitor_init` makes for ``level`` and ``window``."""
    return _HDR + int(level) * _LVL_STRIDE + 2 * (int(window) // 2 ** int(level) + 2)


@nb.njit(cache=True, nogil=True)
def monitor_restart(state: np.ndarray) -> None:
    """Start a monitor over, in place: as :func:`monitor_init` made it, settings kept.

    The realtime loop restarts its operation monitor when an experiment hands the
    loop back, so windows count from that tick (compiled, allocates nothing).
    """
    state[_N] = 0.0
    state[_RMS] = 0.0
    state[_NWIN] = 0.0
    state[_RCOUNT] = 0.0
    end = _HDR + int(state[_LEVEL]) * _LVL_STRIDE + 2 * int(state[_CAP])
    state[_HDR:end] = 0.0  # (a state kept in a longer buffer: only its own part)


@nb.njit(cache=True, fastmath=False, boundscheck=False, nogil=True)
def monitor_step(state: np.ndarray, x: float) -> int:
    """Feed one sample of ``e_r`` (metres); return 1 when a window just completed.

    Compiled (numba ``njit``) and callable from other compiled functions. When
    it returns 1, :func:`monitor_rms` gives the window's RMS of ``d_level``.
    """
    level = int(state[_LEVEL])
    n = int(state[_N])
    v = x
    for j in range(level):
        b = _HDR + j * _LVL_STRIDE
        pos = int(state[b])
        state[b + 2 + pos] = v
        state[b] = (pos + 1) % _TAPS
        if state[b + 1] == 0.0:
            # even input index: decimated away, nothing to pass down
            state[b + 1] = 1.0
            break
        state[b + 1] = 0.0
        # convolve: newest sample at pos, x[m - k] at (pos - k) mod 16
        acc = 0.0
        taps = DB8_DEC_HI if j == level - 1 else DB8_DEC_LO
        for k in range(_TAPS):
            idx = pos - k
            if idx < 0:
                idx += _TAPS
            acc += taps[k] * state[b + 2 + idx]
        if j < level - 1:
            v = acc
        else:
            cap = int(state[_CAP])
            rb = _HDR + level * _LVL_STRIDE
            slot = int(state[_RCOUNT]) % cap
            state[rb + slot] = acc * acc
            state[rb + cap + slot] = n
            state[_RCOUNT] += 1.0
    state[_N] = n + 1
    window = int(state[_WINDOW])
    hop = int(state[_HOP])
    done = n + 1 - window
    if done < 0 or done % hop != 0:
        return 0
    # window over samples n-W+1 .. n: sum the ring entries produced there
    cap = int(state[_CAP])
    rb = _HDR + level * _LVL_STRIDE
    total = 0.0
    count = 0
    filled = min(int(state[_RCOUNT]), cap)
    for i in range(filled):
        if state[rb + cap + i] > n - window:
            total += state[rb + i]
            count += 1
    state[_RMS] = math.sqrt(total / count) if count > 0 else 0.0
    state[_NWIN] += 1.0
    return 1


@nb.njit(cache=True, nogil=True)
def monitor_rms(state: np.ndarray) -> float:
    """RMS of the level-``level`` detail over the last completed window (0 before one)."""
    return state[_RMS]


@nb.njit(cache=True)
def monitor_window_count(state: np.ndarray) -> int:
    """Number of windows completed since :func:`monitor_init`."""
    return int(state[_NWIN])


@nb.njit(cache=True)
def monitor_run(state: np.ndarray, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Feed a whole array; return (sample index that closed each window, its RMS)."""
    n_max = xs.size // max(int(state[_HOP]), 1) + 1
    ticks = np.empty(n_max, dtype=np.int64)
    rms = np.empty(n_max, dtype=np.float64)
    k = 0
    for i in range(xs.size):
        if monitor_step(state, xs[i]) == 1:
            ticks[k] = int(state[_N]) - 1
            rms[k] = state[_RMS]
            k += 1
    return ticks[:k], rms[:k]


def window_rms(
    x: np.ndarray, level: int = 4, window: int = 1000, hop: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Run a fresh on-board monitor over a whole signal.

    Parameters
    ----------
    x : array_like, shape (n,)
        Displacement error samples (metres) at 1 kHz.
    level, window, hop
        As :func:`monitor_init`.

    Returns
    -------
    ticks : ndarray of int64
        Index of the sample that completed each window.
    rms : ndarray of float64
        RMS of ``d_level`` in each window.
    """
    xs = np.ascontiguousarray(x, dtype=np.float64)
    if xs.ndim != 1:
        raise ValueError(f"x must be one-dimensional, got shape {xs.shape}")
    if not np.all(np.isfinite(xs)):
        raise ValueError("x must be finite (got NaN or Inf)")
    return monitor_run(monitor_init(level, window, hop), xs)


# --- Python side: baseline, delta, alarm ---------------------------------


@dataclass(frozen=True)
class MonitorEvent:
    """Something the firmware node should send.

    Attributes
    ----------
    kind : str
        ``"value"`` (every window), ``"baseline"`` (captured/loaded/reset),
        ``"alarm"`` (raised) or ``"clear"`` (alarm cleared).
    values : dict
        NAMED_VALUE_FLOAT name -> value (``LEAK_D4`` in metres, ``LEAK_DEL`` in %);
        only ``"value"`` events carry them, so telemetry has one of each per window.
    text : str or None
        STATUSTEXT to send, if any.
    severity : int
        MAV_SEVERITY for the STATUSTEXT (4 warning, 5 notice, 6 info).
    """

    kind: str
    values: dict[str, float] = field(default_factory=dict)
    text: str | None = None
    severity: int = 6



def _say(kind: str, event: Kind, detail: str, sev: int | None = None) -> MonitorEvent:
    """A monitor event with its STATUSTEXT in the one format :mod:`shared.events` gives."""
    return MonitorEvent(kind, {}, text(event, detail=detail), severity(event) if sev is None
                        else sev)


class LeakMonitor:
    """Baseline, change in percent and alarm with hysteresis over window RMS values.

    The compiled kernel gives one d4 RMS per window; this class, fed those
    values, keeps the healthy baseline, computes the change (thesis eqs. 4.33,
    6.4) ``delta = 100 (d4 - d4_healthy) / d4_healthy`` and raises an alarm
    when ``|delta|`` reaches ``threshold_pct`` (or, with ``direction`` -1 / +1,
    only a drop / a rise) on ``confirm`` consecutive windows; the alarm clears
    when the change falls below ``threshold_pct - hysteresis_pct``.

    Parameters
    ----------
    threshold_pct : float
        LKM_THR, alarm threshold on the change in percent (> 0).
    hysteresis_pct : float or None
        Clear band below the threshold; default 20 % of the threshold.
    baseline : float
        Healthy d4 RMS (metres); NaN for none (no delta, no alarm until captured).
    capture_windows : int
        Windows averaged by :meth:`capture`.
    confirm : int
        Consecutive windows beyond the threshold that raise the alarm.
    direction : int
        0 two-sided, -1 alarm on a drop only (the thesis's leakage signature),
        +1 on a rise only.
    """

    def __init__(
        self,
        threshold_pct: float = 10.0,
        hysteresis_pct: float | None = None,
        baseline: float = math.nan,
        capture_windows: int = 3,
        confirm: int = 1,
        direction: int = 0,
    ) -> None:
        if not (math.isfinite(threshold_pct) and threshold_pct > 0):
            raise ValueError(f"threshold_pct must be finite and > 0, got {threshold_pct}")
        if hysteresis_pct is None:
            hysteresis_pct = 0.2 * threshold_pct
        if not (math.isfinite(hysteresis_pct) and 0 <= hysteresis_pct < threshold_pct):
            raise ValueError(
                f"hysteresis_pct must be in [0, threshold_pct={threshold_pct}), "
                f"got {hysteresis_pct}"
            )
        if int(capture_windows) < 1:
            raise ValueError(f"capture_windows must be >= 1, got {capture_windows}")
        if int(confirm) < 1:
            raise ValueError(f"confirm must be >= 1, got {confirm}")
        if direction not in (-1, 0, 1):
            raise ValueError(f"direction must be -1, 0 or 1, got {direction}")
        self.threshold_pct = float(threshold_pct)
        self.hysteresis_pct = float(hysteresis_pct)
        self.capture_windows = int(capture_windows)
        self.confirm = int(confirm)
        self.direction = int(direction)
        self.baseline = math.nan
        self.alarm = False
        self.last_rms = math.nan
        self.last_delta = math.nan
        self._capturing: list[float] | None = None
        self._beyond = 0
        if not math.isnan(baseline):
            self.set_baseline(baseline)

    def configure(
        self, threshold_pct: float | None = None, hysteresis_pct: float | None = None
    ) -> None:
        """Change the threshold (LKM_THR) in place, keeping baseline, capture and alarm.

        A firmware applies new parameters at an experiment start with this rather
        than a new object, so a capture armed by MAV_CMD_USER_3 before the run
        survives. Without ``hysteresis_pct`` the band stays 20 % of the threshold
        if it was the default, else it is kept (and must stay below the threshold).
        """
        thr = self.threshold_pct if threshold_pct is None else float(threshold_pct)
        if not (math.isfinite(thr) and thr > 0):
            raise ValueError(f"threshold_pct must be finite and > 0, got {threshold_pct}")
        if hysteresis_pct is None:
            was_default = math.isclose(self.hysteresis_pct, 0.2 * self.threshold_pct)
            hysteresis_pct = 0.2 * thr if was_default else self.hysteresis_pct
        hyst = float(hysteresis_pct)
        if not (math.isfinite(hyst) and 0 <= hyst < thr):
            raise ValueError(
                f"hysteresis_pct must be in [0, threshold_pct={thr}), got {hysteresis_pct}"
            )
        self.threshold_pct, self.hysteresis_pct = thr, hyst

    # baseline management --------------------------------------------------
    def set_baseline(self, value: float) -> list[MonitorEvent]:
        """Load a healthy baseline (e.g. from a parameter); it must be finite and > 0."""
        value = float(value)
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"baseline must be a finite d4 RMS > 0 (metres), got {value}")
        self.baseline = value
        self._capturing = None
        self._beyond = 0
        return [
            _say("baseline", Kind.LEAK_BASELINE, f"baseline d4 {value * 1e6:.3f} um")
        ]

    def capture(self) -> list[MonitorEvent]:
        """Start capturing the healthy baseline (MAV_CMD_USER_3 p1=1).

        The baseline becomes the mean of the next ``capture_windows`` windows.
        """
        self._capturing = []
        return [
            _say("baseline", Kind.LEAK_BASELINE,
                 f"capturing baseline over {self.capture_windows} windows")
        ]

    def reset(self) -> list[MonitorEvent]:
        """Forget baseline and alarm (MAV_CMD_USER_3 p1=0)."""
        events = []
        if self.alarm:
            events.append(_say("clear", Kind.LEAK_CLEARED, "by reset"))
        self.baseline = math.nan
        self.alarm = False
        self.last_delta = math.nan
        self._capturing = None
        self._beyond = 0
        events.append(_say("baseline", Kind.LEAK_BASELINE, "reset: no baseline"))
        return events

    @property
    def capturing(self) -> bool:
        """True while a baseline capture is collecting windows."""
        return self._capturing is not None

    # per-window update ----------------------------------------------------
    def delta(self, rms: float) -> float:
        """Change of ``rms`` against the baseline in percent (NaN without baseline)."""
        if math.isnan(self.baseline):
            return math.nan
        return 100.0 * (rms - self.baseline) / self.baseline

    def _signed(self, delta: float) -> float:
        """The change as the alarm direction reads it (a drop is positive for -1)."""
        return abs(delta) if self.direction == 0 else self.direction * delta

    def _beyond_threshold(self, delta: float) -> bool:
        return self._signed(delta) >= self.threshold_pct

    def _below_clear(self, delta: float) -> bool:
        return self._signed(delta) < self.threshold_pct - self.hysteresis_pct

    def feed(self, rms: float) -> list[MonitorEvent]:
        """Take one completed-window RMS (metres); return the events to send."""
        rms = float(rms)
        if not math.isfinite(rms) or rms < 0:
            raise ValueError(f"window RMS must be finite and >= 0, got {rms}")
        events: list[MonitorEvent] = []
        self.last_rms = rms
        if self._capturing is not None:
            self._capturing.append(rms)
            if len(self._capturing) >= self.capture_windows:
                mean = float(np.mean(self._capturing))
                self._capturing = None
                if mean > 0:
                    events += self.set_baseline(mean)
                else:
                    events.append(
                        _say("baseline", Kind.LEAK_BASELINE, "capture failed: d4 RMS is zero", 4)
                    )
        d = self.delta(rms)
        self.last_delta = d
        events.append(MonitorEvent("value", {"LEAK_D4": rms, "LEAK_DEL": d}))
        if math.isnan(d):
            return events
        if not self.alarm:
            self._beyond = self._beyond + 1 if self._beyond_threshold(d) else 0
            if self._beyond >= self.confirm:
                self.alarm = True
                events.append(_say("alarm", Kind.LEAK_ALARM,
                                   f"leakage suspected: d4 change {d:+.1f}% "
                                   f"(thr {self.threshold_pct:.1f}%)"))
        elif self._below_clear(d):
            self.alarm = False
            self._beyond = 0
            events.append(_say("clear", Kind.LEAK_CLEARED, f"d4 change {d:+.1f}%"))
        return events
