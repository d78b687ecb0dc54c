"""Delay embedding and Cao's minimum embedding dimension (thesis 4.2.2, eqs. 4.13-4.15, Table 4.2).

Conventions: a scalar series ``x`` of ``n`` samples is embedded with lag
``tau`` (samples) in dimension ``m`` as the points
``y_i = (x_i, x_{i+tau}, ..., x_{i+(m-1)tau})``, ``i = 0 .. n-(m-1)tau-1``.

Cao (1997): with ``n(i, d)`` the nearest neighbour of ``y_i(d)`` (maximum norm),

    a(i, d) = ||y_i(d+1) - y_n(d+1)|| / ||y_i(d) - y_n(d)||          (4.13)
    E(d) = mean_i a(i, d),   E1(d) = E(d+1) / E(d)                    (4.14)
    E*(d) = mean_i |x_{i+d tau} - x_{n+d tau}|,  E2(d) = E*(d+1)/E*(d)  (4.15)

``E1`` stops changing beyond the minimum embedding dimension; ``E2`` stays near
1 for every ``d`` for a random series and departs from 1 for a deterministic one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ground_station.analysis._common import AnalysisError, as_series, check_positive_int

__all__ = ["CaoResult", "cao_embedding_dimension", "delay_embed", "nearest_neighbours"]


def delay_embed(x: np.ndarray, dim: int, lag: int) -> np.ndarray:
    """Delay vectors of ``x``: shape ``(n - (dim-1) lag, dim)``, a view where possible.

    Parameters
    ----------
    x : array_like, shape (n,)
        The series.
    dim : int
        Embedding dimension ``m >= 1``.
    lag : int
        Delay ``tau >= 1`` in samples.
    """
    x = as_series(x)
    dim = check_positive_int(dim, "dim")
    lag = check_positive_int(lag, "lag")
    span = (dim - 1) * lag
    if x.size <= span:
        raise AnalysisError(
            f"a series of {x.size} samples is too short to embed in dimension {dim} "
            f"with lag {lag} (needs more than {span})"
        )
    windows = np.lib.stride_tricks.sliding_window_view(x, span + 1)
    return windows[:, ::lag]


def nearest_neighbours(
    points: np.ndarray,
    theiler: int = 0,
    p: float = np.inf,
    rtol: float = 1e-9,
    query: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest neighbour of every point, excluding points within ``theiler`` samples and twins.

    A k-d tree query for the ``2 theiler + 2`` nearest points always contains
    one that is more than ``theiler`` samples away in time (at most ``2 theiler + 1``
    indices are that close); the tree is asked for 16 first and again, four
    times as many, only for the points still without one. Twins, at a
    distance below ``rtol`` times the extent of the cloud (repeated values of a
    quantised signal, exact repeats of a periodic one), are skipped too: their
    ratios of distances are round-off. A point left without a neighbour gets
    index -1.

    Parameters
    ----------
    points : ndarray, shape (n, d)
        Delay vectors in time order (all of them are candidate neighbours).
    theiler : int
        Candidates within this many samples of a point are not its neighbours.
    p : float
        Minkowski norm (``inf``: maximum norm).
    rtol : float
        Twins: closer than ``rtol`` times the extent of the cloud.
    query : ndarray of int, optional
        Indices of the points whose neighbours are wanted (default all).

    Returns
    -------
    index : ndarray of int, shape (len(query),)
        Neighbour index or -1.
    distance : ndarray, shape (len(query),)
        Distance to it (``inf`` when none).
    """
    n = points.shape[0]
    tree = cKDTree(points)
    tiny = rtol * float(np.max(np.ptp(points, axis=0)))
    query = np.arange(n) if query is None else np.asarray(query, dtype=np.int64)
    index = np.full(query.size, -1, dtype=np.int64)
    distance = np.full(query.size, np.inf)
    pending = np.arange(query.size)  # positions in `query`
    # start small: most points have a neighbour on another orbit among their first
    # few answers; only the points whose answers all lie in the window (or are
    # twins) are asked again, for four times as many, until 2 w + 2 guarantee one
    k = min(n, 16)
    while pending.size:
        dist, idx = tree.query(points[query[pending]], k=k, p=p)
        dist = dist.reshape(pending.size, k)
        idx = idx.reshape(pending.size, k)
        ok = (np.abs(idx - query[pending][:, None]) > theiler) & (dist > tiny) & (idx < n)
        has = ok.any(axis=1)
        first = np.argmax(ok, axis=1)
        rows = np.flatnonzero(has)
        index[pending[rows]] = idx[rows, first[rows]]
        distance[pending[rows]] = dist[rows, first[rows]]
        pending = pending[~has]
        if k >= n:
            break
        k = min(n, 4 * k)
    return index, distance


