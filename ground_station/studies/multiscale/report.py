"""The ``gcs analyze --study --json`` object (Tables 4.2-4.4 beside the thesis's).

The thesis's figures (:mod:`.thesis`) sit beside ours: per level its Table 4.3
average, and for Table 4.4 its ``delta = (H - F) / H * 100`` beside ours in the
same convention (``delta`` below; ``percent_change`` keeps the opposite sign of
:func:`ground_station.wavelets.percent_change`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ground_station.analysis.pipeline import MEASURES
from ground_station.studies.multiscale.analysis import StudyResult
from ground_station.studies.multiscale.config import THESIS_LEVELS_LPM
from ground_station.studies.multiscale.thesis_tables import (
    THESIS_NOTES,
    THESIS_TABLE_4_3,
    THESIS_TABLE_4_4,
    thesis_average,
)

#: the figures compared with the thesis (Table 4.3 rows)
COMPARED = ("Dc", "Dsigma", "lambda1", "K2_mean", *[f"rms_d{i}" for i in range(1, 6)],
            *[f"rms_a{i}" for i in range(1, 6)])


def _value(lv: Any, key: str) -> float:
    if key.startswith("rms_"):
        return float((lv.rms_d if key[4] == "d" else lv.rms_a)[int(key[5:]) - 1])
    return float(lv.measures[key])


def _none(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None

__all__ = ["study_json"]


def study_json(res: StudyResult) -> dict[str, Any]:
    """The ``gcs analyze --study --json`` object."""
    levels = []
    for lv, thesis in zip(res.levels, res.config.levels_lpm, strict=True):
        entry: dict[str, Any] = {
            "name": lv.name,
            "target_lpm": lv.target_lpm,
            "thesis_lpm": thesis,
            "leak_lpm": lv.leak_lpm,
            "ki": lv.ki,
            "runs": lv.runs,
        }
        entry.update(lv.measures)
        entry["lag"] = lv.measures["lag"]
        entry["rms_d"] = lv.rms_d
        entry["rms_a"] = lv.rms_a
        entry["seconds"] = lv.seconds
        entry["fundamental"] = lv.fundamental
        entry["computed"] = lv.computed
        entry["left_out"] = lv.left_out
        entry["thesis"] = {k: thesis_average(k, lv.name) for k in COMPARED}
        levels.append(entry)
    names = [lv.name for lv in res.levels]
    beside = {
        key: {"ours": [_none(_value(lv, key)) for lv in res.levels],
              "thesis": [thesis_average(key, n) for n in names]}
        for key in COMPARED
    }
    delta = {key: [None if v is None else -v for v in res.table_pct.get(key, [])]
             for key in COMPARED}
    header = ["level", "target L/min", "measured L/min", *MEASURES, "rms_d4"]
    rows = [
        [lv.name, lv.target_lpm, lv.leak_lpm, *[lv.measures[k] for k in MEASURES], lv.rms_d[3]]
        for lv in res.levels
    ]
    return {
        "column": res.config.column,
        "profile": res.config.profile,
        "amplitude_m": res.config.amplitude,
        "duration_s": res.config.duration,
        "repeats": res.config.repeats,
        "calibration": res.calibration,
        "levels": levels,
        "table_4_2": {
            "header": ["level", "lag (samples)", "embedding dimension", "theiler (samples)"],
            "rows": [[lv.name, lv.measures["lag"], lv.measures["embedding_dim"],
                      lv.theiler] for lv in res.levels],
        },
        "table_4_3": {"header": header, "rows": rows, "beside_thesis": beside},
        "table_4_4": {
            "levels": names,
            "percent_change": res.table_pct,
            "delta": delta,
            "delta_thesis": {k: [0.0, *v] for k, v in THESIS_TABLE_4_4.items()},
            "convention": "percent_change = 100 (F - H) / H; delta = -percent_change = "
                          "100 (H - F) / H, the thesis's eq. 4.33",
        },
        "thesis": {
            "levels_lpm": list(THESIS_LEVELS_LPM),
            "table_4_3": THESIS_TABLE_4_3,
            "table_4_4": THESIS_TABLE_4_4,
            "notes": THESIS_NOTES,
        },
        "most_sensitive": res.sensitive,
        "seconds_mean": {
            k: float(np.mean([lv.seconds[k] for lv in res.levels])) for k in res.levels[0].seconds
        },
        "runs": [
            {
                "level": res.config.names[r.level],
                "seed": r.seed,
                "record_id": r.record_id,
                "leak_lpm": r.leak_lpm,
                **r.measures,
                "rms_d": r.rms_d,
                "rms_a": r.rms_a,
                "errors": r.errors,
            }
            for r in res.runs
        ],
    }
