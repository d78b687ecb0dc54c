"""The thesis's figures the design is set beside, read from its text (Maddahi, ch. 5-6, app. B).

The controllers and prefilters are :mod:`shared.thesis`'s (their one copy); the tables
around them are here. Units as the thesis prints them: RMS values in m (Tables 6.1,
6.2), gains in the firmware's units (V/m ...), J in m^2 (as our J; Table 5.2 gives no
unit). Every number here is quoted from the thesis; none is ours.
"""

from __future__ import annotations

from typing import Any

from shared import thesis

__all__ = ["THESIS", "ESYN", "ROUTH_REALISATION"]

#: the synthetic-error levels, percent (6.2)
ESYN = (0.0, 5.0, 10.0, 20.0, 30.0, 40.0, 50.0, 65.0)

THESIS: dict[str, Any] = {
    # Table 5.2: IFT iterations of the base design (iteration 2 is the design, eq. 5.54)
    "table_5_2": [
        {"rho": list(thesis.IFT_START), "J": 2.24e-7},
        {"rho": list(thesis.FOPID_BASE), "J": 6.51e-8},
        {"rho": [780.4, 686.8, 593.8, 0.654, 0.089], "J": 1.52e-5},
    ],
    "ift_base_rho": list(thesis.FOPID_BASE),
    "ift_base_J": 6.51e-8,
    "ift_best_iteration": 2,
    # Table 6.1: RMS of d1..d5 (m) per mode and delta % (eq. 6.4), modes as ESYN
    "table_6_1_rms_d": [
        [4.35e-5, 8.52e-5, 1.98e-4, 4.61e-4, 6.58e-4],
        [4.35e-5, 8.52e-5, 1.99e-4, 4.58e-4, 6.59e-4],
        [4.35e-5, 8.52e-5, 1.99e-4, 4.55e-4, 6.56e-4],
        [4.35e-5, 8.51e-5, 2.00e-4, 4.54e-4, 6.55e-4],
        [4.35e-5, 8.55e-5, 2.00e-4, 4.49e-4, 6.59e-4],
        [4.35e-5, 8.52e-5, 1.98e-4, 4.45e-4, 6.67e-4],
        [4.35e-5, 8.51e-5, 2.00e-4, 4.44e-4, 6.60e-4],
        [4.35e-5, 8.52e-5, 1.99e-4, 4.37e-4, 6.66e-4],
    ],
    "table_6_1_delta": [
        None,
        [-0.06, -0.09, -0.37, 0.55, -0.09],
        [-0.03, -0.01, -0.70, 1.17, 0.32],
        [-0.02, 0.02, -0.99, 1.50, 0.59],
        [-0.02, -0.35, -0.83, 2.46, -0.05],
        [0.00, -0.09, 0.14, 3.50, -1.25],
        [-0.03, 0.02, -0.89, 3.71, -0.19],
        [0.01, 0.01, -0.34, 5.25, -1.15],
    ],
    "sensitive_level": 4,
    # Table 6.2: RMS of a3 (m) and beta (eq. 6.5); beta not defined for the base mode
    "table_6_2_rms_a3": [1.12e-3, 1.23e-3, 1.47e-3, 2.07e-3, 2.83e-3, 3.59e-3, 4.41e-3, 5.65e-3],
    "table_6_2_beta": [None, 1.21, 1.72, 3.42, 6.39, 10.27, 15.50, 25.44],
    # Table 6.3: alpha_s and [Kp, Ki, Kd, lambda, mu] per mode (base first)
    "table_6_3_alpha_s": [0.02, 1.21, 1.72, 3.42, 6.39, 10.27, 15.50, 25.44],
    "table_6_3_rho": [
        list(thesis.FOPID_BASE),
        [63.9, 353.6, 68.7, 0.692, 0.154],
        [56.7, 362.2, 64.3, 0.713, 0.154],
        [46.2, 507.9, 58.8, 0.739, 0.151],
        [39.2, 606.7, 55.4, 0.738, 0.154],
        [35.9, 729.7, 53.5, 0.764, 0.153],
        [34.2, 849.1, 51.8, 0.804, 0.146],
        list(thesis.FTC_ESYN_65),
    ],
    # eq. 6.8 (= A.1) and eq. A.2
    "ftc_rho": list(thesis.FTC),
    "c65_rho": list(thesis.FTC_ESYN_65),
    # eq. 6.18
    "prefilter": {"k": thesis.PREFILTER_FTC[0], "zeros": list(thesis.PREFILTER_FTC[1]),
                  "poles": list(thesis.PREFILTER_FTC[2])},
    # 6.4: what the bounds are stated to be
    "bounds": {"upper_settling_s": 0.29, "upper_overshoot_pct": 2.0,
               "lower_settling_s": 0.98, "lower_overshoot_pct": 0.0},
    "d4_delta_pct": [0.55, 5.25],
    "beta": [1.21, 25.44],
    # 6.5 / app. A: flows the FTC was shown to hold, L/min
    "leak_held_lpm": 13.0,
    "leak_flows_lpm": {"fig_6_7_large": 7.0, "fig_6_8": 11.5, "fig_6_9": 13.0,
                       "fig_6_10_ramp": 10.0, "fig_a_3": 11.19, "fig_a_4": 11.3},
    # eqs. B.1, B.2 (V -> m, descending powers of s)
    "G1": {"num": [1.13, 0.66], "den": [1.0, 15.82, 10.62, 0.26]},
    "G2": {"num": [343.083, 615.59, 96.52],
           "den": [1.0, 66.11, 5215.04, 8304.04, 1790.68, 20.59]},
    # Tables B.1, B.2: first column of the Routh-Hurwitz array (s^17.. and s^19..)
    "routh_B1": [1.0, 4.9e2, 6.8e4, 4.2e6, 1.3e8, 2.6e9, 3.8e10, 4.8e11, 3.5e12, 1.3e13,
                 2.7e13, 3.0e13, 1.9e13, 6.6e12, 1.2e12, 1.1e11, 4.5e9, 6.5e7],
    "routh_B2": [1.0, 5.4e2, 8.7e4, 6.8e6, 3.3e8, 1.3e10, 5.8e11, 1.6e13, 1.9e14, 1.3e15,
                 5.0e15, 1.1e16, 1.6e16, 1.3e16, 6.3e15, 1.6e15, 2.3e14, 1.8e13, 6.7e11, 9.6e9],
}

#: The Oustaloup realisation with which the thesis's FTC on G1 and G2 gives Tables B.1
#: and B.2 to their two printed digits (found by our check, :mod:`design.stability`):
#: 7 zero/pole pairs per operator (M' = 3; the degrees 17 and 19 need 14 controller
#: poles, not the 10 of 5.6 (iii)'s M' = 2), band 0.01 .. 490 rad/s.
ROUTH_REALISATION = {"m_prime": 3, "wb": 0.01, "wh": 490.0}
