"""The chapter-5 matrix and one run's specification.

Controllers, and cases (plant settings x reference).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from ground_station.controller_params import gain_params, prefilter_params
from ground_station.errors import GcsError
from shared import thesis, wire

__all__ = [
    "BAND",
    "CASES",
    "CONTROLLERS",
    "Case",
    "ControllerSpec",
    "HOLD",
    "PROFILE_NAMES",
    "QUICK_CASES",
    "RunSpec",
    "THESIS_GAINS",
    "build_matrix",
    "parse_gains",
]


#: FOPID gains [Kp, Ki, Kd, lambda, mu] of thesis eq. 5.54 (IFT, chapter 5)
THESIS_GAINS: tuple[float, float, float, float, float] = thesis.FOPID_BASE


#: RUN_EXPERIMENT profile ids used here (shared.wire.PROFILES)
#: the reference profiles the matrix uses (names as the wire has them)
PROFILE_NAMES = {pid: wire.PROFILES[pid] for pid in (0, 1, 2, 3)}


# The band used for settling (2 %) and the encoder count as its floor: the 2 % band
# of a small random step is narrower than one count and could never be met.
BAND = 0.02


# A run has settled only if the band then holds for the last 20 % of the window:
# a limit cycle wider than the band, caught inside it at the last sample, has not.
HOLD = 0.2


@dataclass(frozen=True)
class ControllerSpec:
    """How a controller is selected on the firmware.

    Attributes
    ----------
    mode : int
        CTL_MODE (0 FOPID, 1 QFT, 2 PID).
    prefilter : tuple or None
        ``(k, zeros, poles)`` of the prefilter ``k prod(s+z)/prod(s+p)``
        (PF_* parameters, a value 13 meaning (s+13)), or None for PF_ENABLE 0.
    uses_gains : bool
        Whether the FOPID_* gains are uploaded for this controller.
    """

    mode: int
    prefilter: tuple[float, tuple[float, ...], tuple[float, ...]] | None
    uses_gains: bool = False


#: The controllers compared. The FOPID of chapter 5 is run as designed by IFT,
#: without a prefilter (the prefilter of eq. 6.18 belongs to the chapter-6 FTC);
#: the QFT controller with its own prefilter 23(s+13)/((s+7.5)(s+40)) (eq. 4.2);
#: the PID is the firmware's PID tuned for the nominal plant (CTL_MODE 2,
#: docs/control.md), without a prefilter.
CONTROLLERS: dict[str, ControllerSpec] = {
    "fopid": ControllerSpec(mode=0, prefilter=None, uses_gains=True),
    "qft": ControllerSpec(mode=1, prefilter=(23.0, (13.0,), (7.5, 40.0))),
    "pid": ControllerSpec(mode=2, prefilter=None),
}


@dataclass(frozen=True)
class Case:
    """One plant setting and reference of the matrix.

    Attributes
    ----------
    name : str
        Case id, unique in the matrix (``spring_45``, ``contact``...).
    kind : str
        ``step``, ``multistep``, ``sine``, ``load_step`` or ``load_sine`` (how it is analysed).
    figure : str
        The thesis figure this case mirrors.
    profile : int
        RUN_EXPERIMENT profile (0 step, 1 alternating, 2 random, 3 sine).
    amplitude_m, duration_s : float
        Reference amplitude (m) and experiment length (s).
    spring_kn_m, gap_m, mass_add_kg, slaves
        SIM_KEXT (kN/m here, N/m on the wire), SIM_GAP (m), SIM_MASS_ADD (kg), SIM_SLAVES.
    load_mode, load_amp_n, load_freq_hz, load_t0_s
        SIM_LOAD_MODE (0 none, 1 step, 2 sine), SIM_LOAD_AMP (N), SIM_LOAD_FREQ (Hz),
        SIM_LOAD_T0 (s).
    """

    name: str
    kind: str
    figure: str
    profile: int = 0
    amplitude_m: float = 5e-3
    duration_s: float = 5.0
    spring_kn_m: float = 80.0
    gap_m: float = 0.0
    mass_add_kg: float = 0.0
    slaves: int = 0
    load_mode: int = 0
    load_amp_n: float = 0.0
    load_freq_hz: float = 1.0
    load_t0_s: float = 0.0

    def __post_init__(self) -> None:
        kinds = ("step", "multistep", "sine", "load_step", "load_sine")
        if self.kind not in kinds:
            raise ValueError(f"Case.kind must be one of {kinds}, got {self.kind!r}")
        if self.profile not in PROFILE_NAMES:
            raise ValueError(
                f"Case.profile must be one of {sorted(PROFILE_NAMES)}, got {self.profile}"
            )
        if self.kind.startswith("load") and not 0 < self.load_t0_s < self.duration_s:
            raise ValueError(
                f"Case {self.name}: load_t0_s must lie inside the run (0, {self.duration_s}), "
                f"got {self.load_t0_s}"
            )


_STEP_FIGS = "Figs. 5.7-5.11"


#: The full matrix of issue 9 (each case run for every controller).
CASES: tuple[Case, ...] = (
    Case("spring_45", "step", _STEP_FIGS, spring_kn_m=45.0),
    Case("spring_80", "step", _STEP_FIGS, spring_kn_m=80.0),
    Case("spring_160", "step", _STEP_FIGS, spring_kn_m=160.0),
    Case("mass_10", "step", _STEP_FIGS, mass_add_kg=10.0),
    Case("mass_25", "step", _STEP_FIGS, mass_add_kg=25.0),
    Case("slaves_1", "step", _STEP_FIGS, slaves=1),
    Case("slaves_2", "step", _STEP_FIGS, slaves=2),
    Case("alternating", "multistep", _STEP_FIGS, profile=1, duration_s=8.0),
    Case("random", "multistep", _STEP_FIGS, profile=2, duration_s=8.0),
    Case("sine", "sine", _STEP_FIGS, profile=3, duration_s=6.0),
    Case("contact", "step", "Fig. 5.12", amplitude_m=30e-3, gap_m=0.02),
    Case("load_step", "load_step", "Fig. 5.14", duration_s=6.0,
         load_mode=1, load_amp_n=6000.0, load_t0_s=2.0),
    Case("load_sine", "load_sine", "Fig. 5.15", duration_s=6.0,
         load_mode=2, load_amp_n=6000.0, load_freq_hz=1.0, load_t0_s=2.0),
)


#: The reduced matrix of ``--quick`` (CI): nominal step, sudden contact, step load, short.
QUICK_CASES: tuple[Case, ...] = (
    Case("spring_80", "step", _STEP_FIGS, duration_s=3.0),
    Case("contact", "step", "Fig. 5.12", amplitude_m=30e-3, gap_m=0.02, duration_s=3.0),
    Case("load_step", "load_step", "Fig. 5.14", duration_s=3.0,
         load_mode=1, load_amp_n=6000.0, load_t0_s=1.5),
)


@dataclass(frozen=True)
class RunSpec:
    """One run of the matrix: a case with a controller.

    Attributes
    ----------
    index : int
        Position in the matrix (results come back in this order).
    case : Case
    controller : str
        Key of :data:`CONTROLLERS`.
    gains : tuple of 5 floats or None
        FOPID gains uploaded for this run; None keeps the firmware's current gains.
    seed : int
        Experiment seed (random steps, sensor noise).
    """

    index: int
    case: Case
    controller: str
    gains: tuple[float, ...] | None
    seed: int = 0

    def params(self) -> dict[str, float]:
        """Every parameter this run sets, in the order they are sent."""
        ctl = CONTROLLERS[self.controller]
        c = self.case
        out: dict[str, float] = {"CTL_MODE": float(ctl.mode)}
        if ctl.uses_gains and self.gains is not None:
            out.update(gain_params(self.gains))
        out.update(prefilter_params(ctl.prefilter))
        out.update({
            "SIM_KEXT": c.spring_kn_m * 1e3,
            "SIM_GAP": c.gap_m,
            "SIM_MASS_ADD": c.mass_add_kg,
            "SIM_SLAVES": float(c.slaves),
            "SIM_LOAD_MODE": float(c.load_mode),
            "SIM_LOAD_AMP": c.load_amp_n,
            "SIM_LOAD_FREQ": c.load_freq_hz,
            "SIM_LOAD_T0": c.load_t0_s,
            "SIM_LEAK_KI": 0.0,  # a healthy actuator: chapter 5 has no leakage
            "SIM_SEED": float(self.seed),
        })
        return out


def parse_gains(text: str | None) -> tuple[float, ...] | None:
    """Parse ``--gains``: ``"Kp,Ki,Kd,lam,mu"``, ``"thesis"`` (eq. 5.54) or ``"current"``.

    Parameters
    ----------
    text : str or None
        The option's value; None means ``thesis``.

    Returns
    -------
    tuple of 5 floats or None
        The gains, or None for ``current`` (keep the firmware's FOPID_*).

    Raises
    ------
    GcsError
        When the text is none of those forms or a gain is not a finite number >= 0.
    """
    if text is None or text.strip().lower() == "thesis":
        return THESIS_GAINS
    if text.strip().lower() == "current":
        return None
    parts = [p for p in text.replace(" ", "").split(",") if p]
    try:
        gains = tuple(float(p) for p in parts)
    except ValueError:
        gains = ()
    if len(gains) != 5 or not all(math.isfinite(g) and g >= 0 for g in gains):
        raise GcsError(
            "--gains: expected five finite numbers >= 0 'Kp,Ki,Kd,lambda,mu', "
            f"'thesis' or 'current', got {text!r}"
        )
    return gains


def build_matrix(
    *,
    quick: bool = False,
    controllers: Sequence[str] | None = None,
    cases: Sequence[str] | None = None,
    gains: tuple[float, ...] | None = THESIS_GAINS,
    seed: int = 0,
) -> list[RunSpec]:
    """The runs of the study, case after case, every controller per case.

    Parameters
    ----------
    quick : bool
        Use :data:`QUICK_CASES` instead of :data:`CASES`.
    controllers : sequence of str, optional
        Subset of :data:`CONTROLLERS` (default all, in their order).
    cases : sequence of str, optional
        Subset of the case names (default all).
    gains : tuple of 5 floats or None
        FOPID gains; None keeps the firmware's current ones.
    seed : int
        Seed of every run.

    Returns
    -------
    list of RunSpec
        Indexed 0, 1, ... in run order.

    Raises
    ------
    GcsError
        On an unknown controller or case name (the message lists the valid ones).
    """
    pool = QUICK_CASES if quick else CASES
    ctl_names = list(CONTROLLERS) if controllers is None else list(controllers)
    for name in ctl_names:
        if name not in CONTROLLERS:
            raise GcsError(f"unknown controller {name!r}; expected one of {list(CONTROLLERS)}")
    by_name = {c.name: c for c in pool}
    chosen = list(pool) if cases is None else []
    for name in cases or ():
        if name not in by_name:
            raise GcsError(f"unknown case {name!r}; expected one of {list(by_name)}")
        chosen.append(by_name[name])
    if not chosen or not ctl_names:
        raise GcsError("the matrix is empty: give at least one case and one controller")
    specs: list[RunSpec] = []
    for case in chosen:
        for ctl in ctl_names:
            specs.append(RunSpec(len(specs), case, ctl, gains, seed))
    return specs
