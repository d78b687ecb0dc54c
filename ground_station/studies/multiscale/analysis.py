"""The multiscale study's pure maths.

Per-run results, level means, percent changes, the most sensitive measure.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ground_station.analysis._common import AnalysisError
from ground_station.analysis.pipeline import MEASURES
from ground_station.studies.multiscale.config import StudyConfig
from ground_station.wavelets import percent_change

__all__ = [
    "LevelSummary",
    "RunResult",
    "StudyResult",
    "calibrate_ki",
    "fundamental_summary",
    "mean_leak_lpm",
    "most_sensitive",
    "percent_table",
    "summarize",
]


@dataclass
class RunResult:
    """One run: its level, seed, measured leakage and the analysis figures."""

    level: int
    seed: int
    ki: float
    leak_lpm: float
    measures: dict[str, float]
    rms_d: list[float]
    rms_a: list[float]
    seconds: dict[str, float]
    record_id: int = 0
    #: the fundamental tests of this run (``AnalysisResult.to_json()["fundamental"]``)
    fundamental: dict[str, Any] = field(default_factory=dict)
    #: Theiler window used by D2, K2 and lambda1 (samples; NaN if not computed)
    theiler: float = float("nan")
    #: why a measure was left out of this run (``AnalysisResult.errors``)
    errors: dict[str, str] = field(default_factory=dict)


@dataclass
class LevelSummary:
    """Means over one level's runs.

    A measure's mean is given only when every run of the level has it (NaN
    otherwise: a mean over the runs where it happened to converge would compare
    different things); ``computed`` counts the runs that have it and
    ``left_out`` keeps the first reason one was left out.
    """

    name: str
    target_lpm: float
    leak_lpm: float
    ki: float
    runs: int
    measures: dict[str, float]
    rms_d: list[float]
    rms_a: list[float]
    seconds: dict[str, float]
    fundamental: dict[str, float | None] = field(default_factory=dict)
    theiler: float = float("nan")
    computed: dict[str, int] = field(default_factory=dict)
    left_out: dict[str, str] = field(default_factory=dict)


def fundamental_summary(runs: Sequence[RunResult]) -> dict[str, float | None]:
    """Share of runs passing each fundamental test, and mean f_h / box dimension.

    Runs where a test could not be computed are left out of its share (None: in none).
    """
    f = [r.fundamental for r in runs if r.fundamental]

    def over(test: str, key: str, how: Callable[[list[float]], Any] = np.mean) -> float | None:
        vals = [float(x[test][key] if key != "band" else x[test][key] == "broadband")
                for x in f if x.get(test) is not None]
        return float(how(vals)) if vals else None

    return {
        "stationary": over("stationarity", "stationary"),
        "nyquist_ok": over("sampling", "nyquist_ok"),
        "broadband": over("sampling", "band"),
        "f_h_hz": over("sampling", "f_h_hz"),
        "fractal": over("fractality", "fractal"),
        "hurst": over("fractality", "hurst"),
        "box_dimension": over("tsonis", "box_dimension"),
        "tsonis_n_min": over("tsonis", "n_min", np.max),
        "tsonis_sufficient": over("tsonis", "sufficient"),
    }


def mean_leak_lpm(columns: dict[str, np.ndarray], t_skip: float = 0.0) -> float:
    """Mean ``|Q_leak|`` (L/min) over the run after ``t_skip`` seconds."""
    if "Q_leak" not in columns or "t" not in columns:
        raise AnalysisError(f"record lacks t or Q_leak; columns present: {sorted(columns)}")
    t = np.asarray(columns["t"], dtype=float)
    q = np.asarray(columns["Q_leak"], dtype=float)
    sel = t >= t_skip
    if not sel.any():
        raise AnalysisError(f"record ends at t = {t.max() if t.size else 0} s, before {t_skip} s")
    return float(np.mean(np.abs(q[sel])))


def calibrate_ki(
    targets_lpm: Sequence[float], ki_runs: Sequence[float], q_runs: Sequence[float]
) -> tuple[list[float], float]:
    """K_i giving each target flow, from calibration runs ``(ki_runs, q_runs)``.

    Two or more runs fit ``ln Q = p ln K_i + ln c`` by least squares; one run
    assumes ``p = 1``. Returns the K_i per target and the exponent ``p``.
    """
    k = np.asarray(ki_runs, dtype=float)
    q = np.asarray(q_runs, dtype=float)
    if k.size == 0 or k.size != q.size or np.any(k <= 0) or np.any(~(q > 0)):
        raise AnalysisError(
            f"calibration needs runs with K_i > 0 and measured flow > 0, got K_i {k.tolist()} "
            f"and flow {q.tolist()} L/min"
        )
    if k.size == 1 or np.ptp(np.log(k)) == 0:
        p, lnc = 1.0, float(np.mean(np.log(q) - np.log(k)))
    else:
        p, lnc = (float(v) for v in np.polyfit(np.log(k), np.log(q), 1))
    if not p > 0:
        raise AnalysisError(
            f"measured leakage does not grow with K_i (exponent {p:.3g}): flows {q.tolist()} "
            f"L/min at K_i {k.tolist()}"
        )
    return [float(np.exp((np.log(t) - lnc) / p)) for t in targets_lpm], p


def summarize(runs: Sequence[RunResult], cfg: StudyConfig) -> list[LevelSummary]:
    """Mean of every figure over the runs of each level."""
    out = []
    for li, (name, target) in enumerate(zip(cfg.names, cfg.levels_lpm, strict=True)):
        mine = [r for r in runs if r.level == li]
        if not mine:
            raise AnalysisError(f"level {name} has no runs")
        out.append(
            LevelSummary(
                name=name,
                target_lpm=float(target),
                leak_lpm=float(np.mean([r.leak_lpm for r in mine])),
                ki=float(mine[0].ki),
                runs=len(mine),
                measures={k: _all_or_nan([r.measures[k] for r in mine]) for k in MEASURES},
                rms_d=[float(v) for v in np.mean([r.rms_d for r in mine], axis=0)],
                rms_a=[float(v) for v in np.mean([r.rms_a for r in mine], axis=0)],
                seconds={
                    k: float(np.mean([r.seconds[k] for r in mine])) for k in mine[0].seconds
                },
                fundamental=fundamental_summary(mine),
                theiler=float(np.mean([r.theiler for r in mine])),
                computed={k: int(sum(np.isfinite(r.measures[k]) for r in mine))
                          for k in MEASURES},
                left_out={k: next(r.errors[k] for r in mine if k in r.errors)
                          for k in MEASURES if any(k in r.errors for r in mine)},
            )
        )
    return out


def _all_or_nan(values: Sequence[float]) -> float:
    """Mean of ``values`` when all are finite, else NaN."""
    v = np.asarray(values, dtype=float)
    return float(np.mean(v)) if np.all(np.isfinite(v)) else float("nan")


def _series(levels: Sequence[LevelSummary]) -> dict[str, np.ndarray]:
    """Every compared figure as an array over the levels."""
    s = {k: np.array([lv.measures[k] for lv in levels]) for k in MEASURES}
    n = len(levels[0].rms_d)
    for j in range(n):
        s[f"rms_d{j + 1}"] = np.array([lv.rms_d[j] for lv in levels])
        s[f"rms_a{j + 1}"] = np.array([lv.rms_a[j] for lv in levels])
    return s


def percent_table(levels: Sequence[LevelSummary]) -> dict[str, list[float | None]]:
    """Table 4.4: percent change of each figure against the first (healthy) level."""
    out: dict[str, list[float | None]] = {}
    for key, values in _series(levels).items():
        if values[0] == 0 or not np.isfinite(values[0]):
            out[key] = [None] * len(values)  # no healthy baseline to compare with
            continue
        out[key] = [float(v) for v in percent_change(values, values[0])]
    return out


#: the embedding choices change with the signal too, but they are not measures of it
CHOICES = ("lag", "embedding_dim")


def most_sensitive(table: dict[str, list[float | None]]) -> dict[str, Any]:
    """The measure with the largest |change| at the largest leakage, monotone ones first.

    The lag and the embedding dimension (:data:`CHOICES`) are not ranked: they are
    how the measures were taken, not measures the thesis compares.
    """
    scored = []
    for key, pct in table.items():
        if key in CHOICES or any(p is None or not np.isfinite(p) for p in pct):
            continue
        d = np.diff(np.asarray(pct, dtype=float))
        monotone = bool(np.all(d > 0) or np.all(d < 0))
        scored.append((monotone, abs(pct[-1]), key))
    if not scored:
        return {"measure": None, "change_pct": None, "monotone": False, "ranking": []}
    scored.sort(key=lambda s: (s[0], s[1]), reverse=True)
    best = scored[0]
    return {
        "measure": best[2],
        "change_pct": float(table[best[2]][-1]),
        "monotone": best[0],
        "ranking": [
            {"measure": k, "abs_change_pct": float(a), "monotone": m} for m, a, k in scored
        ],
    }


@dataclass
class StudyResult:
    """A finished study."""

    config: StudyConfig
    calibration: dict[str, float]
    runs: list[RunResult]
    levels: list[LevelSummary]
    table_pct: dict[str, list[float | None]]
    sensitive: dict[str, Any]
    #: the full analysis of the first run of each level, by level name (report figures)
    examples: dict[str, Any] = field(default_factory=dict)
