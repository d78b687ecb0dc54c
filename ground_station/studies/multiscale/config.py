"""Settings of the chapter-4 multiscale study (thesis Tables 4.2-4.4) and the thesis's levels."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ground_station.analysis._common import AnalysisError
from ground_station.analysis.pipeline import AnalysisOptions

__all__ = ["LEVEL_NAMES", "StudyConfig", "THESIS_LEVELS_LPM"]


LEVEL_NAMES = ("NL", "SL", "ML", "LL")


#: leakage of the rig's four levels (thesis ch. 4), L/min
THESIS_LEVELS_LPM = (0.09, 0.22, 0.65, 1.19)


@dataclass(frozen=True)
class StudyConfig:
    """Settings of the chapter-4 study.

    Attributes
    ----------
    levels_lpm : tuple of float
        Target leakage per level, L/min (NL first).
    names : tuple of str
        Level names.
    repeats : int
        Runs per level.
    profile : int
        RUN_EXPERIMENT profile (3 sine: the pressure keeps moving, so P1 is a
        stationary, broadband-enough series to analyse).
    amplitude, duration : float
        Reference amplitude (m) and run length (s).
    spring_k : float
        The plant's spring (N/m, SIM_KEXT default), for the K_i first guess.
    column : str
        Record column analysed.
    t_skip : float
        Seconds dropped at the start of each record (start-up transient).
    seed0 : int
    options : AnalysisOptions
    """

    levels_lpm: tuple[float, ...] = THESIS_LEVELS_LPM
    names: tuple[str, ...] = LEVEL_NAMES
    repeats: int = 3
    profile: int = 3
    amplitude: float = 0.005
    duration: float = 10.0
    spring_k: float = 80e3
    column: str = "P1"
    t_skip: float = 0.5
    seed0: int = 1
    options: AnalysisOptions = field(default_factory=AnalysisOptions)

    def __post_init__(self) -> None:
        if len(self.levels_lpm) != len(self.names) or len(self.levels_lpm) < 2:
            raise AnalysisError(
                f"need at least 2 levels with one name each, got {len(self.levels_lpm)} levels "
                f"and {len(self.names)} names"
            )
        if any(not np.isfinite(q) or q <= 0 for q in self.levels_lpm):
            raise AnalysisError(f"leakage levels must be > 0 L/min, got {self.levels_lpm}")
        if self.repeats < 1:
            raise AnalysisError(f"repeats must be >= 1, got {self.repeats}")
        if not self.duration > self.t_skip + 1.0:
            raise AnalysisError(
                f"duration must exceed t_skip + 1 s ({self.t_skip + 1.0}), got {self.duration}"
            )

    @classmethod
    def quick(cls) -> StudyConfig:
        """The CI study: one run per level, 2.5 s, reduced analysis."""
        return cls(repeats=1, duration=2.5, options=AnalysisOptions.quick())
