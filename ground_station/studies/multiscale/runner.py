"""The study over the link: calibrate the leakage, run every level, analyse P1."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ground_station.analysis._common import AnalysisError
from ground_station.analysis.pipeline import analyze_series
from ground_station.studies.multiscale.analysis import (
    RunResult,
    StudyResult,
    calibrate_ki,
    mean_leak_lpm,
    most_sensitive,
    percent_table,
    summarize,
)
from ground_station.studies.multiscale.config import StudyConfig

__all__ = ["analyze_record", "run_study"]


Progress = Callable[[str, float], None]


def _run_one(vehicle: Any, cfg: StudyConfig, seed: int, ki: float, on_progress: Any) -> Any:
    rid = vehicle.run_experiment(
        cfg.profile, cfg.amplitude, cfg.duration, esyn_pct=0.0, seed=seed, leak_ki=ki,
        progress=on_progress,
    )
    return rid, vehicle.fetch_record(rid)


def analyze_record(record: Any, cfg: StudyConfig) -> tuple[Any, float]:
    """Analyse ``cfg.column`` of a record after ``cfg.t_skip``; also its mean leakage."""
    cols = record.columns
    if cfg.column not in cols:
        raise AnalysisError(
            f"record {getattr(record, 'id', '?')} has no column {cfg.column!r}; "
            f"columns present: {list(cols)}"
        )
    t = np.asarray(cols["t"], dtype=float)
    x = np.asarray(cols[cfg.column], dtype=float)[t >= cfg.t_skip]
    fs = 1.0 / float(np.median(np.diff(t))) if t.size > 1 else 1000.0
    return analyze_series(x, fs, cfg.options), mean_leak_lpm(cols, cfg.t_skip)


def run_study(vehicle: Any, cfg: StudyConfig, progress: Progress | None = None) -> StudyResult:
    """Calibrate the leakage, run every level ``repeats`` times and analyse P1.

    Parameters
    ----------
    vehicle
        A :class:`ground_station.link.Vehicle` (``run_experiment``, ``fetch_record``).
    cfg
        Study settings.
    progress
        Called with (text, fraction of the study done).
    """
    from ground_station.studies.leak import ki_guess

    say = progress or (lambda text, frac: None)
    total = 2 + len(cfg.levels_lpm) * cfg.repeats
    guesses = [ki_guess(q, cfg.amplitude, cfg.spring_k) for q in cfg.levels_lpm]
    cal_ki = [guesses[0], guesses[-1]]
    cal_q = []
    for i, k in enumerate(cal_ki):
        _, cal = _run_one(vehicle, cfg, cfg.seed0, k,
                          lambda f, i=i: say("calibrating leakage flow", (i + f) / total))
        cal_q.append(mean_leak_lpm(cal.columns, cfg.t_skip))
    ki, exponent = calibrate_ki(cfg.levels_lpm, cal_ki, cal_q)
    calibration = {"ki_runs": cal_ki, "lpm_measured": cal_q, "exponent": exponent}
    runs: list[RunResult] = []
    examples: dict[str, Any] = {}
    done = 2
    for li, name in enumerate(cfg.names):
        for r in range(cfg.repeats):
            seed = cfg.seed0 + r
            text = f"{name} {cfg.levels_lpm[li]:.2f} L/min seed {seed}"
            rid, rec = _run_one(vehicle, cfg, seed, ki[li],
                                lambda f, d=done, t=text: say(t, (d + f) / total))
            res, leak = analyze_record(rec, cfg)
            examples.setdefault(name, res)
            nan5 = [float("nan")] * cfg.options.level
            runs.append(RunResult(li, seed, ki[li], leak, res.measures(),
                                  [float(v) for v in res.wavelet.rms_d] if res.wavelet else nan5,
                                  [float(v) for v in res.wavelet.rms_a] if res.wavelet else nan5,
                                  dict(res.seconds), int(rid),
                                  res.to_json()["fundamental"],
                                  float(res.theiler) if res.theiler is not None
                                  else float("nan"), dict(res.errors)))
            done += 1
            say(text, done / total)
    levels = summarize(runs, cfg)
    table = percent_table(levels)
    return StudyResult(cfg, calibration, runs, levels, table, most_sensitive(table), examples)
