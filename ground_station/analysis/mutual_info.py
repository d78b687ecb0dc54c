"""Average mutual information and the optimum embedding lag (thesis 4.2.2, eq. 4.10).

    I(tau) = sum_{h,k} p_hk(tau) ln( p_hk(tau) / (p_h p_k) )           (4.10)

with ``p_h`` the probability that ``x_i`` falls in bin ``h`` and ``p_hk(tau)``
the joint probability that ``x_i`` is in bin ``h`` and ``x_{i+tau}`` in bin ``k``
(natural logarithm, nats).

Estimator. Bins are *equiprobable* (ranks cut into ``bins`` equal groups), so the
marginals are flat and only the joint histogram carries bias. That bias (about
``(bins - 1)^2 / 2n`` nats) is measured, not assumed: the same estimator on
shuffled copies of the series (independent by construction) gives the bias
level and its spread, and is subtracted. Equal-count bins sample a smooth
signal on a grid, which puts ripples into ``I(tau)``; averaging the
bias-corrected curves of several bin counts moves the ripples apart and
cancels most of them.

Choice of the lag (Fraser and Swinney; the thesis takes the first minimum):

1. the first *significant* local minimum of the curve smoothed over 5 lags.
   With ``s`` the larger of the bias spread and the curve's ripple
   (:func:`roughness`), ``I(tau*)`` must be the smallest value over
   ``(tau*, 1.5 tau*]`` (a ripple on a still-falling curve is not), the curve
   must rise after it by more than ``3 s`` and have come down into it by more
   than ``3 s`` since ``tau*/2`` without a peak on the way (a dip in a flat
   stretch is a ripple, one past a peak is not the first), and ``I(tau*)``
   itself must exceed ``3 s`` (a minimum of a curve already at its noise floor
   is noise);
2. else, if the autocorrelation has fallen below ``1/e`` at lag 1, the series is
   a map (or is sampled no finer than its own time scale): lag 1;
3. else the first zero of the autocorrelation;
4. else its ``1/e`` decay;
5. else ``max_lag`` (the series stays correlated over the whole search, as a
   random walk or a trend does), reported as such.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ground_station.analysis._common import AnalysisError, as_series, check_positive_int

__all__ = [
    "MutualInfoResult",
    "autocorrelation",
    "default_bins",
    "mutual_information",
    "optimum_lag",
    "roughness",
    "smooth",
]

#: how the lag was chosen, in the order tried (JSON ``choices.lag.method``)
LAG_METHODS = ("mi_minimum", "map", "acf_zero", "acf_1/e", "max_lag")


@dataclass(frozen=True)
class MutualInfoResult:
    """``I(tau)`` for ``tau = 0 .. max_lag``, its bias level and the lag chosen.

    Attributes
    ----------
    lags : ndarray of int
    mi : ndarray
        Bias-corrected mutual information in nats (mean over the bin counts).
    bias, bias_sd : float
        Bias level of the raw estimator (shuffled surrogates) and its spread.
    lag : int
        The lag chosen.
    method : str
        One of :data:`LAG_METHODS`.
    found : bool
        True when a significant mutual-information minimum was found.
    reason : str
        Why this lag, in words.
    bins : tuple of int
        Bin counts averaged.
    """

    lags: np.ndarray
    mi: np.ndarray
    bias: float
    bias_sd: float
    lag: int
    method: str
    found: bool
    reason: str
    bins: tuple[int, ...] = ()


def default_bins(n: int) -> int:
    """Histogram bins per axis for ``n`` samples: ``sqrt(n / 5)`` clipped to 8..32.

    Few enough that the joint histogram is not mostly empty cells (its plug-in
    bias grows as bins^2 / n), enough to resolve the dependence.
    """
    return int(min(32, max(8, np.sqrt(n / 5.0))))


def _codes(x: np.ndarray, bins: int) -> np.ndarray:
    """Equiprobable bin of every sample: its rank cut into ``bins`` equal groups."""
    rank = np.empty(x.size, dtype=np.int64)
    rank[np.argsort(x, kind="stable")] = np.arange(x.size)
    return rank * bins // x.size


def _plugin_mi(a: np.ndarray, b: np.ndarray, bins: int) -> float:
    """Plug-in mutual information of two code sequences of equal length."""
    joint = np.bincount(a * bins + b, minlength=bins * bins).reshape(bins, bins)
    pxy = joint / a.size
    px = pxy.sum(axis=1)
    py = pxy.sum(axis=0)
    nz = pxy > 0
    return float(np.sum(pxy[nz] * np.log(pxy[nz] / np.outer(px, py)[nz])))


def mutual_information(x: np.ndarray, max_lag: int, bins: int | None = None) -> np.ndarray:
    """Raw (plug-in, equiprobable-bin) ``I(tau)`` of eq. 4.10 for ``tau = 0 .. max_lag``.

    Parameters
    ----------
    x : array_like, shape (n,)
    max_lag : int
        Largest lag, less than ``n - 1``.
    bins : int, optional
        Equiprobable bins per axis; default :func:`default_bins`.
    """
    x = as_series(x, min_length=4)
    max_lag = check_positive_int(max_lag, "max_lag")
    bins = default_bins(x.size) if bins is None else check_positive_int(bins, "bins", minimum=2)
    if max_lag >= x.size - 1:
        raise AnalysisError(
            f"max_lag must be below {x.size - 1} for {x.size} samples, got {max_lag}"
        )
    if np.ptp(x) == 0:
        raise AnalysisError("the series is constant: mutual information is undefined")
    code = _codes(x, bins)
    return np.array([_plugin_mi(code[: x.size - t], code[t:], bins) for t in range(max_lag + 1)])


def autocorrelation(x: np.ndarray, max_lag: int) -> np.ndarray:
    """Sample autocorrelation (thesis eq. 4.4, one normalisation) for lags ``0 .. max_lag``."""
    d = x - x.mean()
    nfft = 1 << int(np.ceil(np.log2(2 * d.size)))
    f = np.fft.rfft(d, nfft)
    acov = np.fft.irfft(f * np.conj(f), nfft)[: max_lag + 1]
    return acov / acov[0]


def _bias(code: np.ndarray, bins: int, rng: np.random.Generator, n_shuffle: int) -> np.ndarray:
    """Raw MI of ``code`` against shuffled copies of itself: the estimator at independence."""
    return np.array([_plugin_mi(code, rng.permutation(code), bins) for _ in range(n_shuffle)])


def smooth(curve: np.ndarray, width: int = 5) -> np.ndarray:
    """Centred running mean over ``width`` points (shrinking at the ends)."""
    kernel = np.ones(width)
    num = np.convolve(curve, kernel, mode="same")
    den = np.convolve(np.ones_like(curve), kernel, mode="same")
    return num / den


def roughness(curve: np.ndarray, width: int = 5) -> float:
    """Robust spread of a curve's ripple: of its departure from a ``width``-point running mean."""
    resid = curve - smooth(curve, width)
    return float(1.4826 * np.median(np.abs(resid - np.median(resid))))


