"""The thesis's Tables 4.3 and 4.4 (Maddahi, chapter 4), as printed, in SI-like units.

Table 4.3 gives each measure of P1 for three experiments per leakage level and
their average; Table 4.4 the percent change of the averages against the healthy
mode, ``delta = (H - F) / H * 100`` (eq. 4.33: positive when the measure falls;
the opposite sign of :func:`ground_station.wavelets.percent_change`).

Scales undone here: the thesis prints lambda_1 times (-1), K2 times 1e2, the
detail RMS ``d1..d5`` divided by 1e5 and the approximation RMS ``a1..a5`` by
1e7 (Pa). The rig's lambda_1 is negative (about -0.14 per step): it is not
chaotic. One printed value disagrees with its own row: the ML average of d1
reads 0.377 while its three experiments (0.279, 0.277, 0.276) average 0.277;
Table 4.4 prints -0.97 % there, which neither gives (0.277: -0.7 %). Both are
kept as printed, and noted. Elsewhere Table 4.4 follows eq. 4.33 of the printed
averages to within 0.5 point (the rounding of three-digit values).
"""

from __future__ import annotations

from typing import Any

__all__ = ["THESIS_NOTES", "THESIS_TABLE_4_3", "THESIS_TABLE_4_4", "thesis_average"]

_LEVELS = ("NL", "SL", "ML", "LL")

# measure -> (scale to SI-like units, {level: (exp 1, exp 2, exp 3, average)}) as printed
_PRINTED: dict[str, tuple[float, dict[str, tuple[float, float, float, float]]]] = {
    "Dc": (1.0, {"NL": (1.412, 1.431, 1.406, 1.416), "SL": (1.413, 1.407, 1.406, 1.409),
                 "ML": (1.321, 1.358, 1.344, 1.341), "LL": (1.201, 1.188, 1.045, 1.145)}),
    "Dsigma": (1.0, {"NL": (1.177, 1.159, 1.196, 1.177), "SL": (1.137, 1.163, 1.144, 1.148),
                     "ML": (1.181, 1.157, 1.181, 1.173), "LL": (1.281, 1.252, 1.325, 1.286)}),
    "lambda1": (-1.0, {"NL": (0.139, 0.136, 0.141, 0.139), "SL": (0.140, 0.139, 0.141, 0.140),
                       "ML": (0.139, 0.137, 0.136, 0.137), "LL": (0.138, 0.137, 0.131, 0.135)}),
    "K2_mean": (1e-2, {"NL": (1.469, 1.449, 1.477, 1.465), "SL": (1.491, 1.477, 1.459, 1.476),
                       "ML": (1.354, 1.353, 1.367, 1.358), "LL": (1.125, 1.069, 1.114, 1.103)}),
    "rms_d1": (1e5, {"NL": (0.276, 0.273, 0.275, 0.275), "SL": (0.274, 0.274, 0.273, 0.274),
                     "ML": (0.279, 0.277, 0.276, 0.377), "LL": (0.286, 0.284, 0.283, 0.284)}),
    "rms_d2": (1e5, {"NL": (0.984, 0.968, 0.979, 0.977), "SL": (0.971, 0.969, 0.966, 0.969),
                     "ML": (0.998, 0.989, 0.985, 0.991), "LL": (1.016, 1.009, 1.006, 1.010)}),
    "rms_d3": (1e5, {"NL": (1.547, 1.525, 1.547, 1.540), "SL": (1.524, 1.526, 1.516, 1.522),
                     "ML": (1.571, 1.552, 1.553, 1.559), "LL": (1.596, 1.586, 1.588, 1.590)}),
    "rms_d4": (1e5, {"NL": (0.182, 0.182, 0.181, 0.182), "SL": (0.174, 0.178, 0.186, 0.179),
                     "ML": (0.179, 0.176, 0.181, 0.179), "LL": (0.184, 0.182, 0.186, 0.184)}),
    "rms_d5": (1e5, {"NL": (0.244, 0.264, 0.278, 0.262), "SL": (0.169, 0.177, 0.177, 0.174),
                     "ML": (0.138, 0.134, 0.142, 0.138), "LL": (0.115, 0.114, 0.115, 0.115)}),
    "rms_a1": (1e7, {"NL": (1.021, 1.011, 1.022, 1.018), "SL": (1.013, 1.014, 1.012, 1.013),
                     "ML": (1.029, 1.025, 1.024, 1.026), "LL": (1.057, 1.051, 1.048, 1.052)}),
    "rms_a2": (1e7, {"NL": (1.442, 1.429, 1.446, 1.439), "SL": (1.433, 1.434, 1.432, 1.433),
                     "ML": (1.455, 1.449, 1.448, 1.451), "LL": (1.495, 1.487, 1.482, 1.488)}),
    "rms_a3": (1e7, {"NL": (2.039, 2.021, 2.045, 2.035), "SL": (2.026, 2.028, 2.025, 2.026),
                     "ML": (2.058, 2.049, 2.049, 2.052), "LL": (2.115, 2.102, 2.096, 2.104)}),
    "rms_a4": (1e7, {"NL": (2.884, 2.858, 2.892, 2.878), "SL": (2.865, 2.869, 2.864, 2.866),
                     "ML": (2.911, 2.898, 2.898, 2.902), "LL": (2.990, 2.973, 2.964, 2.976)}),
    "rms_a5": (1e7, {"NL": (4.077, 4.042, 4.091, 4.070), "SL": (4.052, 4.057, 4.051, 4.053),
                     "ML": (4.117, 4.099, 4.098, 4.105), "LL": (4.229, 4.203, 4.191, 4.208)}),
}

