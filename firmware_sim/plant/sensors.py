"""Sensors of the simulated actuator: what the firmware's tick reads (compiled).

- Encoder: position rounded to the nearest count of ``encoder_res`` (0.032 mm,
  thesis ch. 5), so the reading error is within +-res/2 and has zero mean.
- Pressure transducers: the true chamber pressure plus Gaussian noise of
  standard deviation ``noise_p``. The standard normal draws are made before a
  run (:func:`pressure_noise_draws`, NumPy's seeded generator), one pair per
  tick, so a run is bit-identical however it is chunked and whatever runs
  beside it; :func:`pressure_reading` applies one draw.

:func:`firmware_sim.engine` calls :func:`encoder_count` and
:func:`pressure_reading` in its tick, and :func:`pressure_noise_draws` when it
sets a run up.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "encoder_count",
    "encoder_position",
    "pressure_noise_draws",
    "pressure_reading",
]


@njit(cache=True)
def encoder_count(x_p, res):
    """Encoder count (integer-valued float) for a piston position ``x_p`` in m."""
    return math.floor(x_p / res + 0.5)


@njit(cache=True)
def encoder_position(x_p, res):
    """Quantised position, m: ``x_p`` rounded to the nearest multiple of ``res``."""
    return encoder_count(x_p, res) * res


@njit(cache=True)
def pressure_reading(p_true, std, draw):
    """A transducer's reading, Pa: ``p_true + std * draw`` (``draw`` standard normal)."""
    return p_true + std * draw


def pressure_noise_draws(seed: int, plant_seed: int, n_ticks: int) -> np.ndarray:
    """The standard normal draws of a run: ``(n_ticks, 2)``, P1 then P2 per tick.

    Parameters
    ----------
    seed : int
        The experiment's seed.
    plant_seed : int
        SIM_SEED of the plant, mixed in.
    n_ticks : int
        Ticks of the run.

    Returns
    -------
    ndarray
        From ``numpy.random.default_rng((seed, plant_seed))``.
    """
    rng = np.random.default_rng((int(seed), int(plant_seed)))
    return rng.standard_normal((int(n_ticks), 2))
