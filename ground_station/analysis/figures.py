"""Figures of the chapter-4 analysis (thesis Figs. 4.9-4.16): each curve with its fitted line.

Every function takes a result dataclass and returns a matplotlib Figure (Agg
backend, set by :mod:`ground_station.report`), ready for :meth:`Report.figure`.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

import ground_station.report  # noqa: F401  (selects the Agg backend before pyplot draws)
from ground_station.analysis._common import LogLogFit
from ground_station.analysis.pipeline import AnalysisResult

__all__ = ["analysis_figures", "plot_fit", "sensitivity_figure"]


def plot_fit(fit: LogLogFit, title: str, ax: plt.Axes | None = None) -> plt.Figure:
    """The curve, the fitted points highlighted, and the fitted line with its slope."""
    if ax is None:
        fig, ax = plt.subplots(figsize=(5, 3.6))
    else:
        fig = ax.figure
    ax.plot(fit.x, fit.y, "o-", ms=3, lw=0.8, color="0.55", label="data")
    sl = slice(fit.lo, fit.hi)
    ax.plot(fit.x[sl], fit.y[sl], "o", ms=4, color="C0", label="fitted")
    xs = np.array([fit.x[fit.lo], fit.x[fit.hi - 1]])
    ax.plot(xs, fit.slope * xs + fit.intercept, "-", color="C3",
            label=f"slope {fit.slope:.3g} (R² {fit.r2:.3f})")
    ax.set_xlabel(fit.xlabel)
    ax.set_ylabel(fit.ylabel)
    ax.set_title(title)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return fig


def analysis_figures(res: AnalysisResult) -> list[tuple[str, plt.Figure, str]]:
    """All figures of one analysis as ``(name, figure, caption)`` (steps not computed: none)."""
    out: list[tuple[str, plt.Figure, str]] = []

    st = res.stationarity
    if st is not None:
        fig, ax = plt.subplots(2, 1, figsize=(6, 4), sharex=True)
        ax[0].plot(st.centres, st.mean)
        ax[0].set_ylabel("sliding mean")
        ax[1].plot(st.centres, st.r1)
        ax[1].set_ylabel("lag-1 autocorr.")
        ax[1].set_xlabel("sample")
        out.append(("stationarity", fig, f"Sliding mean and lag-1 autocorrelation (window "
                    f"{st.window}, step {st.step}); stationary: {st.stationary}"))

    sa = res.sampling
    if sa is not None:
        fig, ax = plt.subplots(figsize=(6, 3.6))
        ax.semilogy(sa.f, sa.psd, lw=0.8, label="PSD")
        ax.semilogy(sa.f, sa.floor, "--", label="least-squares noise floor")
        if sa.f_h > 0:
            ax.axvline(sa.f_h, color="C3", lw=0.8, label=f"f_h = {sa.f_h:.1f} Hz")
        ax.set_xlabel("Hz")
        ax.legend(fontsize=7)
        out.append(("sampling", fig, f"Power spectrum: {sa.band}, Nyquist check "
                    f"{'passed' if sa.nyquist_ok else 'failed'}"))

    if res.tsonis is not None:
        out.append(("box_counting", plot_fit(res.tsonis.box.fit, "Box counting"),
                    f"Box-counting dimension {res.tsonis.dimension:.3f}; Tsonis N_min "
                    f"{res.tsonis.n_min} (have {res.tsonis.n})"))

    mi = res.mutual_info
    if mi is not None:
        fig, ax = plt.subplots(figsize=(5, 3.6))
        ax.plot(mi.lags, mi.mi)
        ax.axvline(mi.lag, color="C3", lw=0.8)
        ax.set_xlabel("lag (samples)")
        ax.set_ylabel("mutual information (nats)")
        ax.axhline(3.0 * mi.bias_sd, color="0.5", lw=0.6, ls="--", label="3 bias spreads")
        ax.legend(fontsize=7)
        out.append(("mutual_information", fig, f"Average mutual information (bias-corrected, "
                    f"equiprobable bins); lag {mi.lag} ({mi.method})"))

    cao = res.cao
    if cao is not None:
        fig, ax = plt.subplots(figsize=(5, 3.6))
        ax.plot(cao.dims, cao.E1, "o-", label="E1")
        ax.plot(cao.dims, cao.E2, "s-", label="E2")
        if cao.embedding_dim is not None:
            ax.axvline(cao.embedding_dim, color="C3", lw=0.8)
        ax.set_xlabel("d")
        ax.legend(fontsize=7)
        m = "none (E1 never saturates)" if cao.embedding_dim is None else cao.embedding_dim
        out.append(("cao", fig, f"Cao's E1, E2; embedding dimension {m}"))

    gp = res.correlation
    if gp is not None:
        fig, ax = plt.subplots(figsize=(5, 3.6))
        for m, f in zip(gp.dims, gp.fits, strict=True):
            ax.plot(f.x, f.y, lw=0.8, label=f"m={m}: {f.slope:.2f}")
        ax.set_xlabel("ln r")
        ax.set_ylabel("ln C(r)")
        ax.legend(fontsize=6)
        out.append(("correlation_sums", fig, "Correlation sums per embedding dimension"))
        d2 = "not computed" if gp.dimension is None else f"{gp.dimension:.3f}"
        out.append(("correlation_dimension",
                    plot_fit(gp.fit, f"Correlation dimension, m={gp.fit_dim}"),
                    f"D2 = {d2} ({gp.reason})"))
    if res.variance_fractal is not None:
        out.append(("variance_fractal", plot_fit(res.variance_fractal.fit,
                                                 "Variance fractal dimension"),
                    f"D_sigma = {res.variance_fractal.dimension:.3f}"))
    ly = res.lyapunov
    if ly is not None:
        value = "not computed" if ly.lambda_per_s is None else f"{ly.lambda_per_s:.3g} 1/s"
        out.append(("lyapunov", plot_fit(ly.fit, "Rosenstein divergence"),
                    f"lambda_1 = {value} ({ly.reason})"))

    en = res.entropy
    if en is not None:
        fig, ax = plt.subplots(figsize=(5, 3.6))
        ax.plot(en.dims, en.k2_by_dim, "o-", ms=4)
        if en.value is not None:
            ax.axhline(en.value, color="C3", lw=0.8, label=f"K2 = {en.value:.3g} ({en.method})")
            ax.legend(fontsize=7)
        ax.set_xlabel("embedding dimension m")
        ax.set_ylabel("K2,r(m) at small r (nats/s)")
        out.append(("correlation_entropy", fig, f"Correlation entropy over m: {en.reason}"))

    wv = res.wavelet
    if wv is not None:
        fig, ax = plt.subplots(figsize=(5, 3.6))
        lv = np.arange(1, wv.level + 1)
        ax.semilogy(lv, wv.rms_d, "o-", label="d")
        ax.semilogy(lv, wv.rms_a, "s-", label="a")
        ax.set_xlabel("level")
        ax.set_ylabel("RMS")
        ax.legend(fontsize=7)
        out.append(("wavelet_rms", fig, f"{wv.wavelet} RMS of details and approximations"))
    return out


def sensitivity_figure(
    leak_lpm: list[float], table_pct: dict[str, list[float | None]], keys: list[str]
) -> plt.Figure:
    """Percent change against healthy of each measure in ``keys``, over the measured leakage."""
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for k in keys:
        vals = table_pct.get(k)
        if vals is None or any(v is None for v in vals):
            continue
        ax.plot(leak_lpm, vals, "o-", ms=4, label=k)
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_xlabel("measured leakage (L/min)")
    ax.set_ylabel("change vs NL (%)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    return fig
