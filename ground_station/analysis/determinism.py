"""Is the series deterministic? Cao's E2 and a prediction ratio against shuffled surrogates.

Cao (1997) notes that ``E2(d) = E*(d+1) / E*(d)`` stays at 1 for every ``d`` for
independent noise; a fixed tolerance on ``|E2 - 1|`` however calls correlated
noise deterministic. Two statistics are judged here, each against the same
statistic on a few *shuffled surrogates* (random permutations of the series:
its values kept, every temporal dependence destroyed; Theiler et al. 1992),
whose spread is the tolerance:

- ``E2``: the series is *random* when its largest ``|E2(d) - 1|`` is within the
  largest seen on the surrogates (plus three of their spreads);
- the prediction ratio ``q(d) = E*(d) / P(d)``, ``P(d)`` the mean error of the
  persistence forecast ``x_{i+d tau} ~ x_{i+(d-1) tau}``: how much better the
  nearest neighbour on another orbit (outside the Theiler window) predicts one
  lag ahead than the present value does. It is about 1 for independent noise
  and about ``sqrt 2`` for a random walk (two independent increments against
  one), and well below 1 for a deterministic series. The series is *stochastic*
  when its ``q`` at Cao's dimension (the median over ``d`` if there is none)
  is not below the surrogates' best ``q`` (mean) minus three of their spreads.

The neighbour-based measures (D2, lambda1, K2) mean nothing on a stochastic
series; the pipeline leaves them out with this test's reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ground_station.analysis._common import check_positive_int
from ground_station.analysis.embedding import CaoResult, cao_embedding_dimension

__all__ = ["DeterminismResult", "determinism_test"]


@dataclass(frozen=True)
class DeterminismResult:
    """The verdict and the figures it rests on.

    Attributes
    ----------
    prediction_ratio : float
        ``q`` of the series at Cao's embedding dimension (the median over ``d``
        when there is none).
    surrogate_ratio, surrogate_sd : float
        Mean and spread of the surrogates' best ``q``.
    e2_deviation : float
        Largest ``|E2(d) - 1|`` of the series.
    e2_envelope : float
        Largest ``|E2(d) - 1|`` on the surrogates plus three spreads.
    random : bool
        E2 within the surrogates' envelope.
    stochastic : bool
        ``random``, or the neighbours predict no better than on the surrogates.
    surrogates : int
    reason : str
    """

    prediction_ratio: float
    surrogate_ratio: float
    surrogate_sd: float
    e2_deviation: float
    e2_envelope: float
    random: bool
    stochastic: bool
    surrogates: int
    reason: str


def _best(values: np.ndarray) -> float:
    v = values[np.isfinite(values)]
    return float(v.min()) if v.size else float("nan")


def _dev(e2: np.ndarray) -> float:
    v = e2[np.isfinite(e2)]
    return float(np.max(np.abs(v - 1.0))) if v.size else float("nan")


def determinism_test(
    x: np.ndarray,
    cao: CaoResult,
    theiler: int,
    n_surrogates: int = 3,
    seed: int = 0,
    max_points: int = 4000,
    max_dim: int = 5,
) -> DeterminismResult:
    """Judge ``cao`` (Cao's test of ``x``) against shuffled surrogates of ``x``.

    Parameters
    ----------
    x : array_like, shape (n,)
        The series ``cao`` was computed on.
    cao : CaoResult
        Cao's test of ``x`` (its lag and dimensions are reused).
    theiler : int
        The Theiler window ``cao`` used.
    n_surrogates : int
        Shuffled surrogates (each one Cao test; the spread needs at least 2).
    seed : int
        Seed of the permutations.
    max_points : int
        Reference points per Cao test.
    max_dim : int
        Both statistics are taken over ``d = 1 .. max_dim`` (the surrogates fill
        every dimension, where a k-d tree is slow; five is enough to see a
        deterministic series predict well).
    """
    n_surrogates = check_positive_int(n_surrogates, "n_surrogates", minimum=2)
    rng = np.random.default_rng(seed)
    x = np.asarray(x, dtype=float)
    max_dim = min(int(cao.dims[-1]), check_positive_int(max_dim, "max_dim"))
    q_s, dev_s = [], []
    for _ in range(n_surrogates):
        s = cao_embedding_dimension(rng.permutation(x), cao.lag, max_dim, theiler=theiler,
                                    max_points=max_points)
        q_s.append(_best(s.prediction_ratio))
        dev_s.append(_dev(s.E2))
    # the ratio where it counts: at the embedding dimension when Cao found one
    # (below it the neighbours are false), else the median over the dimensions
    # (the best of a few noisy values would flatter a random walk)
    at = cao.embedding_dim
    qs = cao.prediction_ratio[:max_dim]
    q = (float(cao.prediction_ratio[at - 1]) if at is not None and at <= max_dim
         else float(np.median(qs[np.isfinite(qs)])))
    dev = _dev(cao.E2[:max_dim])
    q_mean, q_sd = float(np.mean(q_s)), float(np.std(q_s, ddof=1))
    envelope = float(np.max(dev_s) + 3.0 * np.std(dev_s, ddof=1))
    random = bool(dev <= envelope)
    unpredictable = bool(q >= q_mean - 3.0 * q_sd)
    stochastic = random or unpredictable
    if random:
        reason = (f"E2 stays within {envelope:.3f} of 1 (largest departure {dev:.3f}), as on "
                  f"{n_surrogates} shuffled surrogates: indistinguishable from independent noise")
    elif unpredictable:
        reason = (f"the nearest neighbour predicts one lag ahead no better than the present value "
                  f"(prediction ratio {q:.2f}, shuffled surrogates {q_mean:.2f} +- {q_sd:.2f}): "
                  "stochastic, e.g. correlated noise or a random walk")
    else:
        reason = (f"the nearest neighbour predicts one lag ahead {1.0 / q:.3g} times better than "
                  f"the present value (prediction ratio {q:.3f}; shuffled surrogates "
                  f"{q_mean:.2f} +- {q_sd:.2f}): deterministic")
    return DeterminismResult(q, q_mean, q_sd, dev, envelope, random, stochastic,
                             n_surrogates, reason)
