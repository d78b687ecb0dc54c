"""The ``gcs analyze --study --json`` object (Tables 4.2-4.4 beside the thesis's)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ground_station.analysis.pipeline import MEASURES
from ground_station.studies.multiscale.analysis import StudyResult
from ground_station.studies.multiscale.config import THESIS_LEVELS_LPM, THESIS_TABLE_VALUES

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
        levels.append(entry)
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
        "table_4_3": {"header": header, "rows": rows},
        "table_4_4": {"levels": [lv.name for lv in res.levels], "percent_change": res.table_pct},
        "thesis": {
            "levels_lpm": list(THESIS_LEVELS_LPM),
            "table_4_3": THESIS_TABLE_VALUES,
            "table_4_4": THESIS_TABLE_VALUES,
            "note": "the thesis's values of Tables 4.3 and 4.4 are not available here",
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
            }
            for r in res.runs
        ],
    }
