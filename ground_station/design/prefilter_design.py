"""Prefilter design between tracking bounds (thesis 6.4, eqs. 6.9-6.18).

Conventions
-----------
* Bounds on the closed loop from reference to position, the thesis's eqs. 6.9, 6.10:

      T_U(s) = (s/4.7 + 1)(s/40 + 1) / ((s/6 + 1)(s/8 + 1)(s/30 + 1))
      T_L(s) = 1 / ((s/5 + 1)(s/9 + 1)(s/37 + 1)(s/200 + 1)^2)

  (upper: 2 % settling 0.29 s, overshoot 2 %; lower: 2 % settling 0.98 s, no overshoot,
  which :func:`step_specs` measures; :class:`Bounds` holds the corner frequencies).
* The healthy closed loop ``T(jw)`` comes from one experiment (FTC, prefilter off, a
  step of A = 10 mm) by the truncated Fourier transform of eq. 6.17,

      X(jw) = (1 - cos wh + j sin wh)/(jw) sum_k x(kh) (cos wkh - j sin wkh),

  on a log grid starting at the Oustaloup band's w_b (as the thesis does, to avoid
  w = 0). It is applied to the *increments* of y and r: ``T = X_dy / X_dr``. For
  signals at rest before the step this is the same ratio as ``Y / R`` would be for an
  infinitely long record; on a record of length T_rec, ``Y`` and ``R`` of the step
  share the factor (1 - e^{-jw T_rec}) that vanishes at w T_rec = 2 pi k, and their
  ratio is then meaningless (tested). The kernel's hold factor cancels in the ratio.
* Prefilter ``PF(s) = k prod(s + z_i) / prod(s + p_i)`` with real positive ``z_i, p_i``
  and unit DC gain (``k = prod p / prod z``), as the firmware's PF_* parameters take it.
  The search (eq. 6.16) tries orders (zeros, poles) = (0,1), (0,2), (1,2), (1,3),
  (2,3), (2,4), (3,4) (eq. 6.18 needed (1,2)) and returns the first for which ``|PF T|``
  lies between ``|T_L|`` and ``|T_U|`` (within ``tol_db``) over the band *and*, when the
  record is given, ``PF[y]`` lies between the step responses of T_L and T_U
  (:func:`time_domain_check`); each order is optimised from several starts
  (Nelder-Mead on the log of the corner frequencies), centring ``|PF T|`` between the
  bounds in dB.
* Time-domain check without another experiment: by linearity ``PF T r = PF[y]``, so
  the measured step response filtered through PF must lie between the step
  responses of T_L and T_U (:func:`time_domain_check`).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import optimize, signal

from ground_station.design import lti
from shared import thesis

__all__ = [
    "Bounds",
    "Prefilter",
    "format_tf",
    "PrefilterDesign",
    "truncated_fourier_transform",
    "truncated_fourier_response",
    "design_prefilter",
    "time_domain_check",
    "step_specs",
    "THESIS_PREFILTER",
]

#: thesis eq. 6.18: 2.4 (s + 25) / ((s + 5)(s + 12))
THESIS_PREFILTER = thesis.PREFILTER_FTC

_ORDERS = ((0, 1), (0, 2), (1, 2), (1, 3), (2, 3), (2, 4), (3, 4))


@dataclass(frozen=True)
class Bounds:
    """Tracking bounds T_U and T_L as corner frequencies (rad/s); defaults eqs. 6.9, 6.10.

    ``T(s) = prod(s/z + 1) / prod(s/p + 1)`` for each bound (unit DC gain).
    """

    upper_zeros: tuple[float, ...] = (4.7, 40.0)
    upper_poles: tuple[float, ...] = (6.0, 8.0, 30.0)
    lower_zeros: tuple[float, ...] = ()
    lower_poles: tuple[float, ...] = (5.0, 9.0, 37.0, 200.0, 200.0)

    @staticmethod
    def _tf(zeros: tuple[float, ...], poles: tuple[float, ...]) -> lti.SS:
        z = np.asarray(zeros, float)
        p = np.asarray(poles, float)
        return lti.from_zpk(-z, -p, float(np.prod(p) / np.prod(z)) if z.size else float(np.prod(p)))

    def upper(self) -> lti.SS:
        """T_U (eq. 6.9)."""
        return self._tf(self.upper_zeros, self.upper_poles)

    def lower(self) -> lti.SS:
        """T_L (eq. 6.10)."""
        return self._tf(self.lower_zeros, self.lower_poles)

    def magnitude_db(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(|T_U|, |T_L|)`` in dB at ``w``."""
        return (20 * np.log10(np.abs(lti.freqresp(self.upper(), w))),
                20 * np.log10(np.abs(lti.freqresp(self.lower(), w))))

    def as_dict(self) -> dict[str, Any]:
        return {"upper": {"zeros": list(self.upper_zeros), "poles": list(self.upper_poles)},
                "lower": {"zeros": list(self.lower_zeros), "poles": list(self.lower_poles)}}


