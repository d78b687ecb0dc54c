"""Controllers and the prefilter behind one interface: continuous design -> Realization.

Every controller maps the error the controller sees, ``e_c`` (um, Q32), to the
valve command (V, Q40); the prefilter maps the reference ``r`` (um, Q32) to
``r_f`` (um, Q32). Gains are given in SI (V/m), as in the thesis. Each
controller is a parallel sum of branches so that the integral action sits in
its own branch, the one held by the anti-windup (see fixedpoint.py):

=======  ==================================================  ==================
mode     C(s)                                                branches (integ.)
=======  ==================================================  ==================
0 FOPID  Kp + Ki s^-lam + Kd s^mu (Oustaloup, M', wb, wh)    Kp | Ki s^-lam (I)
                                                             | Kd s^mu
1 QFT    3.21e7 (s+4.7)(s+42) / (s (s+29)(s^2+225s+250^2))   k0/s (I) | rest
         (thesis eq. 4.1)
2 PID    Kp + Ki/s + Kd s/(tau s + 1)                        Kp | Ki/s (I) | D
3 open   u = r, volts (the reference array read as volts)    gain 1 V per "m"
=======  ==================================================  ==================

The PID baseline (thesis ch. 5 compares FOPID, QFT and PID) is tuned for the
nominal plant by :func:`tune_pid`: on the linear model
``P(s) = Kq / (s (s^2/wv^2 + 2 zv s/wv + 1))`` (valve-controlled cylinder,
``Kq`` the no-load velocity gain from the default plant configuration), its
crossover is put at the thesis FOPID's crossover on the same model, with the
integral corner a factor 5 below and the derivative corner a factor 5 above
(``Ki = Kp wc/5``, ``Kd = Kp/(5 wc)``) and the derivative filtered at
``10 wc``; ``Kp`` is then solved so ``|L(j wc)| = 1``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from shared import thesis
from shared.fractional import fopid_branches, fopid_freqresp, zpk_freqresp

from .discretize import tustin_sections
from .fixedpoint import POS_FRAC, VOLT_FRAC, Realization, build_realization

__all__ = [
    "MODE_FOPID",
    "MODE_QFT",
    "MODE_PID",
    "MODE_OPEN",
    "MODES",
    "FOPID_THESIS",
    "FTC_THESIS",
    "QFT_ZPK",
    "PREFILTER_THESIS",
    "PREFILTER_QFT",
    "build_controller",
    "build_prefilter",
    "controller_freqresp",
    "nominal_plant_freqresp",
    "tune_pid",
    "pid_gains_nominal",
]

MODE_FOPID, MODE_QFT, MODE_PID, MODE_OPEN = 0, 1, 2, 3
MODES = {MODE_FOPID: "fopid", MODE_QFT: "qft", MODE_PID: "pid", MODE_OPEN: "open"}

#: Thesis eq. 5.54, the IFT base design [Kp, Ki, Kd, lam, mu] (shared.thesis).
FOPID_THESIS = thesis.FOPID_BASE
#: Thesis eq. 6.8, the fault-tolerant controller.
FTC_THESIS = thesis.FTC
#: Thesis eq. 4.1: the QFT controller (zeros, poles, gain), roots in rad/s.
_QFT_K, _QFT_Z, _QFT_P, ((_QFT_B, _QFT_C),) = thesis.QFT_CONTROLLER
_QFT_WD = np.sqrt(_QFT_C - (_QFT_B / 2) ** 2)
QFT_ZPK = (
    np.array([0.0 - z for z in _QFT_Z]),
    np.array([*(0.0 - p for p in _QFT_P), -_QFT_B / 2 + 1j * _QFT_WD, -_QFT_B / 2 - 1j * _QFT_WD]),
    _QFT_K,
)
#: Thesis eq. 6.18: prefilter 2.4 (s+25) / ((s+5)(s+12)), as (k, zeros, poles).
PREFILTER_THESIS = thesis.PREFILTER_FTC
#: Thesis eq. 4.2: the QFT design's prefilter 23 (s+13) / ((s+7.5)(s+40)).
PREFILTER_QFT = thesis.PREFILTER_QFT

_UM = 1e-6  # m per um: V/m gains -> V/um on the integer input format
_IN = 2.0**POS_FRAC  # LSB per um
_OUT = 2.0**VOLT_FRAC  # LSB per V
_EMPTY = np.zeros((0, 6))


def _split_integrator(zeros, poles, gain) -> tuple[float, tuple]:
    """``C = k0/s + R(s)`` for a zpk with one pole at 0; returns ``k0`` and R's zpk."""
    zeros = np.asarray(zeros, dtype=np.complex128)
    poles = np.asarray(poles, dtype=np.complex128)
    at0 = np.abs(poles) < 1e-12
    if at0.sum() != 1:
        raise ValueError(f"expected exactly one pole at s = 0, got poles {poles!r}")
    rest = poles[~at0]
    num = gain * np.real(np.poly(zeros))
    den_rest = np.real(np.poly(rest))
    k0 = float(num[-1] / den_rest[-1])
    # N(s) - k0 D'(s) vanishes at s = 0: divide by s.
    diff = np.polysub(num, k0 * den_rest)
    diff = diff[:-1] if diff.size > 1 else np.zeros(1)
    nz = np.trim_zeros(diff, "f")
    r_zeros = np.roots(nz) if nz.size > 1 else np.array([])
    r_gain = float(nz[0]) if nz.size else 0.0
    return k0, (r_zeros, rest, r_gain)


