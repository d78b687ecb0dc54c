"""Multiscale analysis of actuator records (thesis chapter 4; ``gcs analyze``).

One module per concept, pure functions on plain arrays, one result dataclass
per measure carrying the curve and the fit so it can be plotted:

- fundamental tests: :mod:`.stationarity` (sliding mean and lag-1
  autocorrelation), :mod:`.sampling` (PSD, noise floor, ``f_h``, Nyquist),
  :mod:`.fractality` (dilations, Table 4.1), :mod:`.boxcount` (box counting,
  Tsonis minimum length, eqs. 4.8-4.9);
- preliminaries: :mod:`.mutual_info` (lag, eq. 4.10, with a bias level from
  shuffled surrogates), :mod:`.embedding` (delay embedding, Cao's dimension,
  eqs. 4.13-4.15), :mod:`.determinism` (Cao's E2 and a prediction ratio against
  shuffled surrogates);
- measures: :mod:`.correlation` (Grassberger-Procaccia, eqs. 4.16-4.19),
  :mod:`.variance_fractal` (eqs. 4.20-4.22), :mod:`.lyapunov` (Rosenstein,
  eq. 4.23), :mod:`.entropy` (K2, eqs. 4.24-4.25), :mod:`.wavelet` (db8 RMS);
- :mod:`.pipeline` runs them in order on one series, :mod:`.result` holds what it
  found and says how each choice was made; :mod:`.study` compares leakage levels
  (Tables 4.3, 4.4); :mod:`.figures` draws the fits.

Neighbour searches use :class:`scipy.spatial.cKDTree`. Bad input raises
:class:`AnalysisError` (a :class:`~ground_station.errors.GcsError`).
"""

from ground_station.analysis._common import AnalysisError, LogLogFit
from ground_station.analysis.boxcount import (
    box_counting_dimension,
    graph_points,
    tsonis_check,
    tsonis_min_length,
)
from ground_station.analysis.correlation import correlation_dimension, correlation_sum
from ground_station.analysis.determinism import determinism_test
from ground_station.analysis.embedding import cao_embedding_dimension, delay_embed
from ground_station.analysis.entropy import correlation_entropy
from ground_station.analysis.fractality import dilation_table
from ground_station.analysis.lyapunov import max_lyapunov
from ground_station.analysis.mutual_info import mutual_information, optimum_lag
from ground_station.analysis.pipeline import (
    MEASURES,
    AnalysisOptions,
    AnalysisResult,
    analyze_series,
)
from ground_station.analysis.sampling import sampling_test
from ground_station.analysis.stationarity import sliding_stationarity
from ground_station.analysis.variance_fractal import variance_fractal_dimension
from ground_station.analysis.wavelet import wavelet_rms

__all__ = [
    "MEASURES",
    "AnalysisError",
    "AnalysisOptions",
    "AnalysisResult",
    "LogLogFit",
    "analyze_series",
    "box_counting_dimension",
    "cao_embedding_dimension",
    "correlation_dimension",
    "correlation_entropy",
    "correlation_sum",
    "delay_embed",
    "determinism_test",
    "dilation_table",
    "graph_points",
    "max_lyapunov",
    "mutual_information",
    "optimum_lag",
    "sampling_test",
    "sliding_stationarity",
    "tsonis_check",
    "tsonis_min_length",
    "variance_fractal_dimension",
    "wavelet_rms",
]