def step_specs(sys: lti.SS, duration: float = 3.0, dt: float = 1e-4,
               band: float = 0.02) -> dict[str, float]:
    """2 % settling time (s) and overshoot (%) of a unit-DC system's step response.

    Used to check :class:`Bounds` against what the thesis states for them (6.4).
    """
    t = np.arange(int(round(duration / dt))) * dt
    y = lti.filter_record(sys, np.ones_like(t), dt)
    outside = np.flatnonzero(np.abs(y - 1.0) > band)
    settle = float(t[outside[-1] + 1]) if outside.size else 0.0
    return {"settling_s": settle, "overshoot_pct": float(max(0.0, 100.0 * (y.max() - 1.0)))}


def format_tf(k: float, zeros: Sequence[float], poles: Sequence[float]) -> str:
    """``k prod(s + z) / prod(s + p)`` as text, e.g. ``2.4 (s + 25) / ((s + 5) (s + 12))``.

    Parameters
    ----------
    k : float
        Gain, printed to 4 significant digits.
    zeros, poles : sequence of float
        Corner frequencies (rad/s, positive for left-half-plane roots); each one is a
        factor ``(s + z)`` (``(s - z)`` for a negative value).

    Returns
    -------
    str
    """
    def factor(c: float) -> str:
        return f"(s {'-' if c < 0 else '+'} {abs(float(c)):.4g})"

    num = " ".join([f"{float(k):.4g}"] + [factor(z) for z in zeros])
    if not poles:
        return num
    den = " ".join(factor(p) for p in poles)
    return f"{num} / {den if len(poles) == 1 else f'({den})'}"


@dataclass(frozen=True)
class Prefilter:
    """``k prod(s + z) / prod(s + p)`` (z, p positive: the firmware's PF_Z*, PF_P*)."""

    k: float
    zeros: tuple[float, ...]
    poles: tuple[float, ...]

    def ss(self) -> lti.SS:
        return lti.from_zpk(-np.asarray(self.zeros, float), -np.asarray(self.poles, float), self.k)

    def freqresp(self, w: np.ndarray) -> np.ndarray:
        s = 1j * np.asarray(w, float)
        h = np.full(s.shape, self.k, complex)
        for z in self.zeros:
            h *= s + z
        for p in self.poles:
            h /= s + p
        return h

    def as_tuple(self) -> tuple[float, tuple[float, ...], tuple[float, ...]]:
        return (self.k, tuple(self.zeros), tuple(self.poles))

    def as_dict(self) -> dict[str, Any]:
        return {"k": self.k, "zeros": list(self.zeros), "poles": list(self.poles)}

    def __str__(self) -> str:
        return format_tf(self.k, self.zeros, self.poles)

    @staticmethod
    def unit_dc(zeros, poles) -> Prefilter:
        """The prefilter with these corners and DC gain 1."""
        zeros = tuple(float(z) for z in zeros)
        poles = tuple(float(p) for p in poles)
        return Prefilter(float(np.prod(poles) / np.prod(zeros)) if zeros else float(np.prod(poles)),
                         zeros, poles)


@dataclass
class PrefilterDesign:
    """The outcome of :func:`design_prefilter`."""

    prefilter: Prefilter
    w: np.ndarray
    T: np.ndarray
    upper_db: np.ndarray
    lower_db: np.ndarray
    within: bool
    worst_violation_db: float
    tried: list[dict[str, Any]] = field(default_factory=list)
    #: PF[y] between the bounds' step responses (None: no record was given)
    time_within: bool | None = None

    def pft_db(self) -> np.ndarray:
        return 20 * np.log10(np.abs(self.prefilter.freqresp(self.w) * self.T))


def truncated_fourier_transform(x: np.ndarray, h: float, w: np.ndarray) -> np.ndarray:
    """eq. 6.17: ``(1 - cos wh + j sin wh)/(jw) sum_k x(kh) (cos wkh - j sin wkh)``.

    The transform of the sampled signal held over each interval ``h`` and truncated at
    the record's end. ``w`` must be > 0 (the thesis starts at Oustaloup's w_b).
    """
    x = np.asarray(x, float).ravel()
    w = np.asarray(w, float)
    if np.any(w <= 0):
        raise ValueError("eq. 6.17 needs w > 0 (start the grid at w_b, as the thesis does)")
    k = np.arange(x.size)
    kernel = (1.0 - np.cos(w * h) + 1j * np.sin(w * h)) / (1j * w)
    return kernel * (np.exp(-1j * np.outer(w, k * h)) @ x)


