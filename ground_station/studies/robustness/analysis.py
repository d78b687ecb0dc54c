"""The metrics of one robustness run, from its record.

Settling, overshoot, IAE, hunting and load recovery.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ground_station.errors import GcsError
from ground_station.jsonable import finite_or_none, jsonable
from ground_station.metrics import (
    ENCODER_RESOLUTION_M,
    detect_hunting,
    segment_metrics,
    settling_time,
    step_metrics,
    tracking_metrics,
)
from ground_station.studies.robustness.config import BAND, HOLD, PROFILE_NAMES, RunSpec

__all__ = ["RunResult", "UNSTABLE_FRACTION", "analyse_run", "failed_run"]


@dataclass(frozen=True)
class RunResult:
    """Metrics of one run (None where a metric does not apply or the run failed).

    ``trace`` holds the t, r, y, u columns for the plots; it is not part of
    :meth:`as_dict`.
    """

    spec: RunSpec
    ok: bool
    error: str | None = None
    sysid: int | None = None
    record_id: int | None = None
    settled: bool | None = None
    settling_s: float | None = None
    settled_fraction: float | None = None
    overshoot_pct: float | None = None
    steady_error_m: float | None = None
    rise_s: float | None = None
    iae: float | None = None
    rms_error_m: float | None = None
    max_error_m: float | None = None
    load_peak_dev_m: float | None = None
    load_recovery_s: float | None = None
    hunting: bool | None = None
    hunting_um: float | None = None
    hunting_pp_um: float | None = None
    hunting_hz: float | None = None
    unstable: bool | None = None
    u_rms: float | None = None
    saturation_s: float | None = None
    trace: Mapping[str, np.ndarray] | None = field(default=None, repr=False, compare=False)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dict with the docs/contract.md keys first."""
        c = self.spec.case
        d: dict[str, Any] = {
            "controller": self.spec.controller,
            "spring_kn_m": c.spring_kn_m,
            "mass_add_kg": c.mass_add_kg,
            "slaves": c.slaves,
            "profile": PROFILE_NAMES[c.profile],
            "settling_s": self.settling_s,
            "overshoot_pct": self.overshoot_pct,
            "iae": self.iae,
            "hunting_um": self.hunting_um,
            "u_rms": self.u_rms,
            "profile_id": c.profile,
            "case": c.name,
            "figure": c.figure,
            "amplitude_m": c.amplitude_m,
            "duration_s": c.duration_s,
            "gap_m": c.gap_m,
            "load_mode": c.load_mode,
            "load_amp_n": c.load_amp_n,
            "ok": self.ok,
            "error": self.error,
            "sysid": self.sysid,
            "record_id": self.record_id,
        }
        skip = set(d) | {"spec", "trace"}
        for f in dataclasses.fields(self):
            if f.name not in skip:
                d[f.name] = getattr(self, f.name)
        return {k: jsonable(v) for k, v in d.items()}



#: a sustained oscillation larger than this fraction of the reference amplitude
#: is a loss of stability, not stick-slip hunting (which lives at a few counts)
UNSTABLE_FRACTION = 0.1


def _hunting_fields(t: np.ndarray, y: np.ndarray, r: np.ndarray, t_from: float,
                    resolution: float, amplitude: float) -> dict[str, Any]:
    """Hunting in the second half of ``[t_from, end]``, split into hunting and unstable.

    A limit cycle whose amplitude exceeds :data:`UNSTABLE_FRACTION` of the
    reference amplitude is reported as ``unstable`` (with its amplitude in
    ``hunting_um``) and not counted as hunting. ``hunting_um`` is the amplitude
    (half the median per-cycle swing), ``hunting_pp_um`` that swing, the quantity
    the detector's ">= 3 counts" is about: a 64 um hunting is a 4-count swing.
    """
    t_start = t_from + 0.5 * (t[-1] - t_from)
    sel = t >= t_start
    h = detect_hunting(t[sel], y[sel], r[sel], resolution, steady_frac=1.0)
    big = h.hunting and h.amplitude_m > UNSTABLE_FRACTION * abs(amplitude)
    return {
        "hunting": h.hunting and not big,
        "unstable": big,
        "hunting_um": h.amplitude_m * 1e6 if h.hunting else 0.0,
        "hunting_pp_um": 2.0 * h.amplitude_m * 1e6 if h.hunting else 0.0,
        "hunting_hz": finite_or_none(h.frequency_hz) if h.hunting else None,
    }