def _significant_minimum(mi: np.ndarray, thr: float) -> int | None:
    """First local minimum of ``mi`` that is a real one at threshold ``thr`` (module doc)."""
    inner = np.flatnonzero((mi[1:-1] <= mi[:-2]) & (mi[1:-1] < mi[2:])) + 1
    for t in inner:
        ahead = mi[t + 1 : min(mi.size, t + max(2, t // 2) + 1)]
        if ahead.size < 2 or np.any(ahead < mi[t]):
            continue  # a ripple on a curve still falling (or no room to see a rise)
        rises = ahead.max() - mi[t] > thr
        # the curve must have come down into it from tau/2 without rising on the way:
        # a dip in a flat stretch is a ripple, a dip past a peak is not the first minimum
        before = mi[t // 2 : t + 1]
        descends = before[0] - mi[t] > thr and before.max() <= before[0] + thr
        if rises and descends and mi[t] > thr:
            return int(t)
    return None


def optimum_lag(
    x: np.ndarray,
    max_lag: int | None = None,
    bins: int | None = None,
    n_shuffle: int = 3,
    seed: int = 0,
) -> MutualInfoResult:
    """The embedding lag: first significant mutual-information minimum, else a fallback.

    Parameters
    ----------
    x : array_like, shape (n,)
    max_lag : int, optional
        Largest lag searched; default ``min(n // 10, 500)``.
    bins : int, optional
        Central bin count; default :func:`default_bins`. Five counts around it
        (steps of 3, at least 4) are averaged.
    n_shuffle : int
        Shuffled surrogates per bin count for the bias level.
    seed : int
        Seed of the shuffles (the result is reproducible).
    """
    x = as_series(x, min_length=20)
    if max_lag is None:
        max_lag = max(2, min(x.size // 10, 500))
    max_lag = check_positive_int(max_lag, "max_lag", minimum=2)
    b0 = default_bins(x.size) if bins is None else check_positive_int(bins, "bins", minimum=4)
    counts = tuple(sorted({max(4, b0 + 3 * k) for k in range(-2, 3)}))
    rng = np.random.default_rng(seed)
    curves, biases, sds = [], [], []
    for b in counts:
        raw = mutual_information(x, max_lag, b)
        shuffled = _bias(_codes(x, b), b, rng, check_positive_int(n_shuffle, "n_shuffle"))
        curves.append(raw - shuffled.mean())
        biases.append(shuffled.mean())
        sds.append(shuffled.std(ddof=1) if shuffled.size > 1 else 0.0)
    mi = np.mean(curves, axis=0)
    # the spread of the mean of the counts' curves; never below the plug-in
    # estimator's sampling error at independence, ~ (bins-1) / (n sqrt 2)
    sd = float(max(np.sqrt(np.mean(np.square(sds))), (b0 - 1) / (x.size * np.sqrt(2.0))))
    bias = float(np.mean(biases))
    lags = np.arange(max_lag + 1)

    def done(lag: int, method: str, reason: str) -> MutualInfoResult:
        return MutualInfoResult(lags, mi, bias, sd, int(lag), method, method == "mi_minimum",
                                reason, counts)

    # minima are sought on the curve smoothed over 5 lags: binning ripples are
    # 2-4 lags long; a minimum worth a lag is broader than that
    thr = 3.0 * max(sd, roughness(mi))
    t = _significant_minimum(smooth(mi), thr)
    if t is not None:
        return done(t, "mi_minimum", f"first significant minimum of the mutual information "
                                     f"({mi[t]:.3g} nats, bias level {bias:.3g} +- {sd:.2g})")
    acf = autocorrelation(x, max_lag)
    if abs(acf[1]) < np.exp(-1.0):
        return done(1, "map", f"autocorrelation {acf[1]:.2f} at lag 1 (below 1/e): the series "
                              "decorrelates within one sample, as a map does")
    zero = np.flatnonzero(acf[1:] <= 0.0)
    note = "no significant mutual-information minimum"
    if zero.size:
        return done(zero[0] + 1, "acf_zero", f"{note}; first zero of the autocorrelation")
    decay = np.flatnonzero(acf[1:] <= np.exp(-1.0))
    if decay.size:
        return done(decay[0] + 1, "acf_1/e", f"{note}; autocorrelation fell to 1/e")
    return done(max_lag, "max_lag", f"{note} and the autocorrelation stays above 1/e up to "
                                    f"lag {max_lag}: the series stays correlated over the whole "
                                    "search (a random walk or a trend); lag set to that limit")