def truncated_fourier_response(
    t: np.ndarray, r: np.ndarray, y: np.ndarray, w: np.ndarray, r_before: float = 0.0
) -> np.ndarray:
    """Closed-loop frequency response from one record (eqs. 6.14, 6.17).

    ``T(jw) = X_dy(jw) / X_dr(jw)`` with ``X`` the truncated transform of eq. 6.17 of
    the increments of y and r (the record should end settled; see the module
    docstring for why not ``Y / R`` itself). ``r_before`` is the reference before the
    first sample (the loop rests at ``y[0]`` until then).

    Raises
    ------
    ValueError
        If the reference never moves (nothing to divide by).
    """
    t, r, y = (np.asarray(a, float).ravel() for a in (t, r, y))
    if not (t.size == r.size == y.size) or t.size < 3:
        raise ValueError(f"t, r, y must be equally long (>= 3), got {t.size}, {r.size}, {y.size}")
    # Experiments start at rest with r = 0 and the profile applied from the first
    # tick: the step at t[0] is the change from that rest.
    dr = np.diff(np.concatenate([[r_before], r]))
    dy = np.diff(np.concatenate([[y[0]], y]))
    if not np.any(dr != 0):
        raise ValueError("the reference never changes: no frequency response can be taken")
    h = float(t[1] - t[0])
    return truncated_fourier_transform(dy, h, w) / truncated_fourier_transform(dr, h, w)


def _violation(pft_db, up_db, lo_db, tol_db) -> np.ndarray:
    return np.maximum(np.maximum(pft_db - up_db - tol_db, lo_db - pft_db - tol_db), 0.0)


