"""The metrics' result records: frozen dataclasses with JSON-ready ``as_dict()``."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from ground_station.jsonable import jsonable

__all__ = ["ENCODER_RESOLUTION_M", "Hunting", "SegmentMetrics", "StepMetrics", "TrackingMetrics"]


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
