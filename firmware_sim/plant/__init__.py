"""The simulated hydraulic actuator: the firmware's "hardware".

Public catalogue (implementations in the submodules):

- ``config``: :class:`PlantConfig`, :func:`load_plant_config`, :func:`config_array`,
  ``DEFAULT_TOML`` and the ``P_*`` index constants of the packed vector.
- ``model``: the compiled state derivative (thesis eqs. 3.1-3.9 + LuGre friction,
  spring with gap, end stops, load actuator, leakage).
- ``integrator``: :func:`plant_tick` (one 1 ms tick, RK4 substeps, in place),
  :func:`initial_state`, :func:`leak_flow`, :func:`leak_flow_lpm`, ``N_STATES`` (7).
- ``sensors``: what the tick reads: encoder counts and noisy pressures (seeded draws).
- ``schedules``: :func:`load_schedule`, :func:`leak_schedule` (per tick, NumPy).
"""

from .config import DEFAULT_TOML, N_PARAMS, PlantConfig, config_array, load_plant_config
from .integrator import (
    N_STATES,
    TICK,
    initial_state,
    leak_flow,
    leak_flow_lpm,
    plant_run,
    plant_tick,
)
from .schedules import leak_schedule, load_schedule
from .sensors import encoder_count, encoder_position, pressure_noise_draws, pressure_reading

__all__ = [
    "DEFAULT_TOML",
    "N_PARAMS",
    "N_STATES",
    "TICK",
    "PlantConfig",
    "config_array",
    "encoder_count",
    "encoder_position",
    "initial_state",
    "leak_flow",
    "leak_flow_lpm",
    "leak_schedule",
    "load_plant_config",
    "load_schedule",
    "plant_run",
    "plant_tick",
    "pressure_noise_draws",
    "pressure_reading",
]