#: Table 4.3: measure -> level -> {"runs": [3 values], "average": value} (units undone)
THESIS_TABLE_4_3: dict[str, dict[str, dict[str, Any]]] = {
    key: {lv: {"runs": [scale * v for v in vals[:3]], "average": scale * vals[3]}
          for lv, vals in levels.items()}
    for key, (scale, levels) in _PRINTED.items()
}

#: Table 4.4: measure -> [delta_SL, delta_ML, delta_LL] in %, delta = (H - F) / H * 100
THESIS_TABLE_4_4: dict[str, list[float]] = {
    "Dc": [0.54, 5.32, 19.18],
    "Dsigma": [2.49, 0.36, -9.23],
    "lambda1": [-0.96, 0.96, 2.40],
    "K2_mean": [-0.72, 7.30, 24.73],
    "rms_d1": [0.36, -0.97, -3.52],
    "rms_d2": [0.85, -1.39, -3.41],
    "rms_d3": [1.14, -1.23, -3.27],
    "rms_d4": [1.28, 1.65, -1.28],
    "rms_d5": [33.46, 47.32, 56.23],
    "rms_a1": [0.49, -0.78, -3.34],
    "rms_a2": [0.41, -0.81, -3.40],
    "rms_a3": [0.42, -0.83, -3.40],
    "rms_a4": [0.41, -0.84, -3.39],
    "rms_a5": [0.41, -0.85, -3.38],
}

THESIS_NOTES = [
    "Table 4.4 delta = (H - F) / H * 100 (eq. 4.33): positive when a measure falls",
    "lambda1 is printed times (-1): the rig's exponent is about -0.14, not chaotic",
    "K2 is printed times 1e2 (as K2,r averaged over m: the thesis found no K2 limit)",
    "d1..d5 are printed divided by 1e5 Pa, a1..a5 by 1e7 Pa",
    "the ML average of d1 is printed 0.377; its experiments 0.279, 0.277, 0.276 average "
    "0.277, and Table 4.4's -0.97 % there matches neither (0.277 gives -0.7 %)",
    "the thesis's most sensitive measure: d5 (33 / 47 / 56 % at SL / ML / LL)",
]


def thesis_average(key: str, level: str) -> float | None:
    """The thesis's Table 4.3 average of ``key`` at ``level`` (None if it has none)."""
    row = THESIS_TABLE_4_3.get(key)
    return None if row is None or level not in row else float(row[level]["average"])