def _check_gains(gains, n: int, who: str) -> np.ndarray:
    g = np.asarray(gains, dtype=np.float64).ravel()
    if g.size != n or not np.all(np.isfinite(g)):
        raise ValueError(f"{who}: expected {n} finite gains, got {gains!r}")
    return g


def build_controller(
    mode: int,
    gains=None,
    wb: float = 0.01,
    wh: float = 1000.0,
    m_prime: int = 2,
    fs: float = 1000.0,
    prewarp: float | None = None,
) -> Realization:
    """Build a controller realisation (input e_c in um Q32, output volts Q40).

    Parameters
    ----------
    mode : int
        0 FOPID, 1 QFT (thesis eq. 4.1), 2 PID, 3 open loop.
    gains : sequence or None
        FOPID: ``[Kp, Ki, Kd, lam, mu]`` (V/m), default thesis eq. 5.54.
        PID: ``[Kp, Ki, Kd]`` or ``[Kp, Ki, Kd, tau]``, default :func:`pid_gains_nominal`.
        Ignored by QFT and open loop.
    wb, wh, m_prime : float, float, int
        Oustaloup band (rad/s) and ``M'`` (FOPID only).
    fs : float
        Tick rate, Hz.
    prewarp : float or None
        Tustin prewarp frequency, rad/s (None: plain bilinear).

    Returns
    -------
    Realization
    """
    if mode not in MODES:
        raise ValueError(f"controller mode: expected one of {MODES}, got {mode!r}")
    k = _UM  # V/m -> V/um
    if mode == MODE_FOPID:
        rho = _check_gains(FOPID_THESIS if gains is None else gains, 5, "FOPID gains")
        kp, bi, bd = fopid_branches(rho, wb, wh, m_prime)
        si, ki = tustin_sections(bi.zeros, bi.poles, bi.gain, fs, prewarp)
        sd, kd = tustin_sections(bd.zeros, bd.poles, bd.gain, fs, prewarp)
        branches = [(_EMPTY, kp * k, False), (si, ki * k, True), (sd, kd * k, False)]
        info = {"rho": rho.tolist(), "wb": wb, "wh": wh, "m_prime": int(m_prime)}
    elif mode == MODE_QFT:
        k0, (rz, rp, rg) = _split_integrator(*QFT_ZPK)
        si, ki = tustin_sections([], [0.0], k0, fs, prewarp)
        sr, kr = tustin_sections(rz, rp, rg, fs, prewarp)
        branches = [(si, ki * k, True), (sr, kr * k, False)]
        info = {"zpk": QFT_ZPK, "k0": k0}
    elif mode == MODE_PID:
        g = pid_gains_nominal() if gains is None else gains
        g = np.asarray(g, dtype=np.float64).ravel()
        if g.size == 3:
            g = np.append(g, pid_gains_nominal()[3])
        kp, ki, kd, tau = _check_gains(g, 4, "PID gains [Kp, Ki, Kd, tau]")
        if not tau > 0:
            raise ValueError(f"PID derivative filter tau: expected > 0 s, got {tau}")
        si, kin = tustin_sections([], [0.0], ki, fs, prewarp)
        sd, kdn = tustin_sections([0.0], [-1.0 / tau], kd / tau, fs, prewarp)
        branches = [(_EMPTY, kp * k, False), (si, kin * k, True), (sd, kdn * k, False)]
        info = {"pid": [kp, ki, kd, tau]}
    else:
        branches = [(_EMPTY, k, False)]
        info = {}
    info["mode"] = int(mode)
    return build_realization(branches, _IN, _OUT, MODES[mode], info)