@dataclass(frozen=True)
class CaoResult:
    """Cao's test for dimensions ``d = 1 .. max_dim``.

    Attributes
    ----------
    dims : ndarray of int
        ``d`` for which ``E1(d)``, ``E2(d)`` are given.
    E1, E2 : ndarray
        Eqs. 4.14, 4.15.
    embedding_dim : int or None
        The dimension chosen: the first ``d`` where ``E1`` has reached ``threshold``
        and stays on a plateau (within ``plateau_tol`` per step and above the
        threshold) for the next ``plateau_len - 1`` dimensions. None when ``E1``
        never saturates within ``max_dim`` (see ``reason``).
    saturated : bool
        True when such a plateau was found.
    lag : int
        The delay used.
    prediction_ratio : ndarray
        ``E*(d)`` over the mean persistence error ``|x_{i+d tau} - x_{i+(d-1) tau}|``:
        how much better the nearest neighbour predicts one lag ahead than the
        present value does (about 1 for noise, ``sqrt 2`` for a random walk, well
        below 1 for a deterministic series).
    reason : str
        How the dimension was chosen, or why none was.
    """

    dims: np.ndarray
    E1: np.ndarray
    E2: np.ndarray
    embedding_dim: int | None
    saturated: bool
    lag: int
    prediction_ratio: np.ndarray
    reason: str


def plateau_start(
    e1: np.ndarray, threshold: float, tol: float, length: int
) -> int | None:
    """Index of the first ``E1`` value that starts a plateau of ``length`` points.

    A plateau: every value at or above ``threshold`` and consecutive values
    within ``tol`` of each other.
    """
    for i in range(e1.size - length + 1):
        run = e1[i : i + length]
        if np.all(run >= threshold) and np.all(np.abs(np.diff(run)) <= tol):
            return i
    return None


def cao_embedding_dimension(
    x: np.ndarray,
    lag: int,
    max_dim: int = 10,
    threshold: float = 0.9,
    theiler: int = 0,
    plateau_tol: float = 0.05,
    plateau_len: int = 3,
    max_points: int = 4000,
) -> CaoResult:
    """Cao's minimum embedding dimension (thesis eqs. 4.13-4.15), chosen from a plateau.

    Parameters
    ----------
    x : array_like, shape (n,)
        The series.
    lag : int
        Delay in samples (e.g. from :func:`~ground_station.analysis.mutual_info.optimum_lag`).
    max_dim : int
        Largest ``d`` for which ``E1(d)`` is computed (needs embeddings up to ``max_dim + 2``).
    threshold : float
        ``E1`` level taken as "stopped changing" (Cao's plateau is 1).
    theiler : int
        Neighbours closer than this in time are not used.
    plateau_tol, plateau_len : float, int
        ``E1`` must stay within ``plateau_tol`` per step over ``plateau_len`` dimensions.
    max_points : int
        Reference points (evenly thinned beyond); every point stays a candidate
        neighbour, so only the averages of eqs. 4.14-4.15 are over fewer terms.
    """
    x = as_series(x, min_length=10)
    lag = check_positive_int(lag, "lag")
    max_dim = check_positive_int(max_dim, "max_dim")
    n_use = x.size - (max_dim + 1) * lag  # the last embedding must still exist for every i
    if n_use < 10:
        raise AnalysisError(
            f"a series of {x.size} samples is too short for Cao's test up to dimension "
            f"{max_dim + 2} with lag {lag}"
        )
    E = np.empty(max_dim + 1)
    Estar = np.empty(max_dim + 1)
    persist = np.empty(max_dim + 1)
    refs = np.arange(0, n_use, max(1, int(np.ceil(n_use / max_points))))
    for d in range(1, max_dim + 2):
        Y = delay_embed(x, d, lag)[:n_use]
        nn, dist = nearest_neighbours(Y, theiler, query=refs)
        ok = nn >= 0
        if not ok.any():
            raise AnalysisError(
                f"no point has a distinct neighbour in dimension {d}: the series is constant "
                "or repeats exactly"
            )
        i = refs[ok]
        j = nn[ok]
        # the (d+1)-th coordinate of both points; the max-norm in d+1 is the max of
        # the distance in d and that coordinate's gap
        gap = np.abs(x[i + d * lag] - x[j + d * lag])
        a = np.maximum(dist[ok], gap) / dist[ok]
        E[d - 1] = a.mean()
        Estar[d - 1] = gap.mean()
        persist[d - 1] = np.mean(np.abs(x[i + d * lag] - x[i + (d - 1) * lag]))
    E1 = E[1:] / E[:-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        E2 = Estar[1:] / Estar[:-1]
        ratio = Estar[:-1] / persist[:-1]
    dims = np.arange(1, max_dim + 1)
    start = plateau_start(E1, threshold, plateau_tol, plateau_len)
    if start is None:
        reason = (f"E1 never saturates up to d = {max_dim} (E1 = "
                  + ", ".join(f"{v:.2f}" for v in E1)
                  + f"; a plateau of {plateau_len} values >= {threshold} is needed): "
                  "no finite embedding dimension, as for noise, or too short a series")
        return CaoResult(dims, E1, E2, None, False, lag, ratio, reason)
    m = int(dims[start])
    reason = (f"E1 reaches {E1[start]:.2f} at d = {m} and stays on a plateau "
              f"(within {plateau_tol} per step) up to d = {m + plateau_len - 1}")
    return CaoResult(dims, E1, E2, m, True, lag, ratio, reason)
