"""The integer tables of an export, taken from the engine's own realisations.

The prefilter, controller, synthetic-error gain and valve limit are built by
:func:`firmware_sim.engine.make_setup` from the source's parameters, i.e. by
the code the firmware runs, and only then read out as integers: the export
cannot drift from the engine by rebuilding anything itself.

A section row is ``q = [b0, b1, b2, na1, na2]`` (Q31 mantissas, value
``q 2^(shift-31)``), ``shift`` and ``order``; a branch row is the section range
``[first, end)``, the gain ``m 2^(e-31)`` and ``integ`` (held by the
anti-windup). Formats as in :mod:`firmware_sim.control.fixedpoint`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ground_station.export.sources import ControllerSource, controller_kwargs

__all__ = ["Section", "Branch", "Cascade", "FxController", "build_fx", "engine_setup"]


@dataclass(frozen=True)
class Section:
    """One direct-form-I section: Q31 ``q = [b0, b1, b2, na1, na2]``, post ``shift``, ``order``."""

    q: tuple[int, int, int, int, int]
    shift: int
    order: int


@dataclass(frozen=True)
class Branch:
    """Sections ``first..end-1`` in series, then the gain ``m 2^(e-31)``; ``integ``: held."""

    first: int
    end: int
    m: int
    e: int
    integ: bool


@dataclass(frozen=True)
class Cascade:
    """A realisation's integer tables (a parallel sum of branches of sections)."""

    kind: str
    sections: tuple[Section, ...]
    branches: tuple[Branch, ...]
    info: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_realization(cls, real) -> Cascade:
        """Read a :class:`firmware_sim.control.fixedpoint.Realization` out as plain ints."""
        used = max((int(b[1]) for b in real.br), default=0)
        secs = tuple(Section(tuple(int(v) for v in row[:5]), int(row[5]), int(row[6]))
                     for row in real.sec[:used])
        brs = tuple(Branch(int(b[0]), int(b[1]), int(b[2]), int(b[3]), bool(b[4]))
                    for b in real.br)
        return cls(real.kind, secs, brs, dict(real.info))


@dataclass(frozen=True)
class FxController:
    """Everything the C step needs, as integers, and what it was built from.

    Attributes
    ----------
    prefilter, controller : Cascade
        ``r -> r_f`` (um Q32 -> um Q32) and ``e_c -> u`` (um Q32 -> V Q40).
    es_m, es_e : int
        Synthetic-error gain ``-esyn/100`` as ``m 2^(e-31)``.
    u_max_q40 : int
        Valve limit, V Q40 (``round(u_max 2^40)``, as the engine).
    u_max_v : float
        The same in volts.
    kwargs : dict
        The controller's ``make_setup`` arguments (mode, gains, wb, wh, m_prime,
        prefilter, esyn_pct).
    source : ControllerSource
    """

    prefilter: Cascade
    controller: Cascade
    es_m: int
    es_e: int
    u_max_q40: int
    u_max_v: float
    kwargs: dict[str, Any]
    source: ControllerSource

    @property
    def mode(self) -> int:
        """0 FOPID, 1 QFT, 2 PID."""
        return int(self.kwargs["mode"])


def engine_setup(source: ControllerSource, **run):
    """``make_setup`` for ``source``'s controller and the run settings ``run``.

    ``run`` takes ``make_setup``'s other arguments (profile, amplitude, duration,
    plant, envelope, leak_ki, ...).
    """
    from firmware_sim.engine import make_setup

    kw = controller_kwargs(source)
    return make_setup(**kw, **run)


def build_fx(source: ControllerSource) -> FxController:
    """The integer tables of ``source``'s controller, as the engine builds them."""
    from firmware_sim.control.fixedpoint import VOLT_SCALE, quantize_gain
    from firmware_sim.plant.config import P_U_MAX

    setup = engine_setup(source, duration=0.001)
    u_max = float(setup.plant[P_U_MAX])
    if not 0.0 < u_max <= 10.0:
        raise ValueError(f"valve limit u_max: expected 0 < V <= 10 (the C API returns +-10 V "
                         f"at most), got {u_max!r}")
    # the engine's own expressions (Experiment.__init__ and _run)
    es_m, es_e = quantize_gain(-setup.esyn_pct / 100.0)
    return FxController(
        prefilter=Cascade.from_realization(setup.prefilter),
        controller=Cascade.from_realization(setup.controller),
        es_m=int(es_m),
        es_e=int(es_e),
        u_max_q40=int(round(u_max * VOLT_SCALE)),
        u_max_v=u_max,
        kwargs=controller_kwargs(source),
        source=source,
    )