def build_prefilter(
    k: float | None = None,
    zeros=(),
    poles=(),
    enable: bool = True,
    fs: float = 1000.0,
    prewarp: float | None = None,
) -> Realization:
    """Prefilter ``k prod(s + Zi) / prod(s + Pi)`` (thesis eqs. 4.2, 6.18), um -> um.

    ``zeros`` and ``poles`` are the ``Zi``, ``Pi`` of ``(s + Zi)``: a value 25
    means a root at -25. ``enable=False`` or ``k=None`` gives the identity
    (PF_ENABLE off). Poles must be > 0 (a stable filter).
    """
    if not enable or k is None:
        return build_realization([(_EMPTY, 1.0, False)], _IN, _IN, "prefilter",
                                 {"identity": True})
    z = np.asarray(zeros, dtype=np.float64).ravel()
    p = np.asarray(poles, dtype=np.float64).ravel()
    if not np.isfinite(k) or not np.all(np.isfinite(z)) or not np.all(np.isfinite(p)):
        raise ValueError(f"prefilter: expected finite k, zeros, poles, got {k!r}, {zeros!r}, "
                         f"{poles!r}")
    if np.any(p <= 0):
        raise ValueError(f"prefilter poles: expected each Pi > 0 (stable), got {p.tolist()}")
    if z.size > p.size:
        raise ValueError(f"prefilter: expected no more zeros than poles, got {z.size} zeros "
                         f"and {p.size} poles")
    sos, kd = tustin_sections(-z, -p, float(k), fs, prewarp)
    info = {"k": float(k), "zeros": z.tolist(), "poles": p.tolist(), "identity": False}
    return build_realization([(sos, kd, False)], _IN, _IN, "prefilter", info)


def controller_freqresp(mode: int, gains, w, wb=0.01, wh=1000.0, m_prime=2) -> np.ndarray:
    """Continuous frequency response of a controller (V/m) at ``w`` rad/s."""
    w = np.asarray(w, dtype=np.float64)
    s = 1j * w
    if mode == MODE_FOPID:
        return fopid_freqresp(FOPID_THESIS if gains is None else gains, wb, wh, m_prime, w)
    if mode == MODE_QFT:
        return zpk_freqresp(*QFT_ZPK, w)
    if mode == MODE_PID:
        g = np.asarray(pid_gains_nominal() if gains is None else gains, dtype=np.float64)
        tau = g[3] if g.size > 3 else pid_gains_nominal()[3]
        return g[0] + g[1] / s + g[2] * s / (tau * s + 1)
    raise ValueError(f"controller_freqresp: no loop transfer for mode {mode!r}")


@lru_cache(maxsize=1)
def _nominal_model() -> tuple[float, float, float]:
    """(Kq m/s/V, valve wn rad/s, valve zeta) of the default plant configuration."""
    from firmware_sim.plant import load_plant_config

    cfg = load_plant_config()
    kq = cfg.flow_gain * cfg.valve_gain * np.sqrt(0.5 * (cfg.ps - cfg.pr)) / cfg.area
    return float(kq), float(cfg.valve_wn), float(cfg.valve_zeta)


def nominal_plant_freqresp(w) -> np.ndarray:
    """Linear nominal plant ``Kq / (s (s^2/wv^2 + 2 zv s/wv + 1))``, m/V."""
    kq, wv, zv = _nominal_model()
    s = 1j * np.asarray(w, dtype=np.float64)
    return kq / (s * ((s / wv) ** 2 + 2 * zv * s / wv + 1))


def _crossover(loop, lo=0.1, hi=1000.0) -> float:
    w = np.logspace(np.log10(lo), np.log10(hi), 4000)
    mag = np.abs(loop(w))
    idx = np.nonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))[0]
    if idx.size == 0:
        raise ValueError("loop has no gain crossover in 0.1..1000 rad/s")
    return float(w[idx[0]])


def tune_pid(wc: float) -> tuple[float, float, float, float]:
    """PID ``[Kp, Ki, Kd, tau]`` with crossover ``wc`` on the nominal model (see module doc)."""
    if not wc > 0:
        raise ValueError(f"tune_pid: expected wc > 0 rad/s, got {wc!r}")
    tau = 1.0 / (10.0 * wc)
    s = 1j * wc
    shape = 1 + (wc / 5) / s + s / (5 * wc) / (tau * s + 1)
    kp = 1.0 / abs(shape * nominal_plant_freqresp(wc))
    return float(kp), float(kp * wc / 5), float(kp / (5 * wc)), float(tau)


@lru_cache(maxsize=1)
def pid_gains_nominal() -> tuple[float, float, float, float]:
    """The PID baseline: crossover equal to the thesis FOPID's on the nominal model."""
    wc = _crossover(lambda w: fopid_freqresp(FOPID_THESIS, 0.01, 1000.0, 2, w)
                    * nominal_plant_freqresp(w))
    return tune_pid(wc)
