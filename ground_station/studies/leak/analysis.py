"""The sensitivity study's pure maths over records.

Leakage flow, per-run features, level means and the sensitive detail level.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_sim.leak_monitor import window_rms
from ground_station.errors import GcsError
from ground_station.studies.leak.config import AREA_M2, N_DETAIL, RunSpec, StudyConfig
from ground_station.wavelets import multilevel_rms, percent_change

__all__ = [
    "LevelSummary",
    "RunFeatures",
    "choose_sensitive_level",
    "ki_guess",
    "measured_leak_lpm",
    "onboard_windows",
    "run_features",
    "summarize_levels",
]


def ki_guess(q_lpm: float, amplitude: float, spring_k: float, area: float = AREA_M2) -> float:
    """First guess of K_i for a flow ``q_lpm`` at the step's holding pressure drop.

    ``dp = spring_k * amplitude / area`` (the chambers hold the spring); the
    piston-seal flow is ``K_i sqrt(dp)``, so ``K_i = Q / sqrt(dp)``.
    """
    if q_lpm < 0 or not math.isfinite(q_lpm):
        raise GcsError(f"leakage flow must be finite and >= 0 L/min, got {q_lpm}")
    dp = spring_k * abs(amplitude) / area
    if dp <= 0:
        raise GcsError(
            f"no holding pressure drop (spring {spring_k} N/m, amplitude {amplitude} m): "
            "cannot set a leakage flow"
        )
    return q_lpm / 60e3 / math.sqrt(dp)


def _columns(record: Any, names: Sequence[str]) -> dict[str, np.ndarray]:
    cols = getattr(record, "columns", None)
    if not isinstance(cols, dict):
        raise GcsError(f"expected a record with a columns dict, got {type(record).__name__}")
    missing = [n for n in names if n not in cols]
    if missing:
        raise GcsError(f"record {getattr(record, 'id', '?')} lacks columns {missing}")
    return {n: np.asarray(cols[n], dtype=float) for n in names}


def measured_leak_lpm(record: Any, t_from: float = 0.0) -> float:
    """Mean |Q_leak| (L/min) from ``t_from`` on, where the reference holds still.

    Samples where the prefiltered reference moves are left out, so the figure
    is the flow at the holding pressure drop (what the thesis tabulates).
    """
    c = _columns(record, ("t", "r_f", "Q_leak"))
    moving = np.abs(np.gradient(c["r_f"], c["t"])) > 1e-4 if c["t"].size > 1 else np.zeros(1, bool)
    sel = (c["t"] >= t_from) & ~moving
    if not np.any(sel):
        sel = c["t"] >= t_from
    if not np.any(sel):
        return 0.0
    return float(np.mean(np.abs(c["Q_leak"][sel])))


@dataclass
class RunFeatures:
    """What the study keeps of one run."""

    spec: RunSpec
    record_id: int
    sysid: int
    n_samples: int
    rms_d: np.ndarray  # d1..d5 of e_r over the record, m
    leak_lpm: float  # measured, L/min
    win_end_s: np.ndarray  # end time of each on-board window, s
    win_rms: np.ndarray  # on-board d_level RMS per window, m


def run_features(record: Any, spec: RunSpec, cfg: StudyConfig, sysid: int = 0) -> RunFeatures:
    """RMS of d1..d5, measured leakage and replayed on-board windows of one record."""
    c = _columns(record, ("t", "e_r"))
    e = c["e_r"]
    if not np.all(np.isfinite(e)):
        raise GcsError(f"record {getattr(record, 'id', '?')}: e_r holds NaN or Inf")
    rms_d, _ = multilevel_rms(e, "db8", N_DETAIL)
    ticks, wins = onboard_windows(record, cfg)
    if ticks is None:
        ticks, wins = window_rms(e, cfg.monitor_level, cfg.window, cfg.hop)
    t0 = float(c["t"][0]) if c["t"].size else 0.0
    dt = float(np.median(np.diff(c["t"]))) if c["t"].size > 1 else 1e-3
    return RunFeatures(
        spec=spec,
        record_id=int(getattr(record, "id", 0)),
        sysid=int(sysid),
        n_samples=int(e.size),
        rms_d=rms_d,
        leak_lpm=measured_leak_lpm(record, spec.leak_t0 + 0.5 if spec.leak_ki > 0 else 0.0),
        win_end_s=t0 + (ticks + 1) * dt,
        win_rms=wins,
    )


def onboard_windows(record: Any, cfg: StudyConfig) -> tuple[Any, Any]:
    """The firmware's own window values from the record's metadata, if it has them.

    fwsim stores the monitor's closing ticks and d4 values in ``meta["monitor"]``;
    they are used when their spacing is the study's window (the study sets
    LKM_WIN / LKM_LEVEL on the vehicle). Otherwise ``(None, None)``: the caller
    replays the same kernel on ``e_r``, which gives the same numbers.
    """
    mon = getattr(record, "meta", {}).get("monitor") if hasattr(record, "meta") else None
    if not isinstance(mon, dict) or cfg.hop != 0:
        return None, None
    ticks = np.asarray(mon.get("ticks", []), dtype=np.int64)
    d4 = np.asarray(mon.get("d4", []), dtype=float)
    if ticks.size == 0 or ticks.size != d4.size:
        return None, None
    if not np.array_equal(ticks, cfg.window - 1 + cfg.window * np.arange(ticks.size)):
        return None, None
    return ticks, d4


@dataclass
class LevelSummary:
    """One leakage level of one profile: thesis Tables 4.5-4.8 rows."""

    profile: int
    target_lpm: float
    leak_lpm: float  # mean measured over the runs
    runs: int
    rms_d: np.ndarray  # mean over runs, d1..d5
    rms_d_std: np.ndarray
    delta: np.ndarray  # % against the healthy level of the same profile


def summarize_levels(features: Sequence[RunFeatures], cfg: StudyConfig) -> list[LevelSummary]:
    """Average the sensitivity runs per (profile, level); changes against healthy."""
    out: list[LevelSummary] = []
    for profile in cfg.profiles:
        rows = []
        for li, target in enumerate(cfg.levels_lpm):
            fs = [
                f
                for f in features
                if f.spec.kind == "sensitivity" and f.spec.profile == profile
                and f.spec.level_index == li
            ]
            if not fs:
                raise GcsError(f"no sensitivity run for profile {profile} at {target} L/min")
            m = np.stack([f.rms_d for f in fs])
            rows.append((target, float(np.mean([f.leak_lpm for f in fs])), len(fs), m))
        healthy = rows[0][3].mean(axis=0)
        for target, q, n, m in rows:
            mean = m.mean(axis=0)
            out.append(
                LevelSummary(
                    profile=profile,
                    target_lpm=target,
                    leak_lpm=q,
                    runs=n,
                    rms_d=mean,
                    rms_d_std=m.std(axis=0, ddof=1) if n > 1 else np.zeros_like(mean),
                    delta=percent_change(mean, healthy),
                )
            )
    return out


def choose_sensitive_level(levels: Sequence[LevelSummary]) -> dict[str, Any]:
    """Pick the detail level most sensitive to leakage, from the data.

    For every detail j (1..5) and profile, the change against healthy over
    the leaky levels in increasing leakage must be monotonic (all of one sign,
    growing in magnitude) to qualify. The chosen level is the qualifying one
    whose smallest |change| at the largest leakage over the profiles is the
    largest: a monitor has to see the leak on every excitation, so a level
    that changes a lot on one profile and hardly on another loses to one that
    changes clearly on both (with one profile this is simply the largest
    change). Without any qualifying level the same rule runs over all levels
    and ``monotonic`` says so.

    Returns
    -------
    dict
        ``level`` (1..5), ``monotonic`` (per level), ``score`` (smallest |delta|
        at the largest leakage over profiles, per level), ``mean_score`` (its
        mean over profiles), ``sign`` of the mean change at ``level``.
    """
    profiles = sorted({lv.profile for lv in levels})
    mono = np.ones(N_DETAIL, dtype=bool)
    last = []
    for p in profiles:
        rows = sorted((lv for lv in levels if lv.profile == p), key=lambda lv: lv.target_lpm)
        d = np.stack([lv.delta for lv in rows[1:]])  # leaky levels x details
        for j in range(N_DETAIL):
            col = d[:, j]
            same_sign = np.all(col > 0) or np.all(col < 0)
            growing = np.all(np.diff(np.abs(col)) > 0)
            mono[j] &= bool(same_sign and growing)
        last.append(d[-1])
    last_delta = np.stack(last)  # profiles x details, change at the largest leakage
    score = np.min(np.abs(last_delta), axis=0)
    candidates = np.flatnonzero(mono)
    pool = candidates if candidates.size else np.arange(N_DETAIL)
    j = int(pool[np.argmax(score[pool])])
    return {
        "level": j + 1,
        "monotonic": [bool(v) for v in mono],
        "score": [float(v) for v in score],
        "mean_score": [float(v) for v in np.mean(np.abs(last_delta), axis=0)],
        "sign": int(np.sign(np.mean(last_delta[:, j]))),
    }
