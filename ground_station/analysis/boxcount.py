"""Box-counting dimension and the Tsonis minimum series length (thesis 4.2.1, eqs. 4.8, 4.9).

A point set scaled into the unit cube is covered with boxes of side
``eps = 2^-k``; with ``N(eps)`` the number of occupied boxes

    D0 = lim_{eps -> 0} ln N(eps) / ln(1/eps)                           (4.9)

estimated as the slope of ``log2 N`` against ``k`` over the straightest run.
Tsonis et al. (1993): estimating a dimension ``D`` from a series needs at least

    N_min = 10^(2 + 0.4 D)                                             (4.8)

samples, and here also at least ``sqrt(N_min)`` mean periods
(:func:`tsonis_min_orbits`). Applied to a time series, the set is its graph ``(t_i, x_i)``
(dimension between 1 for a smooth curve and 2 for one filling the plane).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ground_station.analysis._common import (
    AnalysisError,
    LogLogFit,
    as_series,
    best_linear_window,
)

__all__ = [
    "BoxCountingResult",
    "TsonisResult",
    "box_counting_dimension",
    "graph_points",
    "tsonis_check",
    "tsonis_min_length",
    "tsonis_min_orbits",
]


@dataclass(frozen=True)
class BoxCountingResult:
    """Occupied boxes per scale and the fitted dimension.

    Attributes
    ----------
    levels : ndarray of int
        ``k`` with box side ``2^-k``.
    counts : ndarray of int
        ``N(2^-k)``.
    fit : LogLogFit
        ``log2 N`` against ``k``.
    dimension : float
    """

    levels: np.ndarray
    counts: np.ndarray
    fit: LogLogFit
    dimension: float


def graph_points(x: np.ndarray) -> np.ndarray:
    """The graph ``(i / (n-1), x_i)`` of a series as an ``(n, 2)`` array."""
    x = as_series(x)
    return np.column_stack([np.linspace(0.0, 1.0, x.size), x])


def box_counting_dimension(
    points: np.ndarray, max_level: int | None = None, width: int | None = None
) -> BoxCountingResult:
    """Box-counting dimension of a point set (thesis eq. 4.9).

    Parameters
    ----------
    points : ndarray, shape (n, d)
        Each axis is scaled to ``[0, 1]`` independently (a constant axis is dropped).
    max_level : int, optional
        Finest level ``k`` tried (default 30). Counting stops earlier, at the
        first level where more than ``n / 4`` boxes are occupied: finer boxes
        would just count the points.
    width : int, optional
        Points of the straightest run fitted; default half of the levels, at least 3.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim == 1:
        pts = pts[:, None]
    if pts.ndim != 2 or pts.shape[0] < 16:
        raise AnalysisError(f"points must be an (n >= 16, d) array, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise AnalysisError("points must be finite")
    span = np.ptp(pts, axis=0)
    pts = pts[:, span > 0]
    if pts.shape[1] == 0:
        raise AnalysisError("all points coincide: the box-counting dimension is undefined")
    unit = (pts - pts.min(axis=0)) / span[span > 0]
    n = unit.shape[0]
    if max_level is None:
        max_level = 30
    levels, counts = [], []
    for k in range(0, max_level + 1):
        cells = np.minimum((unit * (1 << k)).astype(np.int64), (1 << k) - 1)
        occupied = np.unique(cells, axis=0).shape[0]
        levels.append(k)
        counts.append(occupied)
        if occupied > n / 4:
            break  # finer boxes just count points
    levels_a = np.array(levels)
    counts_a = np.array(counts)
    lx, ly = levels_a.astype(float), np.log2(counts_a.astype(float))
    valid = levels_a >= 1  # the single box at k = 0 says nothing about scaling
    if width is None:
        width = max(3, int(valid.sum()) // 2)
    fit = best_linear_window(lx, ly, valid, width, "k (box side 2^-k)", "log2 N")
    return BoxCountingResult(levels_a, counts_a, fit, fit.slope)


def tsonis_min_length(dimension: float) -> int:
    """``N_min = 10^(2 + 0.4 D)`` samples (Tsonis et al. 1993; thesis eq. 4.8)."""
    if not np.isfinite(dimension) or dimension < 0:
        raise AnalysisError(f"dimension must be a finite value >= 0, got {dimension}")
    return int(np.ceil(10.0 ** (2.0 + 0.4 * dimension)))


def tsonis_min_orbits(n_min: int) -> int:
    """Mean periods a record must span: ``ceil(sqrt(N_min))``.

    Eq. 4.8 counts points that explore the attractor. Samples of a finely
    sampled flow within one mean period lie on one stretch of one orbit and add
    no new visit to the rest of it, so a record long in samples can still be
    short in orbits (13 orbits of Lorenz at 100 samples per unit time pass
    eq. 4.8). Each orbit is taken as worth at most ``sqrt(N_min)`` independent
    points, so at least ``sqrt(N_min)`` orbits are asked for (16 at D = 1,
    26 at D = 2): a heuristic bound, stated as such.
    """
    return int(np.ceil(np.sqrt(n_min)))


@dataclass(frozen=True)
class TsonisResult:
    """Whether a series is long enough for dimension estimates.

    Attributes
    ----------
    box : BoxCountingResult
        Box counting of the series' graph.
    dimension : float
    n_min : int
        Eq. 4.8.
    n : int
        Samples available.
    orbits : float or None
        Mean periods in the record (None when no mean period was given).
    min_orbits : int
        :func:`tsonis_min_orbits` of ``n_min``.
    sufficient : bool
        ``n >= n_min`` and, when counted, ``orbits >= min_orbits``.
    """

    box: BoxCountingResult
    dimension: float
    n_min: int
    n: int
    orbits: float | None
    min_orbits: int
    sufficient: bool


def tsonis_check(
    x: np.ndarray, dimension: float | None = None, mean_period: float | None = None
) -> TsonisResult:
    """Box-count the graph of ``x``; compare its length with ``N_min`` (eqs. 4.8, 4.9).

    Parameters
    ----------
    x : array_like, shape (n,)
    dimension : float, optional
        Dimension to use in eq. 4.8 instead of the box-counting one (e.g. a
        correlation dimension measured later).
    mean_period : float, optional
        Mean period in samples; the record must then also span
        :func:`tsonis_min_orbits` of them.
    """
    x = as_series(x, min_length=16)
    box = box_counting_dimension(graph_points(x))
    d = box.dimension if dimension is None else float(dimension)
    n_min = tsonis_min_length(d)
    min_orbits = tsonis_min_orbits(n_min)
    orbits = None if mean_period is None or not mean_period > 0 else x.size / float(mean_period)
    enough = x.size >= n_min and (orbits is None or orbits >= min_orbits)
    return TsonisResult(box, d, n_min, x.size, orbits, min_orbits, bool(enough))
