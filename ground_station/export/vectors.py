"""Check vectors of an export: the engine's own closed-loop run of the exported controller.

The export folder carries ``check_in.txt`` (``ref_um pos_um`` per tick) and
``check_out.txt`` (the engine's valve command per tick, uV), so ``make check``
on the user's machine compares the compiled C with the engine bit for bit.
The run is :func:`firmware_sim.engine.simulate` on the default plant with the
controller the export was built from, the reference a sequence of integer-um
steps: 5 mm (not saturating), then +150 mm and -150 mm swings that saturate the
valve, so the anti-windup is exercised.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ground_station.export.sources import ControllerSource
from ground_station.export.tables import engine_setup

__all__ = ["CheckVectors", "uv_from_q40", "check_vectors", "STEPS_UM"]

#: (level um, seconds held) of the check reference
STEPS_UM = ((5000, 1.0), (150000, 1.5), (-150000, 1.5))


def uv_from_q40(u_q40) -> np.ndarray:
    """Valve commands V Q40 -> uV as ``ctl_fx_step`` returns them: ``round(u 15625 / 2^34)``.

    Round half up, in exact integers (what the C does with ``fx_asr``).
    """
    u = np.asarray(u_q40, dtype=np.int64)
    return (u * 15625 + (1 << 33)) >> 34


def q40_from_volts(u_v) -> np.ndarray:
    """A record's ``u`` column (V, float64 ``u_q40 / 2^40``) back to V Q40, exactly."""
    u = np.asarray(u_v, dtype=np.float64) * 2.0**40
    q = np.round(u)
    if not np.array_equal(q, u):
        raise ValueError("u column is not a whole number of 2^-40 V: not an engine record")
    return q.astype(np.int64)


@dataclass(frozen=True)
class CheckVectors:
    """``ref_um``, ``pos_um`` (int32 per tick) and the engine's ``u_uv`` and ``u_q40``."""

    ref_um: np.ndarray
    pos_um: np.ndarray
    u_q40: np.ndarray

    @property
    def u_uv(self) -> np.ndarray:
        """Valve commands in uV."""
        return uv_from_q40(self.u_q40)

    def n_at_limit(self, u_max_q40: int) -> int:
        """Ticks whose command sits on the valve limit."""
        return int(np.count_nonzero(np.abs(self.u_q40) >= u_max_q40))

    def input_text(self) -> str:
        """``check_in.txt``."""
        return "".join(f"{r} {p}\n" for r, p in zip(self.ref_um.tolist(), self.pos_um.tolist(),
                                                     strict=True))

    def output_text(self) -> str:
        """``check_out.txt``."""
        return "".join(f"{v}\n" for v in self.u_uv.tolist())


def _um(column: np.ndarray, what: str) -> np.ndarray:
    um = np.round(np.asarray(column) * 1e6)
    if np.max(np.abs(um * 1e-6 - column), initial=0.0) > 1e-12:
        raise ValueError(f"{what} is not a whole number of um")
    return um.astype(np.int64)


def check_vectors(source: ControllerSource) -> CheckVectors:
    """Run the engine on :data:`STEPS_UM` with ``source``'s controller; its inputs and commands."""
    from firmware_sim.control.fixedpoint import POS_SCALE
    from firmware_sim.engine import simulate

    ref = np.concatenate([np.full(int(round(s * 1000)), lvl * 1e-6) for lvl, s in STEPS_UM])
    # the special profile takes r - y of a "source record": y = 0 gives ref itself
    setup = engine_setup(source, profile=5, duration=ref.size / 1000.0,
                         special=(ref, np.zeros_like(ref)), envelope=(1.0, 3600.0))
    cols = simulate(setup).columns()
    ref_um, pos_um = _um(cols["r"], "reference"), _um(cols["y"], "position")
    # the C gets ref_um 2^32: the engine's round(r POS_SCALE) must be exactly that
    if not np.array_equal(np.round(cols["r"] * POS_SCALE), ref_um * 2.0**32):
        raise ValueError("check reference does not map to whole um in Q32")
    return CheckVectors(ref_um, pos_um, q40_from_volts(cols["u"]))
