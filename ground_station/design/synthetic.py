"""The synthetic-error campaign's analysis (thesis 6.1-6.2, Tables 6.1 and 6.2).

Each mode is one experiment on the variable-step reference (profile 4) with the
synthetic error ``e_syn`` percent (0 = the base mode, j = 1). The displacement error
``e_r = r_f - y`` of each is decomposed with db8 to level L (5):

* ``rms_d[m]``: RMS of detail ``d_m``; eq. 6.4 (Table 6.1), with the thesis's sign:

      delta_m^j = (RMS(d_m^1) - RMS(d_m^j)) / RMS(d_m^1) x 100

  (positive when the detail's RMS *fell* below the base mode's);
* the *sensitive level* m is chosen by the data: the thesis keeps the level that "has
  shown the best sensitivity to the change in the level of the synthetic error" while
  the others "did not exhibit any specific behavior". Our score of a level: its mean
  ``|delta|`` over the faulty modes times the magnitude of the rank (Spearman)
  correlation of ``delta`` with ``e_syn`` (1 for a change that grows steadily with
  the synthetic error); ties to the finer level;
* eq. 6.5 (Table 6.2): ``beta^j = [RMS(a_{m-1}^j) / RMS(a_{m-1}^1)]^2``, the
  approximation of the level before the sensitive one (a3 for d4; ``a_0`` is ``e_r``
  itself), squared: the ratio of the energies. Not defined for the base mode (None).

The RMS of ``a3`` is also reported (the JSON key ``rms_a3``) whatever m is.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import stats

from ground_station.wavelets import multilevel_rms

__all__ = ["THESIS_ESYN", "ModeAnalysis", "SyntheticAnalysis", "analyse_modes",
           "sensitivity_scores"]

#: thesis's synthetic-error levels, percent
THESIS_ESYN = (0.0, 5.0, 10.0, 20.0, 30.0, 40.0, 50.0, 65.0)


@dataclass
class ModeAnalysis:
    """One synthetic-error mode."""

    esyn: float
    rms_d: list[float]
    rms_a: list[float]
    delta: list[float]
    rms_e: float = 0.0
    beta: float | None = None

    def rms_a_level(self, level: int) -> float:
        """RMS of ``a_level`` (``a_0``: the error itself)."""
        return self.rms_e if level == 0 else self.rms_a[level - 1]

    def as_dict(self, a_level: int) -> dict[str, Any]:
        return {
            "esyn": self.esyn,
            "rms_d": self.rms_d,
            "delta": self.delta,
            "rms_a": self.rms_a,
            "rms_a3": self.rms_a[2] if len(self.rms_a) >= 3 else None,
            "rms_a_beta": self.rms_a_level(a_level),
            "beta": self.beta,
        }


@dataclass
class SyntheticAnalysis:
    """The whole campaign: modes in ``esyn`` order (base first)."""

    modes: list[ModeAnalysis]
    sensitive_level: int
    beta_level: int
    scores: list[float] = field(default_factory=list)
    wavelet: str = "db8"
    level: int = 5

    def as_list(self) -> list[dict[str, Any]]:
        return [m.as_dict(self.beta_level) for m in self.modes]

    def betas(self) -> dict[float, float]:
        """beta of each faulty mode, by e_syn (the base mode has none)."""
        return {m.esyn: m.beta for m in self.modes if m.beta is not None}


def analyse_modes(
    esyn: Sequence[float],
    errors: Sequence[np.ndarray],
    wavelet: str = "db8",
    level: int = 5,
) -> SyntheticAnalysis:
    """Wavelet analysis of the displacement error of each mode.

    Parameters
    ----------
    esyn : sequence of float
        Synthetic error of each mode (percent); exactly one must be 0 (the base).
    errors : sequence of ndarray
        ``e_r`` of each mode's record (m), same length.
    wavelet, level : str, int
        Decomposition (thesis: db8, 5).

    Returns
    -------
    SyntheticAnalysis
    """
    esyn = [float(e) for e in esyn]
    if len(esyn) != len(errors):
        raise ValueError(f"{len(esyn)} e_syn levels but {len(errors)} records")
    if esyn.count(0.0) != 1:
        raise ValueError(f"exactly one mode must be the base (e_syn = 0), got levels {esyn}")
    if len(esyn) < 2:
        raise ValueError("at least one synthetic-error mode besides the base is needed")
    if level < 1:
        raise ValueError(f"level must be >= 1, got {level}")
    order = np.argsort(esyn)
    errs = [np.asarray(errors[i], float) for i in order]
    rms = [multilevel_rms(e, wavelet, level) for e in errs]
    base_d, _ = rms[0]
    modes = [
        ModeAnalysis(
            esyn=esyn[i],
            rms_d=d.tolist(),
            rms_a=a.tolist(),
            delta=(100.0 * (base_d - d) / base_d).tolist(),  # eq. 6.4's sign
            rms_e=float(np.sqrt(np.mean(e**2))),
        )
        for i, e, (d, a) in zip(order, errs, rms, strict=True)
    ]
    scores = sensitivity_scores([m.esyn for m in modes[1:]],
                                np.array([m.delta for m in modes[1:]]))
    sensitive = int(np.argmax(scores)) + 1
    beta_level = sensitive - 1
    base = modes[0].rms_a_level(beta_level)
    for m in modes[1:]:
        m.beta = float((m.rms_a_level(beta_level) / base) ** 2)  # eq. 6.5
    return SyntheticAnalysis(modes, sensitive, beta_level, scores.tolist(), wavelet, level)


def sensitivity_scores(esyn: Sequence[float], deltas: np.ndarray) -> np.ndarray:
    """Score of each detail level: mean ``|delta|`` x ``|rank correlation with e_syn|``.

    Parameters
    ----------
    esyn : sequence of float
        Synthetic error of the faulty modes.
    deltas : ndarray, shape (modes, levels)
        eq. 6.4 of each mode and level.

    Returns
    -------
    ndarray, shape (levels,)
        With fewer than three faulty modes a rank correlation says nothing: the mean
        ``|delta|`` alone.
    """
    deltas = np.atleast_2d(np.asarray(deltas, float))
    size = np.mean(np.abs(deltas), axis=0)
    if len(esyn) < 3:
        return size
    trend = np.array([abs(stats.spearmanr(esyn, deltas[:, j]).statistic)
                      if np.ptp(deltas[:, j]) > 0 else 0.0 for j in range(deltas.shape[1])])
    return size * np.nan_to_num(trend)
