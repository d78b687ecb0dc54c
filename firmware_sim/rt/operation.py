"""What the realtime loop does between experiments, from the parameter table (pure).

Operation is an endless experiment built the way every experiment is built: the
controller, prefilter, plant configuration, monitor and safety envelope come from
:func:`firmware_sim.node.run_setup.setup_kwargs` and :func:`firmware_sim.engine.make_setup`
with the present parameters, so the loop runs between experiments exactly the
controller an experiment would start with. What operation adds:

* the **operation reference** (``OPS_PROFILE``, ``OPS_AMP`` m, ``OPS_PERIOD`` s):
  0 holds the position the piston is at; 1..4 repeat one period of that
  RUN_EXPERIMENT profile, scaled so that the profile's own period is
  ``OPS_PERIOD`` (:func:`reference_period`);
* the **faults as schedules from now** (:func:`leak_args`, :func:`load_args`): a new
  SIM_LEAK_* setting moves the seal's K_i from its present value to ``SIM_LEAK_KI``,
  starting ``SIM_LEAK_T0`` s after the setting arrives, as a step (``SIM_LEAK_RAMP``
  0) or over ``SIM_LEAK_RAMP`` s; a new SIM_LOAD_* setting starts the load schedule of
  :func:`~firmware_sim.plant.schedules.load_schedule` with ``SIM_LOAD_T0`` counted
  from the setting; the other SIM_* (spring, gap, extra mass, slaves and their
  friction, supply pressure, noise) are the plant configuration, swapped at the
  next tick.

:data:`GROUPS` says which part of the operation a parameter changes, so a set
rebuilds only that part.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np

from firmware_sim.plant import TICK
from firmware_sim.references import alternating_step, random_step, sine, variable_step

__all__ = [
    "GROUPS",
    "OPS_PROFILES",
    "groups_of",
    "leak_args",
    "load_args",
    "operation_setup",
    "reference_period",
]

#: OPS_PROFILE -> name (0 holds the present position; 1..4 are RUN_EXPERIMENT's)
OPS_PROFILES = {0: "hold", 1: "alternating_step", 2: "random_step", 3: "sine",
                4: "variable_step"}
#: random-step levels per period, variable-step holds per period (its whole sequence)
_RANDOM_LEVELS = 4
_VARIABLE_HOLDS = 8

#: parameter -> the part of the operation it changes
GROUPS: dict[str, str] = {
    **{name: "controller" for name in ("CTL_MODE", "OUST_M", "OUST_WB", "OUST_WH")},
    **{f"FOPID_{g}": "controller" for g in ("KP", "KI", "KD", "LAM", "MU")},
    **{name: "controller" for name in ("PF_ENABLE", "PF_K", "PF_NZ", "PF_NP")},
    **{f"PF_{c}{i}": "controller" for c in "ZP" for i in range(1, 5)},
    **{name: "plant" for name in ("SIM_KEXT", "SIM_GAP", "SIM_MASS_ADD", "SIM_SLAVES",
                                  "SIM_PS", "SIM_NOISE")},
    "SIM_SEED": "seed",
    **{name: "leak" for name in ("SIM_LEAK_KI", "SIM_LEAK_T0", "SIM_LEAK_RAMP")},
    **{name: "load" for name in ("SIM_LOAD_MODE", "SIM_LOAD_AMP", "SIM_LOAD_FREQ",
                                 "SIM_LOAD_T0")},
    **{name: "monitor" for name in ("LKM_ENABLE", "LKM_LEVEL", "LKM_WIN")},
    **{name: "envelope" for name in ("SUP_ERR_MAX", "SUP_SAT_MAX")},
    **{name: "reference" for name in ("OPS_PROFILE", "OPS_AMP", "OPS_PERIOD")},
}
#: the groups that are faults injected into the simulated plant (said so on the link)
FAULT_GROUPS = frozenset({"plant", "leak", "load", "seed"})


def groups_of(names: Iterable[str]) -> list[str]:
    """The operation parts the parameters ``names`` change, in a fixed order."""
    wanted = {GROUPS[n] for n in names if n in GROUPS}
    order = ("controller", "plant", "seed", "leak", "load", "monitor", "envelope",
             "reference")
    return [g for g in order if g in wanted]


def operation_setup(params: Mapping[str, float]):
    """The experiment setup the operation runs with (one tick long: only its parts count).

    Returns an :class:`firmware_sim.engine.ExperimentSetup`: its ``controller``,
    ``prefilter``, ``plant`` (+ ``n_sub``), ``monitor``, ``envelope`` and ``mode``.
    """
    from firmware_sim import engine
    from firmware_sim.node.run_setup import run_args, setup_kwargs

    args = run_args((0, 0.0, TICK, 0.0, 0, 0, math.nan))
    return engine.make_setup(**setup_kwargs(dict(params), args))


def reference_period(profile: int, amplitude: float, period: float) -> np.ndarray:
    """One period of operation reference ``profile`` at 1 kHz (m; open loop: V).

    ``1`` alternating step (``+a`` then ``-a``), ``2`` random step (4 levels drawn
    with seed 0, each a quarter period), ``3`` sine of period ``period``, ``4``
    variable step (thesis Fig. 6.1, its 8 levels in one period). The loop repeats
    the table, so a period of ``period`` s is ``round(period / 1 ms)`` samples.
    """
    if int(profile) not in OPS_PROFILES or int(profile) == 0:
        raise ValueError(f"OPS_PROFILE: expected 1..4 for a reference table, got {profile!r}")
    if not (math.isfinite(period) and period >= 2 * TICK):
        raise ValueError(f"OPS_PERIOD: expected at least {2 * TICK:g} s, got {period!r}")
    n = int(round(period / TICK))
    t = np.arange(n) * TICK
    period = n * TICK
    if profile == 1:
        return alternating_step(t, amplitude, period)
    if profile == 2:
        return random_step(t, amplitude, 0, period / _RANDOM_LEVELS)
    if profile == 3:
        return sine(t, amplitude, 1.0 / period)
    return variable_step(t, amplitude, period / _VARIABLE_HOLDS)


def leak_args(params: Mapping[str, float]) -> tuple[float, float, float]:
    """The loop's leakage command: (K_i target, onset delay s, ramp s), from now."""
    return (float(params["SIM_LEAK_KI"]), float(params["SIM_LEAK_T0"]),
            float(params["SIM_LEAK_RAMP"]))


def load_args(params: Mapping[str, float]) -> tuple[int, float, float, float]:
    """The loop's load command: (mode, amplitude N, frequency Hz, onset delay s), from now."""
    return (int(params["SIM_LOAD_MODE"]), float(params["SIM_LOAD_AMP"]),
            float(params["SIM_LOAD_FREQ"]), float(params["SIM_LOAD_T0"]))
