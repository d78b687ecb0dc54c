"""The robustness report: Markdown with PNG plots in the style of the thesis's Figs. 5.7-5.15."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ground_station.studies.robustness.analysis import RunResult

__all__ = ["build_report"]


_COLOURS = {"fopid": "tab:blue", "qft": "tab:red", "pid": "tab:green"}


def _summary_figure(rep: Any, results: Sequence[RunResult]) -> None:
    """Grouped bars per case: settling time and hunting amplitude of each controller."""
    import matplotlib.pyplot as plt

    cases = list(dict.fromkeys(r.spec.case.name for r in results))
    ctls = list(dict.fromkeys(r.spec.controller for r in results))
    by = {(r.spec.case.name, r.spec.controller): r for r in results}
    x = np.arange(len(cases))
    w = 0.8 / max(len(ctls), 1)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9.0, 5.5), sharex=True)
    for k, ctl in enumerate(ctls):
        rs = [by.get((c, ctl)) for c in cases]
        settle = [r.settling_s if r and r.ok and r.settling_s is not None else np.nan for r in rs]
        hunt = [r.hunting_um if r and r.ok and r.hunting else 0.0 for r in rs]
        # a step-type run that never settled gets a hollow marker at the top
        unsettled = [i for i, r in enumerate(rs) if r and r.ok and r.settled is False]
        col = _COLOURS.get(ctl)
        ax1.bar(x + (k - (len(ctls) - 1) / 2) * w, settle, w, color=col, label=ctl.upper())
        ax1.plot(x[unsettled] + (k - (len(ctls) - 1) / 2) * w, [1.0] * len(unsettled), "v",
                 mfc="none", color=col, transform=ax1.get_xaxis_transform(), clip_on=False)
        ax2.bar(x + (k - (len(ctls) - 1) / 2) * w, hunt, w, color=col)
    ax1.set_ylabel("settling (s)")
    ax1.set_title("settling time (hollow marker: did not settle) and hunting amplitude", fontsize=9)
    ax1.legend(fontsize=8)
    ax2.set_ylabel("hunting (um)")
    ax2.set_xticks(x, cases, rotation=45, ha="right", fontsize=8)
    for ax in (ax1, ax2):
        ax.grid(True, axis="y", alpha=0.3)
    rep.figure(fig, "summary", "settling time and hunting amplitude per case and controller "
               "(unstable runs are not hunting and are not drawn in the lower panel)")


def build_report(
    results: Sequence[RunResult],
    summary: Mapping[str, Mapping[str, Any]],
    verdict_list: Sequence[Mapping[str, Any]],
    out_dir: str | Path,
) -> Path:
    """Write ``report.md`` with tables and one PNG per case (Figs. 5.7-5.15 style).

    Parameters
    ----------
    results : sequence of RunResult
        The runs (their ``trace`` gives the plots).
    summary : mapping
        :func:`summarise` of the runs.
    verdict_list : sequence of dict
        :func:`verdicts` of the runs.
    out_dir : path
        Folder for ``report.md`` and the PNGs (created if missing).

    Returns
    -------
    Path
        The path of ``report.md``.
    """
    import matplotlib.pyplot as plt

    from ground_station.report import Report

    rep = Report("Robustness study: FOPID vs QFT vs PID (thesis ch. 5)", out_dir)
    rep.section("Verdicts", "Each thesis claim, judged from the runs below "
                "(simulated actuator; the thesis's numbers came from the rig).")
    rep.table(["claim", "holds", "evidence"],
              [[v["claim"], {True: "yes", False: "no", None: "n/a"}[v["holds"]], v["evidence"]]
               for v in verdict_list])
    rep.section("Summary per controller")
    keys = ["runs", "failed", "settled_runs", "step_runs", "settling_mean_s",
            "settling_worst_s", "overshoot_mean_pct", "overshoot_worst_pct", "iae_total",
            "hunting_runs", "hunting_max_um", "unstable_runs", "u_rms_mean",
            "saturation_total_s", "plant_settling_spread"]
    rep.table(["controller", *keys], [[c, *(s[k] for k in keys)] for c, s in summary.items()])
    _summary_figure(rep, results)
    rep.section("Runs", "Settling: 2 % band (at least one encoder count) from the step; "
                "multi-step: mean over settled segments. Hunting: amplitude (hunting_um) and "
                "median per-cycle peak-to-peak swing (hunting_pp_um, >= 3 counts = 96 um "
                "to count) of a steady-state limit cycle, 0 when none.")
    cols = ["case", "controller", "settling_s", "overshoot_pct", "steady_error_m", "iae",
            "hunting_um", "hunting_pp_um", "hunting_hz", "unstable", "u_rms", "saturation_s",
            "load_peak_dev_m", "error"]
    rep.table(cols, [[r.as_dict()[k] for k in cols] for r in results])

    rep.section("Responses")
    for case in dict.fromkeys(r.spec.case for r in results):
        runs = [r for r in results if r.spec.case == case and r.ok and r.trace is not None]
        if not runs:
            continue
        fig, (ax1, ax3, ax2) = plt.subplots(3, 1, figsize=(7.5, 7.0), sharex=True,
                                            gridspec_kw={"height_ratios": [2, 1.2, 1]})
        tr0 = runs[0].trace
        ax1.plot(tr0["t"], tr0["r"] * 1e3, "k--", lw=1.0, label="reference", zorder=5)
        for r in runs:
            tr = r.trace
            # an unstable run is drawn faint and underneath, so the others stay visible
            style = {"color": _COLOURS.get(r.spec.controller),
                     "alpha": 0.3 if r.unstable else 1.0, "zorder": 1 if r.unstable else 3}
            label = r.spec.controller.upper() + (" (unstable)" if r.unstable else "")
            ax1.plot(tr["t"], tr["y"] * 1e3, lw=1.0, label=label, **style)
            ax3.plot(tr["t"], (tr["y"] - tr["r"]) * 1e6, lw=0.8, **style)
            ax2.plot(tr["t"], tr["u"], lw=0.8, **style)
        # Keep the axes on the reference so one unstable run does not flatten the
        # others (its numbers are in the tables); the error panel shows hunting.
        rlo, rhi = float(np.min(tr0["r"])), float(np.max(tr0["r"]))
        pad = 0.6 * max(abs(case.amplitude_m), rhi - rlo, 1e-4)
        ax1.set_ylim((rlo - pad) * 1e3, (rhi + pad) * 1e3)
        ax1.set_ylabel("position (mm)")
        ax1.legend(loc="best", fontsize=8)
        ax3.set_ylim(-400, 400)
        ax3.axhline(0.0, color="k", lw=0.5)
        ax3.set_ylabel("y - r (um)")
        ax2.set_ylabel("valve (V)")
        ax2.set_xlabel("time (s)")
        for ax in (ax1, ax2, ax3):
            ax.grid(True, alpha=0.3)
        ax1.set_title(f"{case.name}: K={case.spring_kn_m:g} kN/m, +{case.mass_add_kg:g} kg, "
                      f"{case.slaves} slaves ({case.figure})", fontsize=9)
        rep.figure(fig, f"case_{case.name}",
                   f"{case.name} ({case.figure} style); the error panel is clipped at "
                   "+-400 um (one count = 32 um)")
    return rep.write()
