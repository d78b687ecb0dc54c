"""A summary per controller and a verdict per chapter-5 claim.

Verdicts are stated from the data, whatever it says.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ground_station.studies.robustness.analysis import RunResult

__all__ = ["PLANT_CASES", "summarise", "verdicts"]


#: cases whose only difference is the plant (robustness to loads, inertia, friction)
PLANT_CASES = ("spring_45", "spring_80", "spring_160", "mass_10", "mass_25",
               "slaves_1", "slaves_2")


def _stats(values: Sequence[float | None]) -> tuple[float | None, float | None]:
    v = [x for x in values if x is not None]
    return (float(np.mean(v)), float(np.max(v))) if v else (None, None)


def summarise(results: Sequence[RunResult]) -> dict[str, dict[str, Any]]:
    """A summary per controller (keys in the order the controllers first appear).

    Parameters
    ----------
    results : sequence of RunResult
        The runs of the matrix.

    Returns
    -------
    dict
        Controller -> runs, failed (and why), step-type runs and how many settled,
        mean and worst settling time (over settled runs), mean and worst
        overshoot, total IAE, runs that hunt and the largest hunting amplitude
        (um), runs with a large sustained oscillation (``unstable``), mean valve
        RMS, total saturation time, and over :data:`PLANT_CASES` the spread
        (worst / best) of settling time.
    """
    out: dict[str, dict[str, Any]] = {}
    for ctl in dict.fromkeys(r.spec.controller for r in results):
        rs = [r for r in results if r.spec.controller == ctl]
        ok = [r for r in rs if r.ok]
        stepish = [r for r in ok if r.settled is not None]
        settle_mean, settle_worst = _stats([r.settling_s for r in stepish if r.settled])
        os_mean, os_worst = _stats([r.overshoot_pct for r in stepish])
        hunts = [r for r in ok if r.hunting]
        unstable = [r for r in ok if r.unstable]
        plant = [r.settling_s for r in ok if r.spec.case.name in PLANT_CASES
                 and r.settled and r.settling_s]
        out[ctl] = {
            "runs": len(rs),
            "failed": len(rs) - len(ok),
            "failures": [f"{r.spec.case.name}: {r.error}" for r in rs if not r.ok],
            "step_runs": len(stepish),
            "settled_runs": sum(1 for r in stepish if r.settled),
            "settling_mean_s": settle_mean,
            "settling_worst_s": settle_worst,
            "overshoot_mean_pct": os_mean,
            "overshoot_worst_pct": os_worst,
            "iae_total": float(sum(r.iae for r in ok if r.iae is not None)),
            "hunting_runs": len(hunts),
            "hunting_cases": [r.spec.case.name for r in hunts],
            "hunting_max_um": max((r.hunting_um for r in hunts), default=0.0),
            "unstable_runs": len(unstable),
            "unstable_cases": [r.spec.case.name for r in unstable],
            "u_rms_mean": _stats([r.u_rms for r in ok])[0],
            "saturation_total_s": float(sum(r.saturation_s or 0.0 for r in ok)),
            "plant_settling_spread": (max(plant) / min(plant)) if plant else None,
        }
    return out


def _paired_settling(results: Sequence[RunResult], a: str, b: str
                     ) -> tuple[list[str], list[str], list[float]]:
    """Step cases both controllers ran: (cases a settled first, cases b did, ratios a/b).

    An unsettled run counts as slowest; cases where neither settled are left out.
    """
    by = {(r.spec.case.name, r.spec.controller): r for r in results}
    wins: list[str] = []
    losses: list[str] = []
    ratios: list[float] = []
    for case in dict.fromkeys(r.spec.case.name for r in results):
        ra, rb = by.get((case, a)), by.get((case, b))
        if not (ra and rb and ra.ok and rb.ok and ra.settled is not None):
            continue
        sa = ra.settling_s if ra.settled else math.inf
        sb = rb.settling_s if rb.settled else math.inf
        if math.isinf(sa) and math.isinf(sb):
            continue
        (wins if sa < sb else losses).append(case)
        if math.isfinite(sa) and math.isfinite(sb) and sb > 0:
            ratios.append(sa / sb)
    return wins, losses, ratios


def verdicts(results: Sequence[RunResult], summary: Mapping[str, Mapping[str, Any]]
             ) -> list[dict[str, Any]]:
    """A verdict per thesis claim, from the data.

    Parameters
    ----------
    results : sequence of RunResult
        The runs of the matrix.
    summary : mapping
        :func:`summarise` of the same runs.

    Returns
    -------
    list of dict
        ``{claim, holds, evidence}``; ``holds`` is True, False, or None when the
        runs needed were not made. The rules are in docs/robustness.md.
    """
    out: list[dict[str, Any]] = []
    fop, qft = summary.get("fopid"), summary.get("qft")

    claim = "FOPID settles faster than QFT (thesis ch. 5)"
    if fop and qft:
        wins, losses, ratios = _paired_settling(results, "fopid", "qft")
        total = len(wins) + len(losses)
        med = float(np.median(ratios)) if ratios else None
        holds = total > 0 and len(wins) * 2 > total and (med is None or med < 1.0)
        ev = (f"FOPID faster in {len(wins)} of {total} step cases"
              + (f" (not in {losses})" if losses else "")
              + (f"; median settling ratio FOPID/QFT {med:.2f}" if med is not None else "")
              + f"; mean settling FOPID {_fmt(fop['settling_mean_s'])} s, "
              f"QFT {_fmt(qft['settling_mean_s'])} s")
        out.append({"claim": claim, "holds": bool(holds) if total else None, "evidence": ev})
    else:
        out.append({"claim": claim, "holds": None, "evidence": "FOPID or QFT not run"})

    claim = "FOPID does not hunt (no steady-state limit cycle)"
    if fop:
        # an unstable run is no evidence about stick-slip hunting either way
        ev = (f"FOPID hunting in {fop['hunting_runs']} runs {fop['hunting_cases']}"
              f" (largest {fop['hunting_max_um']:.0f} um); large sustained oscillation "
              f"(unstable) in {fop['unstable_runs']} runs {fop['unstable_cases']}")
        out.append({"claim": claim, "holds": fop["hunting_runs"] == 0, "evidence": ev})
    else:
        out.append({"claim": claim, "holds": None, "evidence": "FOPID not run"})

    claim = "QFT hunts under stick-slip friction (thesis Fig. 5.7)"
    if qft:
        ev = (f"QFT hunting in {qft['hunting_runs']} runs {qft['hunting_cases']}"
              f" (largest {qft['hunting_max_um']:.0f} um); unstable in "
              f"{qft['unstable_runs']} runs {qft['unstable_cases']}")
        out.append({"claim": claim, "holds": qft["hunting_runs"] > 0, "evidence": ev})
    else:
        out.append({"claim": claim, "holds": None, "evidence": "QFT not run"})

    claim = "FOPID is robust across the matrix (every run completes and settles)"
    if fop:
        ok = fop["failed"] == 0 and fop["settled_runs"] == fop["step_runs"]
        others = {k: v for k, v in summary.items() if k != "fopid"}
        worst = fop["settling_worst_s"]
        no_worse = all(
            v["settling_worst_s"] is None or (worst is not None and worst <= v["settling_worst_s"])
            for v in others.values()
        )
        ev = (f"FOPID: {fop['failed']} failed, {fop['settled_runs']}/{fop['step_runs']} step "
              f"runs settled, worst settling {_fmt(worst)} s, plant-case spread "
              f"{_fmt(fop['plant_settling_spread'])}x; "
              + "; ".join(f"{k}: worst {_fmt(v['settling_worst_s'])} s, "
                          f"{v['settled_runs']}/{v['step_runs']} settled, {v['failed']} failed"
                          for k, v in others.items()))
        out.append({"claim": claim, "holds": bool(ok and no_worse), "evidence": ev})
    else:
        out.append({"claim": claim, "holds": None, "evidence": "FOPID not run"})

    claim = "FOPID is more robust than the baselines (settles in as many runs, worst no worse)"
    others = {k: v for k, v in summary.items() if k != "fopid"}
    if fop and others:
        worst = fop["settling_worst_s"]
        holds = all(
            fop["settled_runs"] >= v["settled_runs"]
            and (v["settling_worst_s"] is None
                 or (worst is not None and worst <= v["settling_worst_s"]))
            for v in others.values()
        )
        ev = "; ".join(f"{k}: {v['settled_runs']}/{v['step_runs']} settled, {v['failed']} failed,"
                       f" worst {_fmt(v['settling_worst_s'])} s" for k, v in summary.items())
        out.append({"claim": claim, "holds": bool(holds), "evidence": ev})
    else:
        out.append({"claim": claim, "holds": None, "evidence": "FOPID or no baseline run"})
    return out


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g}"
