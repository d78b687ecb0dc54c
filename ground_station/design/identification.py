"""Plant identification from the open-loop chirp (thesis appendix B, eqs. B.1, B.2).

Conventions
-----------
* Open-loop record (CTL_MODE 3, profile 6: a log sweep 1-1000 rad/s): the valve
  command ``u`` (V) is the reference, ``y`` the encoder position (m).
* Empirical frequency response (:func:`empirical_response`): from the velocity
  ``v = dy/dt`` (differences), whose spectrum has no drift, ``G(jw) = V U* / |U|^2``
  divided by the difference operator ``(1 - e^{-jwh})/h``, averaged over log-spaced
  bands, with the coherence of each band.
* Continuous rational models of the thesis's structures (:func:`fit_rational`):
  G1 with 1 zero / 3 poles (eq. B.1), G2 with 2 zeros / 5 poles (eq. B.2). The thesis
  used vector fitting [113]; ours is the Sanathanan-Koerner iteration, the same
  weighted least-squares fit of ``N(s)/D(s)`` to frequency data (relative error,
  s scaled by the band's geometric centre), with poles reflected into the left half
  plane after each pass (as vector fitting does). Polynomials in descending powers.
* A discrete ARX model at 1 kHz (:func:`fit_arx`) is kept as a third, independent fit:
  ``y_k + a_1 y_{k-1} + ... = b_1 u_{k-nk} + ...``, ``G(z) = z^-nk B(z^-1)/A(z^-1)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import signal

__all__ = [
    "ArxModel",
    "fit_arx",
    "FrequencyData",
    "empirical_response",
    "RationalModel",
    "fit_rational",
    "THESIS_STRUCTURES",
]

#: the thesis's model structures (zeros, poles): G1 eq. B.1, G2 eq. B.2
THESIS_STRUCTURES = {"G1": (1, 3), "G2": (2, 5)}


@dataclass(frozen=True)
class ArxModel:
    """``G(z) = z^-nk B(z^-1) / A(z^-1)`` with ``a = [1, a_1..a_na]``, ``b = [b_1..b_nb]``."""

    a: np.ndarray
    b: np.ndarray
    nk: int
    dt: float
    fit_pct: float  # one-step-ahead fit, 100 (1 - |e|/|y - mean y|)

    def tf(self) -> tuple[np.ndarray, np.ndarray]:
        """(num, den) in powers of z^-1, equal lengths."""
        num = np.concatenate([np.zeros(self.nk), self.b])
        n = max(num.size, self.a.size)
        return np.pad(num, (0, n - num.size)), np.pad(self.a, (0, n - self.a.size))

    def freqresp(self, w: np.ndarray) -> np.ndarray:
        num, den = self.tf()
        _, h = signal.freqz(num, den, worN=np.asarray(w, float) * self.dt)
        return h

    def poles(self) -> np.ndarray:
        return np.roots(self.a)

    def simulate(self, u: np.ndarray) -> np.ndarray:
        num, den = self.tf()
        return signal.lfilter(num, den, np.asarray(u, float))

    def as_dict(self) -> dict[str, Any]:
        return {"a": self.a.tolist(), "b": self.b.tolist(), "nk": self.nk,
                "fit_pct": self.fit_pct, "poles": [[p.real, p.imag] for p in self.poles()]}


def fit_arx(u: np.ndarray, y: np.ndarray, na: int = 6, nb: int = 6, nk: int = 1,
            dt: float = 1e-3) -> ArxModel:
    """Least-squares ARX fit of ``y`` from ``u`` (see the module docstring).

    Raises
    ------
    ValueError
        On mismatched lengths, too short records or an input that never moves.
    """
    u = np.asarray(u, float).ravel()
    y = np.asarray(y, float).ravel()
    if u.size != y.size:
        raise ValueError(f"u and y must be equally long, got {u.size} and {y.size}")
    if na < 1 or nb < 1 or nk < 0:
        raise ValueError(f"orders must be na >= 1, nb >= 1, nk >= 0, got {na}, {nb}, {nk}")
    start = max(na, nk + nb - 1)
    n = y.size - start
    if n < 10 * (na + nb):
        raise ValueError(f"record of {y.size} samples is too short for an ARX({na},{nb}) fit")
    if np.ptp(u) == 0:
        raise ValueError("the input never changes: the plant cannot be identified")
    cols = [-y[start - i : y.size - i] for i in range(1, na + 1)]
    cols += [u[start - nk - j : u.size - nk - j] for j in range(nb)]
    Phi = np.column_stack(cols)
    target = y[start:]
    # Column scaling: y in mm range and u in volts differ by 1e3.
    sc = np.maximum(np.linalg.norm(Phi, axis=0), 1e-300)
    theta = np.linalg.lstsq(Phi / sc, target, rcond=None)[0] / sc
    resid = target - Phi @ theta
    spread = max(float(np.linalg.norm(target - target.mean())), 1e-300)
    fit = 100.0 * (1.0 - float(np.linalg.norm(resid)) / spread)
    return ArxModel(np.concatenate([[1.0], theta[:na]]), theta[na:], nk, dt, float(fit))


@dataclass(frozen=True)
class FrequencyData:
    """A measured frequency response: band centres (rad/s), G(jw), coherence."""

    w: np.ndarray
    G: np.ndarray
    coherence: np.ndarray

    def at(self, w: np.ndarray) -> np.ndarray:
        """G interpolated (real and imaginary parts, log frequency) at ``w`` in the band."""
        w = np.asarray(w, float)
        lw = np.log(self.w)
        return (np.interp(np.log(w), lw, self.G.real)
                + 1j * np.interp(np.log(w), lw, self.G.imag))

    def as_dict(self) -> dict[str, Any]:
        return {"w": self.w.tolist(), "mag": np.abs(self.G).tolist(),
                "phase_deg": np.degrees(np.angle(self.G)).tolist(),
                "coherence": self.coherence.tolist()}


def empirical_response(u: np.ndarray, y: np.ndarray, dt: float = 1e-3,
                       band: tuple[float, float] = (1.5, 900.0),
                       n_bands: int = 70) -> FrequencyData:
    """G(jw) from an open-loop record, band-averaged (see the module docstring).

    Raises
    ------
    ValueError
        On mismatched lengths or an input that never moves.
    """
    u = np.asarray(u, float).ravel()
    y = np.asarray(y, float).ravel()
    if u.size != y.size or u.size < 16:
        raise ValueError(f"u and y must be equally long (>= 16), got {u.size} and {y.size}")
    if np.ptp(u) == 0:
        raise ValueError("the input never changes: the plant cannot be identified")
    v = np.diff(y, prepend=y[0]) / dt
    V, U = np.fft.rfft(v), np.fft.rfft(u)
    w = 2 * np.pi * np.fft.rfftfreq(u.size, dt)
    D = (1.0 - np.exp(-1j * w * dt)) / dt
    edges = np.logspace(np.log10(band[0]), np.log10(band[1]), n_bands + 1)
    wc, G, coh = [], [], []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = (w >= lo) & (w < hi)
        if not np.any(sel):
            continue
        suv = np.sum(V[sel] * np.conj(U[sel]))
        suu, svv = np.sum(np.abs(U[sel]) ** 2), np.sum(np.abs(V[sel]) ** 2)
        if suu <= 0 or svv <= 0:
            continue
        wc.append(float(np.exp(np.mean(np.log(w[sel])))))
        G.append(suv / suu / np.mean(D[sel]))
        coh.append(float(abs(suv) ** 2 / (suu * svv)))
    if len(wc) < 4:
        raise ValueError(f"the record resolves only {len(wc)} bands in {band} rad/s")
    return FrequencyData(np.array(wc), np.array(G), np.array(coh))


@dataclass(frozen=True)
class RationalModel:
    """Continuous ``G(s) = num(s) / den(s)`` (descending powers, monic den), V -> m."""

    num: np.ndarray
    den: np.ndarray
    name: str = ""
    fit_error: float = float("nan")  # median relative error |G_fit/G_meas - 1| over the band

    def freqresp(self, w: np.ndarray) -> np.ndarray:
        s = 1j * np.asarray(w, float)
        return np.polyval(self.num, s) / np.polyval(self.den, s)

    def poles(self) -> np.ndarray:
        return np.roots(self.den)

    def zeros(self) -> np.ndarray:
        return np.roots(self.num)

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "num": self.num.tolist(), "den": self.den.tolist(),
                "zeros": len(self.num) - 1, "poles_count": len(self.den) - 1,
                "poles": [[p.real, p.imag] for p in self.poles()],
                "median_rel_error": self.fit_error}


def fit_rational(data: FrequencyData, n_zeros: int, n_poles: int, iters: int = 60,
                 name: str = "") -> RationalModel:
    """Fit ``N(s)/D(s)`` with ``n_zeros`` zeros and ``n_poles`` poles to ``data``.

    Sanathanan-Koerner iteration on the relative error, poles kept stable (see the
    module docstring). Raises ``ValueError`` for an improper structure or too few
    frequency points.
    """
    if not (0 <= n_zeros < n_poles):
        raise ValueError(f"need 0 <= zeros < poles (strictly proper), got {n_zeros}, {n_poles}")
    w, H = data.w, data.G
    if w.size < n_zeros + n_poles + 2:
        raise ValueError(f"{w.size} frequency points cannot fix {n_zeros + n_poles + 1} "
                         "coefficients")
    w0 = float(np.sqrt(w.min() * w.max()))
    s = 1j * w / w0
    wt = 1.0 / np.maximum(np.abs(H), 1e-300)
    den = np.ones_like(s)
    a = np.zeros(n_poles + 1)

    def solve(cols: list[np.ndarray], rhs: np.ndarray) -> np.ndarray:
        A = np.array(cols).T
        return np.linalg.lstsq(np.vstack([A.real, A.imag]), np.concatenate([rhs.real, rhs.imag]),
                               rcond=None)[0]

    for _ in range(iters):
        x = solve([wt * s**k / den for k in range(n_zeros + 1)]
                  + [-wt * H * s**k / den for k in range(n_poles)], wt * H * s**n_poles / den)
        p = np.roots(np.concatenate([[1.0], x[n_zeros + 1:][::-1]]))
        p = np.where(p.real > 0, -np.conj(p), p)  # reflect unstable poles
        a = np.real(np.poly(p))[::-1]  # ascending
        den = np.polyval(a[::-1], s)
    b = solve([wt * s**k / den for k in range(n_zeros + 1)], wt * H)
    # back from s/w0 to s: the coefficient of s^k scales by w0^-k; monic denominator
    bk = b / w0 ** np.arange(n_zeros + 1)
    ak = a / w0 ** np.arange(n_poles + 1)
    num, dd = bk[::-1] / ak[-1], ak[::-1] / ak[-1]
    model = RationalModel(num, dd, name)
    err = float(np.median(np.abs(model.freqresp(w) / H - 1.0)))
    return RationalModel(num, dd, name, err)