def design_prefilter(
    w: np.ndarray,
    T: np.ndarray,
    bounds: Bounds | None = None,
    tol_db: float = 0.5,
    corner_range: tuple[float, float] = (1.0, 500.0),
    record: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> PrefilterDesign:
    """Lowest-order real pole/zero prefilter keeping ``|PF T|`` inside the bounds (eq. 6.16).

    Parameters
    ----------
    w : ndarray
        Band (rad/s) on which ``T`` was measured.
    T : ndarray (complex)
        Closed-loop frequency response (:func:`truncated_fourier_response`).
    bounds : Bounds
    tol_db : float
        Allowed excursion past a bound (dB): at low frequency both bounds meet at 0 dB.
    corner_range : (float, float)
        Range of the corner frequencies searched (rad/s); from 1 rad/s, because a
        pole/zero dipole below the measured band would pass the frequency check
        and creep in time.
    record : (t, r, y), optional
        The step record ``T`` came from: an order is accepted only when ``PF[y]`` also
        lies between the bounds' step responses (:func:`time_domain_check`).

    Returns
    -------
    PrefilterDesign
        ``within`` False means no order up to (3 zeros, 4 poles) passes; the filter
        that passes in time with the least frequency violation (or, if none passes in
        time, the least violating) is returned then.
    """
    bounds = bounds or Bounds()
    w = np.asarray(w, float)
    T = np.asarray(T, complex)
    if w.shape != T.shape or w.size < 2:
        raise ValueError(f"w and T must be equally long (>= 2), got {w.shape} and {T.shape}")
    up_db, lo_db = bounds.magnitude_db(w)
    t_db = 20 * np.log10(np.maximum(np.abs(T), 1e-12))
    mid = 0.5 * (up_db + lo_db)
    half = np.maximum(0.5 * (up_db - lo_db), 0.5)
    lo_c, hi_c = np.log(corner_range[0]), np.log(corner_range[1])
    jw = 1j * w

    def pf_db(logc: np.ndarray, nz: int) -> np.ndarray:
        c = np.exp(np.clip(logc, lo_c, hi_c))
        z, p = c[:nz], c[nz:]
        # unit DC gain: prod(1 + s/z) / prod(1 + s/p)
        h = np.ones_like(jw)
        for zi in z:
            h = h * (1 + jw / zi)
        for pi in p:
            h = h / (1 + jw / pi)
        return 20 * np.log10(np.abs(h))

    def objective(logc: np.ndarray, nz: int) -> float:
        d = pf_db(logc, nz) + t_db
        viol = _violation(d, up_db, lo_db, tol_db)
        return float(1e3 * np.sum(viol**2) + np.mean(((d - mid) / half) ** 2))

    grid = np.array([2.0, 10.0, 50.0])  # starting corners, rad/s
    tried: list[dict[str, Any]] = []
    best_any: tuple[tuple[bool, float], Prefilter, bool, bool | None] | None = None
    for nz, npl in _ORDERS:
        best: tuple[float, np.ndarray] | None = None
        for start in itertools.islice(itertools.product(grid, repeat=nz + npl), 27):
            x0 = np.log(np.array(start, float))
            res = optimize.minimize(objective, x0, args=(nz,), method="Nelder-Mead",
                                    options={"xatol": 1e-3, "fatol": 1e-6, "maxiter": 300})
            if best is None or res.fun < best[0]:
                best = (float(res.fun), res.x)
        assert best is not None
        d = pf_db(best[1], nz) + t_db
        worst = float(np.max(_violation(d, up_db, lo_db, 0.0)))
        ok = bool(np.all(_violation(d, up_db, lo_db, tol_db) == 0.0))
        c = np.exp(np.clip(best[1], lo_c, hi_c))
        pf = Prefilter.unit_dc(np.sort(c[:nz]), np.sort(c[nz:]))
        in_time = (time_domain_check(*record, pf, bounds)["within"] if record is not None
                   else None)
        tried.append({"zeros": nz, "poles": npl, "within": ok, "time_within": in_time,
                      "worst_violation_db": worst, "prefilter": pf.as_dict()})
        rank = (in_time is False, worst)
        if best_any is None or rank < best_any[0]:
            best_any = (rank, pf, ok, in_time)
        if ok and in_time is not False:
            best_any = (rank, pf, ok, in_time)
            break
    assert best_any is not None
    (_, worst), pf, ok, in_time = best_any
    return PrefilterDesign(pf, w, T, up_db, lo_db, ok and in_time is not False, worst, tried,
                           in_time)


def time_domain_check(
    t: np.ndarray,
    r: np.ndarray,
    y: np.ndarray,
    prefilter: Prefilter | None,
    bounds: Bounds | None = None,
    tol: float = 0.02,
    quant: float = 3.2e-5,
) -> dict[str, Any]:
    """Is a tracking response between the step responses of T_L and T_U?

    Parameters
    ----------
    t, r, y : ndarray
        A record; ``y`` the measured position for reference ``r``.
    prefilter : Prefilter or None
        When given, ``y`` is the response *without* prefilter and ``PF[y]`` is what the
        loop with prefilter gives (linearity); None checks ``y`` as it is.
    bounds : Bounds
    tol : float
        Allowed excursion as a fraction of the reference's largest change, plus ``quant``.
    quant : float
        Encoder resolution (m), also allowed.

    Returns
    -------
    dict with ``within`` (bool), ``worst_excess_m``, ``allow_m``, ``bounds_failed``
    (which bounds the response leaves by more than ``allow_m``: ``"upper"`` when it
    runs ahead of (or overshoots) the step response of T_U, ``"lower"`` when it lags
    the step response of T_L, on rising and falling steps alike; empty when within),
    ``worst_upper_m``/``worst_lower_m`` (largest excursion past each, m, negative
    when inside) and the three traces.
    """
    bounds = bounds or Bounds()
    t = np.asarray(t, float)
    dt = float(np.median(np.diff(t)))
    yy = lti.filter_record(prefilter.ss(), y, dt) if prefilter is not None else np.asarray(y, float)
    yu = lti.filter_record(bounds.upper(), r, dt)
    yl = lti.filter_record(bounds.lower(), r, dt)
    hi = np.maximum(yu, yl)
    lo = np.minimum(yu, yl)
    # the loop starts at rest at 0: a step applied from the first tick spans |r|
    span = max(float(np.ptp(np.concatenate([[0.0], np.asarray(r, float)]))), 1e-12)
    allow = tol * span + quant
    # Name the bound by its trace, not by the envelope's side: after a falling step the
    # T_U response is the envelope's *lower* edge, and leaving it downwards is still
    # running ahead of T_U.
    u_on_top = yu >= yl
    past_u = float(np.max(np.where(u_on_top, yy - hi, lo - yy)))
    past_l = float(np.max(np.where(u_on_top, lo - yy, yy - hi)))
    worst = max(past_u, past_l)
    failed = [name for name, ex in (("upper", past_u), ("lower", past_l)) if ex > allow]
    return {"within": not failed, "worst_excess_m": worst, "allow_m": allow,
            "bounds_failed": failed, "worst_upper_m": past_u, "worst_lower_m": past_l,
            "y": yy, "upper": yu, "lower": yl}


def discrete_prefilter(pf: Prefilter, dt: float = 1e-3):
    """Tustin discretisation (b, a) of a prefilter, e.g. to plot it."""
    z = -np.asarray(pf.zeros, float)
    p = -np.asarray(pf.poles, float)
    zd, pd, kd = signal.bilinear_zpk(z, p, pf.k, 1 / dt)
    return signal.zpk2tf(zd, pd, kd)
