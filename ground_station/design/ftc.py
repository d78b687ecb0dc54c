"""The fault-tolerant controller: one FOPID that covers every mode (thesis eq. 6.8).

Each synthetic-error mode j gets its own IFT design rho_j (with alpha_s = beta_j);
the FTC takes, parameter by parameter, the largest value over the modes:

    rho_FTC[i] = max_j rho_j[i]                                           (eq. 6.8)

The combination is a controller no experiment has run: the thesis proves it stable on
the healthy plant afterwards (appendix B) and is silent on what to do if it is not.
Our choice (:func:`select_ftc`): check the max-of-each on the healthy plant (on the
identified model *and* in a healthy step experiment); if it fails, back off along the
segment from it towards the mode design that holds the largest Ki (a controller that
ran in its own IFT experiments on the healthy plant, the synthetic error changing only
the loop's target), ``rho(t) = rho_ref + t (rho_max - rho_ref)``, to the largest t
that passes, found by bisection. t = 1 is the thesis's FTC.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["ftc_gains", "strongest_integral", "FtcSelection", "select_ftc"]


def ftc_gains(designs: Sequence[Sequence[float]]) -> list[float]:
    """Element-wise maximum of the per-mode gain vectors (eq. 6.8).

    Parameters
    ----------
    designs : sequence of [Kp, Ki, Kd, lambda, mu]

    Returns
    -------
    list of 5 floats
    """
    arr = np.asarray(designs, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 5 or arr.shape[0] == 0:
        raise ValueError(
            f"designs must be a non-empty list of [Kp, Ki, Kd, lambda, mu], got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError("designs contain NaN or Inf")
    return arr.max(axis=0).tolist()


def strongest_integral(designs: Sequence[Sequence[float]]) -> int:
    """Index of the design with the largest Ki (ties: the later one, larger e_syn)."""
    ki = np.asarray(designs, float)[:, 1]
    return int(len(ki) - 1 - np.argmax(ki[::-1]))


@dataclass
class FtcSelection:
    """The FTC chosen and how: t (1 = max-of-each), every check made."""

    rho: list[float]
    t: float
    rho_max: list[float]
    rho_ref: list[float]
    checks: list[dict[str, Any]] = field(default_factory=list)

    @property
    def backed_off(self) -> bool:
        return self.t < 1.0

    def as_dict(self) -> dict[str, Any]:
        return {"rho": self.rho, "t": self.t, "max_of_each": self.rho_max,
                "fallback": self.rho_ref, "backed_off": self.backed_off,
                "checks": self.checks}


def select_ftc(
    rho_max: Sequence[float],
    rho_ref: Sequence[float],
    healthy: Callable[[list[float]], dict[str, Any]],
    bisections: int = 4,
) -> FtcSelection:
    """The max-of-each if it passes ``healthy``, else the largest passing t (see above).

    Parameters
    ----------
    rho_max : eq. 6.8's FTC
    rho_ref : the fallback end of the segment (a mode design)
    healthy : callable
        ``healthy(rho)`` returns a dict with at least ``ok`` (bool) and the evidence.
    bisections : int
        Halvings of the interval once the max-of-each failed (t to 1/2**bisections).

    Returns
    -------
    FtcSelection
        If even ``rho_ref`` fails, t = 0 and its failed check is in ``checks``: the
        caller reports it (nothing on the segment is known stable then).
    """
    a, b = np.asarray(rho_ref, float), np.asarray(rho_max, float)
    checks: list[dict[str, Any]] = []

    def passes(t: float) -> bool:
        rho = (a + t * (b - a)).tolist()
        res = dict(healthy(rho))
        res.update(t=t, rho=rho)
        checks.append(res)
        return bool(res["ok"])

    if passes(1.0):
        return FtcSelection(b.tolist(), 1.0, b.tolist(), a.tolist(), checks)
    lo, hi = 0.0, 1.0
    if not passes(0.0):
        return FtcSelection(a.tolist(), 0.0, b.tolist(), a.tolist(), checks)
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        if passes(mid):
            lo = mid
        else:
            hi = mid
    return FtcSelection((a + lo * (b - a)).tolist(), lo, b.tolist(), a.tolist(), checks)
