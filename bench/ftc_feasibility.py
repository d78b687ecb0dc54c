"""Study: what a FOPID needs, on the simulated actuator, to do what the thesis's FTC did.

Not the thesis's method (that is ``gcs design``): a Nelder-Mead search, in-process,
directly on the verification criterion -- the largest excursion past the step
responses of T_L and T_U (eqs. 6.9, 6.10; allowance 2 % of the step + one count) over
a healthy 10 mm step and the verification's large leak (13 L/min on the 25 mm step, 8.2 on
the 10 mm step: one needle-valve opening) on 10 and 25 mm steps at 160 kN/m, with the
thesis's prefilter (eq. 6.18) -- under the same stability guard as the design
(identified G2 model: stable, GM >= 6 dB, PM >= 30 deg). It starts from the thesis's
FTC (eq. 6.8). It shows whether the claim "holds 13 L/min inside the bounds" is
possible on this plant at all, and at what integral gain.

Prints ``bench: NAME = VALUE UNIT`` (``--json``: one object):

    feasibility_excess_mm        largest excursion past the allowance at the optimum (<= 0: inside)
    feasibility_thesis_ftc_mm    the same for the thesis's FTC (eq. 6.8)
    feasibility_kp, _ki, _kd, _lambda, _mu   the FOPID found
    feasibility_ki_over_thesis   its Ki over the thesis FTC's 1161.4
    feasibility_gain_margin_db   its gain margin on the identified model
    feasibility_runs             in-process experiments
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy import optimize

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _figures import report  # noqa: E402  (bench/ is not a package)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--evals", type=int, default=250, help="Nelder-Mead evaluations (250)")
    args = ap.parse_args(argv)

    from ground_station.design import design_stages, stability
    from ground_station.design.blas import single_threaded_blas
    from ground_station.design.fopid_model import FopidModel
    from ground_station.design.prefilter_design import THESIS_PREFILTER, time_domain_check
    from ground_station.design.runner import (
        PROFILE_STEP,
        ExperimentAborted,
        ExperimentSpec,
        InProcessLane,
    )
    from ground_station.design.verification import (
        LEAK_REFERENCE_STEP,
        SPRING_K,
        THESIS_FTC,
        leak_ki_for,
    )

    single_threaded_blas()
    lane = InProcessLane()
    model = FopidModel()

    class _Runner:
        lanes = [lane]

        def run(self, spec):
            return lane.run(spec)

    ident = design_stages.identify(_Runner(), 3.0, 8.0, 2)
    guard = design_stages.stability_guard(model, ident.guard_model)
    runs = 0

    def excess(rho) -> float:
        nonlocal runs
        worst = -np.inf
        for amp, flow in ((0.010, 0.0), (0.010, 13.0), (0.025, 13.0)):
            spec = ExperimentSpec(profile=PROFILE_STEP, amplitude=amp, duration=4.0,
                                  gains=tuple(float(x) for x in rho),
                                  leak_ki=leak_ki_for(flow, LEAK_REFERENCE_STEP),
                                  prefilter=THESIS_PREFILTER,
                                  params=(("SIM_KEXT", SPRING_K),))
            runs += 1
            try:
                rec = lane.run(spec)
            except ExperimentAborted:
                return 50.0
            chk = time_domain_check(rec["t"], rec["r"], rec["y"], None)
            worst = max(worst, (max(chk["worst_upper_m"], chk["worst_lower_m"])
                                - chk["allow_m"]) * 1e3)
        return worst

    def f(x: np.ndarray) -> float:
        rho = [np.exp(x[0]), np.exp(x[1]), np.exp(x[2]), x[3], x[4]]
        if not (0.02 <= x[3] <= 0.98 and 0.02 <= x[4] <= 0.98) or guard(rho):
            return 60.0
        return excess(rho)

    x0 = np.array([np.log(THESIS_FTC[0]), np.log(THESIS_FTC[1]), np.log(THESIS_FTC[2]),
                   THESIS_FTC[3], THESIS_FTC[4]])
    thesis_mm = excess(THESIS_FTC)
    res = optimize.minimize(f, x0, method="Nelder-Mead",
                            options={"maxfev": args.evals, "adaptive": True, "fatol": 1e-3})
    rho = [float(np.exp(res.x[0])), float(np.exp(res.x[1])), float(np.exp(res.x[2])),
           float(res.x[3]), float(res.x[4])]
    gm = stability.analyse_loop(model, rho, ident.guard_model).margins.gain_margin_db
    fig = {
        "feasibility_excess_mm": (float(res.fun), "mm"),
        "feasibility_thesis_ftc_mm": (thesis_mm, "mm"),
        "feasibility_kp": (rho[0], "V/m"),
        "feasibility_ki": (rho[1], "V/(m s^lambda)"),
        "feasibility_kd": (rho[2], "V s^mu/m"),
        "feasibility_lambda": (rho[3], "-"),
        "feasibility_mu": (rho[4], "-"),
        "feasibility_ki_over_thesis": (rho[1] / THESIS_FTC[1], "x"),
        "feasibility_gain_margin_db": (float(gm) if gm is not None else float("nan"), "dB"),
        "feasibility_runs": (runs, "runs"),
    }
    report(fig, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
