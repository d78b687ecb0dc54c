"""Controller settings as the firmware's parameters: the one mapping the ground station uses.

A FOPID ``rho = [Kp, Ki, Kd, lambda, mu]`` becomes ``FOPID_KP..FOPID_MU``; a prefilter
``k prod(s+z) / prod(s+p)`` becomes ``PF_ENABLE, PF_K, PF_NZ, PF_Z1..4, PF_NP, PF_P1..4``
(docs/contract.md). The design, the studies and the monitor all ask this module.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["GAIN_PARAMS", "gain_params", "prefilter_params"]

#: FOPID gain parameters, in the order of rho = [Kp, Ki, Kd, lambda, mu]
GAIN_PARAMS = ("FOPID_KP", "FOPID_KI", "FOPID_KD", "FOPID_LAM", "FOPID_MU")


def gain_params(rho: Sequence[float]) -> dict[str, float]:
    """FOPID_* parameters of ``rho = [Kp, Ki, Kd, lambda, mu]``."""
    return {n: float(g) for n, g in zip(GAIN_PARAMS, rho, strict=True)}


def prefilter_params(pf: tuple[float, Sequence[float], Sequence[float]] | None) -> dict[str, float]:
    """PF_* parameters for a prefilter ``k prod(s+z) / prod(s+p)`` (None disables it).

    ``zeros`` and ``poles`` are given as the positive numbers ``z`` of ``(s + z)``,
    as the firmware's parameters are.
    """
    out: dict[str, float] = {"PF_ENABLE": 0.0}
    if pf is None:
        return out
    k, zeros, poles = pf
    if len(zeros) > 4 or len(poles) > 4:
        raise ValueError(
            f"prefilter has at most 4 zeros and 4 poles, got {len(zeros)}/{len(poles)}"
        )
    out.update(PF_ENABLE=1.0, PF_K=float(k), PF_NZ=float(len(zeros)), PF_NP=float(len(poles)))
    for i in range(4):
        out[f"PF_Z{i + 1}"] = float(zeros[i]) if i < len(zeros) else 0.0
        out[f"PF_P{i + 1}"] = float(poles[i]) if i < len(poles) else 0.0
    return out