def analyse_run(
    spec: RunSpec,
    columns: Mapping[str, np.ndarray],
    *,
    resolution: float = ENCODER_RESOLUTION_M,
    u_max: float = 10.0,
    sysid: int | None = None,
    record_id: int | None = None,
) -> RunResult:
    """Metrics of one record of the matrix.

    Parameters
    ----------
    spec : RunSpec
        The run (its case decides the windows, see the module docstring).
    columns : mapping
        Record columns; ``t``, ``r``, ``y`` and ``u`` are used.
    resolution : float
        Encoder count (m): floor of the settling band and unit of the hunting detector.
    u_max : float
        Valve limit (V).
    sysid, record_id : int, optional
        Where the record came from (reported only).

    Returns
    -------
    RunResult
        With the record's ``t, r, y, u`` kept in ``trace`` for the plots.

    Raises
    ------
    GcsError
        When a column is missing or the record is too short for its case.
    """
    missing = [k for k in ("t", "r", "y", "u") if k not in columns]
    if missing:
        raise GcsError(f"record lacks column(s) {missing}; got {sorted(columns)}")
    t, r, y, u = (np.asarray(columns[k], dtype=np.float64) for k in ("t", "r", "y", "u"))
    if t.size < 100:
        raise GcsError(f"record of run {spec.case.name}/{spec.controller} holds {t.size} "
                       "samples; at least 100 are needed for the metrics")
    case = spec.case
    res: dict[str, Any] = {}
    try:
        if case.kind == "step":
            m = step_metrics(t, r, y, u, band=BAND, u_max=u_max, min_band_m=resolution,
                             min_hold_frac=HOLD)
            res.update(_step_fields(m))
            res.update(_hunting_fields(t, y, r, t[0], resolution, case.amplitude_m))
        elif case.kind == "multistep":
            seg = segment_metrics(t, r, y, u, band=BAND, u_max=u_max,
                                  min_step=0.1 * case.amplitude_m, min_band_m=resolution,
                                  min_hold_frac=HOLD)
            res.update(
                settled=seg.settled_fraction == 1.0,
                settling_s=finite_or_none(seg.settling_mean_s),
                settled_fraction=seg.settled_fraction,
                overshoot_pct=seg.overshoot_max_pct,
                steady_error_m=seg.steady_error_max_m,
                rise_s=finite_or_none(seg.rise_mean_s),
                iae=seg.iae,
                u_rms=finite_or_none(seg.u_rms),
                saturation_s=finite_or_none(seg.saturation_s),
            )
            # the last change of r at all (a step below min_step is still a change)
            changes = np.flatnonzero(np.diff(r) != 0.0)
            t_last = float(t[changes[-1] + 1]) if changes.size else float(t[0])
            res.update(_hunting_fields(t, y, r, t_last, resolution, case.amplitude_m))
        elif case.kind == "sine":
            tm = tracking_metrics(t, r, y, u, u_max=u_max)
            res.update(iae=tm.iae, rms_error_m=tm.rms_error_m, max_error_m=tm.max_error_m,
                       u_rms=tm.u_rms, saturation_s=tm.saturation_s)
        else:  # load_step, load_sine: the step before the load, the rejection after it
            pre = t < case.load_t0_s
            m = step_metrics(t[pre], r[pre], y[pre], u[pre], band=BAND, u_max=u_max,
                             min_band_m=resolution, min_hold_frac=HOLD)
            res.update(_step_fields(m))
            post = ~pre
            tm = tracking_metrics(t, r, y, u, u_max=u_max)  # whole run: IAE, valve
            after = tracking_metrics(t[post], r[post], y[post], u[post], u_max=u_max)
            res.update(iae=tm.iae, u_rms=tm.u_rms, saturation_s=tm.saturation_s,
                       rms_error_m=after.rms_error_m, load_peak_dev_m=after.max_error_m)
            if case.kind == "load_step":
                tol = max(BAND * abs(m.r_final - m.r_initial), resolution)
                hold = HOLD * float(t[-1] - case.load_t0_s)
                res["load_recovery_s"] = finite_or_none(
                    settling_time(t[post], y[post] - r[post], 0.0, tol, min_hold_s=hold))
                res.update(_hunting_fields(t, y, r, case.load_t0_s, resolution,
                                              case.amplitude_m))
    except ValueError as exc:  # a record the metrics cannot read is a user-facing failure
        raise GcsError(f"run {case.name}/{spec.controller}: {exc}") from exc
    return RunResult(spec=spec, ok=True, sysid=sysid, record_id=record_id,
                     trace={"t": t, "r": r, "y": y, "u": u}, **res)


def _step_fields(m: Any) -> dict[str, Any]:
    return {
        "settled": m.settled,
        "settling_s": finite_or_none(m.settling_s),
        "overshoot_pct": m.overshoot_pct,
        "steady_error_m": m.steady_error_m,
        "rise_s": finite_or_none(m.rise_s),
        "iae": m.iae,
        "u_rms": finite_or_none(m.u_rms),
        "saturation_s": finite_or_none(m.saturation_s),
    }


def failed_run(spec: RunSpec, error: str, sysid: int | None = None) -> RunResult:
    """The result of a run that did not complete (safety abort, rejected parameter...).

    Parameters
    ----------
    spec : RunSpec
        The run that failed.
    error : str
        Why, as the user will read it.
    sysid : int, optional
        The firmware it ran on.

    Returns
    -------
    RunResult
        ``ok`` False, no metrics.
    """
    return RunResult(spec=spec, ok=False, error=error, sysid=sysid)
