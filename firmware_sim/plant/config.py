"""Configuration of the simulated hydraulic actuator.

Conventions: SI units everywhere (m, m/s, kg, N, Pa, V, s, m^3/s). The reference
values live in one place, ``default.toml`` beside this module (each key documented
with unit and source); :func:`load_plant_config` reads it, applies per-experiment
overrides and validates the result. :func:`config_array` packs a configuration
into the flat float64 vector that the compiled kernels (``model.py``,
``integrator.py``) read, with derived quantities (total mass, friction scaled by
the slave actuators, Kv w) computed once here rather than in every substep.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "DEFAULT_TOML",
    "PlantConfig",
    "load_plant_config",
    "config_array",
    "N_PARAMS",
]

#: Path of the reference configuration.
DEFAULT_TOML: Path = Path(__file__).with_name("default.toml")


@dataclass(frozen=True)
class PlantConfig:
    """All settings of the simulated actuator (SI units).

    Field meanings, units and sources are documented in ``default.toml``; the
    ``SIM_*`` parameter that sets a field is named there too. Build one with
    :func:`load_plant_config` (reference values plus overrides) or
    ``dataclasses.replace(cfg, field=value)``; both validate.
    """

    # cylinder
    area: float
    stroke: float
    v0: float
    v_pipe: float
    mass: float
    beta: float
    k_stop: float
    c_stop: float
    # servovalve
    valve_wn: float
    valve_zeta: float
    valve_gain: float
    spool_limit: float
    kv: float
    w: float
    ps: float
    pr: float
    dp_laminar: float
    u_max: float
    # friction
    f_coulomb: float
    f_breakaway: float
    v_stribeck: float
    viscous: float
    bristle_k: float
    bristle_c: float
    bristle_rate_max: float
    # loads
    spring_k: float
    spring_gap: float
    mass_add: float
    slaves: int
    slave_mass: float
    slave_friction: float
    load_mode: int
    load_amp: float
    load_freq: float
    load_t0: float
    # leakage
    leak_ki: float
    leak_t0: float
    leak_ramp: float
    # sensors
    encoder_res: float
    noise_p: float
    seed: int
    # integrator
    n_sub: int

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type == "int":
                if isinstance(value, bool) or not isinstance(value, int | np.integer):
                    if isinstance(value, float) and value.is_integer():
                        object.__setattr__(self, f.name, int(value))
                        continue
                    raise ValueError(
                        f"PlantConfig.{f.name}: expected an integer, got {value!r}"
                    )
            else:
                if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                    raise ValueError(f"PlantConfig.{f.name}: expected a number, got {value!r}")
                value = float(value)
                if not math.isfinite(value):
                    raise ValueError(f"PlantConfig.{f.name}: expected a finite number, got {value}")
                object.__setattr__(self, f.name, value)
        positive = (
            "area stroke v0 v_pipe mass beta k_stop valve_wn valve_zeta valve_gain spool_limit "
            "kv w ps dp_laminar u_max f_breakaway v_stribeck bristle_k bristle_rate_max slave_mass "
            "encoder_res"
        ).split()
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ValueError(
                    f"PlantConfig.{name}: expected a value > 0, got {getattr(self, name)}"
                )
        non_negative = (
            "c_stop pr f_coulomb viscous bristle_c spring_k spring_gap mass_add slaves "
            "slave_friction load_freq leak_ki leak_ramp noise_p seed"
        ).split()
        for name in non_negative:
            if getattr(self, name) < 0:
                raise ValueError(
                    f"PlantConfig.{name}: expected a value >= 0, got {getattr(self, name)}"
                )
        if self.f_breakaway < self.f_coulomb:
            raise ValueError(
                "PlantConfig.f_breakaway: expected >= f_coulomb "
                f"({self.f_coulomb} N), got {self.f_breakaway} N"
            )
        if self.pr >= self.ps:
            raise ValueError(
                f"PlantConfig.pr: expected below the supply ps = {self.ps} Pa, got {self.pr} Pa"
            )
        if self.load_mode not in (0, 1, 2):
            raise ValueError(
                f"PlantConfig.load_mode: expected 0 (none), 1 (step) or 2 (sine), "
                f"got {self.load_mode}"
            )
        # Below 4 substeps (h > 250 us) RK4 leaves its stability region on the
        # bristle and leakage modes (|lambda| up to ~8e3 1/s): see docs/plant.md.
        if not 4 <= self.n_sub <= 1000:
            raise ValueError(f"PlantConfig.n_sub: expected 4..1000 substeps, got {self.n_sub}")
        if self.spring_gap >= self.stroke / 2:
            raise ValueError(
                f"PlantConfig.spring_gap: expected below half the stroke ({self.stroke / 2} m), "
                f"got {self.spring_gap} m"
            )

    # Derived quantities used by the kernels and the docs.
    @property
    def total_mass(self) -> float:
        """Moving mass including extra mass and slave actuators, kg."""
        return self.mass + self.mass_add + self.slaves * self.slave_mass

    @property
    def friction_scale(self) -> float:
        """Factor on every friction term: 1 for the master plus ``slave_friction`` per slave."""
        return 1.0 + self.slaves * self.slave_friction

    @property
    def flow_gain(self) -> float:
        """Kv w: valve flow per metre of spool per sqrt(Pa), m^3/(s m sqrt(Pa))."""
        return self.kv * self.w


def _flatten(doc: dict[str, Any]) -> dict[str, Any]:
    """Merge the TOML's tables ([cylinder], [servovalve], ...) into one mapping."""
    flat: dict[str, Any] = {}
    for key, value in doc.items():
        if isinstance(value, dict):
            for k, v in value.items():
                if k in flat:
                    raise ValueError(f"plant config: key {k!r} appears in two tables")
                flat[k] = v
        else:
            flat[key] = value
    return flat


def load_plant_config(path: str | Path | None = None, **overrides: Any) -> PlantConfig:
    """Read a plant configuration and apply overrides.

    Parameters
    ----------
    path
        TOML file; ``None`` reads the reference set :data:`DEFAULT_TOML`. A file
        other than the default may give only some keys: the rest come from the
        default.
    **overrides
        Field values that win over the file (e.g. ``spring_k=160e3, leak_ki=1e-7``).

    Returns
    -------
    PlantConfig
        The validated configuration.

    Raises
    ------
    ValueError
        On an unknown key (the message lists the valid ones) or an invalid value.
    """
    values = _read_toml(DEFAULT_TOML)
    if path is not None and Path(path) != DEFAULT_TOML:
        values.update(_check_keys(_read_toml(path), f"file {path}"))
    values.update(_check_keys(overrides, "overrides"))
    missing = {f.name for f in fields(PlantConfig)} - set(values)
    if missing:
        raise ValueError(f"plant config: missing keys {sorted(missing)}")
    return PlantConfig(**values)


#: parsed TOML files by (path, mtime, size): every experiment's setup reads the reference
#: set, and parsing it took ~4 ms of each (a design runs ~200 experiments)
_TOML_CACHE: dict[tuple[str, int, int], dict[str, Any]] = {}


def _read_toml(path: str | Path) -> dict[str, Any]:
    """A TOML file's flattened values (a fresh copy; parsed again when the file changes)."""
    st = os.stat(path)
    key = (str(Path(path).resolve()), st.st_mtime_ns, st.st_size)
    if key not in _TOML_CACHE:
        with open(path, "rb") as fh:
            _TOML_CACHE[key] = _flatten(tomllib.load(fh))
    return dict(_TOML_CACHE[key])


def _check_keys(values: dict[str, Any], where: str) -> dict[str, Any]:
    valid = {f.name for f in fields(PlantConfig)}
    unknown = set(values) - valid
    if unknown:
        raise ValueError(
            f"plant config {where}: unknown keys {sorted(unknown)}; valid keys are {sorted(valid)}"
        )
    return values


# Index constants of the packed parameter vector read by the compiled kernels.
P_AREA = 0  # m^2
P_HALF_STROKE = 1  # m, end-stop position
P_VC = 2  # m^3, chamber volume centred incl. line (v0 + v_pipe)
P_VMIN = 3  # m^3, floor on a chamber volume (guards a deep end-stop penetration)
P_INV_MASS = 4  # 1/kg, reciprocal of the total moving mass
P_BETA = 5  # Pa
P_K_STOP = 6  # N/m
P_C_STOP = 7  # N s/m
P_WN = 8  # rad/s
P_ZETA = 9  # -
P_VALVE_GAIN = 10  # m/V
P_SPOOL_LIMIT = 11  # m
P_FLOW_GAIN = 12  # Kv w, m^3/(s m sqrt(Pa))
P_PS = 13  # Pa
P_PR = 14  # Pa
P_DP_LAM2 = 15  # Pa^2, dp_laminar squared
P_U_MAX = 16  # V
P_FC = 17  # N, Coulomb level incl. slaves
P_FS = 18  # N, breakaway level incl. slaves
P_INV_VS = 19  # s/m, reciprocal of the Stribeck velocity
P_SIGMA0 = 20  # N/m, bristle stiffness incl. slaves
P_SIGMA1 = 21  # N s/m, bristle damping incl. slaves
P_SIGMA2 = 22  # N s/m, viscous incl. slaves
P_RATE_MAX = 23  # 1/s
P_SPRING_K = 24  # N/m
P_SPRING_GAP = 25  # m
P_ENCODER_RES = 26  # m
P_NOISE_P = 27  # Pa
N_PARAMS = 28


def config_array(cfg: PlantConfig) -> np.ndarray:
    """Pack a configuration for the compiled kernels.

    Parameters
    ----------
    cfg
        The plant configuration.

    Returns
    -------
    numpy.ndarray
        float64 vector of length :data:`N_PARAMS`, indexed by the ``P_*``
        constants of this module. Friction terms are multiplied by
        :attr:`PlantConfig.friction_scale` and the mass is the total mass, so
        slaves and extra mass need no special case in the kernels.
    """
    if not isinstance(cfg, PlantConfig):
        raise TypeError(f"config_array: expected a PlantConfig, got {type(cfg).__name__}")
    p = np.empty(N_PARAMS, dtype=np.float64)
    s = cfg.friction_scale
    p[P_AREA] = cfg.area
    p[P_HALF_STROKE] = cfg.stroke / 2.0
    p[P_VC] = cfg.v0 + cfg.v_pipe
    # A chamber never shrinks below a tenth of its line volume: only reached far
    # inside an end stop, it keeps dP/dt finite whatever the penetration.
    p[P_VMIN] = 0.1 * cfg.v_pipe
    p[P_INV_MASS] = 1.0 / cfg.total_mass
    p[P_BETA] = cfg.beta
    p[P_K_STOP] = cfg.k_stop
    p[P_C_STOP] = cfg.c_stop
    p[P_WN] = cfg.valve_wn
    p[P_ZETA] = cfg.valve_zeta
    p[P_VALVE_GAIN] = cfg.valve_gain
    p[P_SPOOL_LIMIT] = cfg.spool_limit
    p[P_FLOW_GAIN] = cfg.flow_gain
    p[P_PS] = cfg.ps
    p[P_PR] = cfg.pr
    p[P_DP_LAM2] = cfg.dp_laminar**2
    p[P_U_MAX] = cfg.u_max
    p[P_FC] = s * cfg.f_coulomb
    p[P_FS] = s * cfg.f_breakaway
    p[P_INV_VS] = 1.0 / cfg.v_stribeck
    p[P_SIGMA0] = s * cfg.bristle_k
    p[P_SIGMA1] = s * cfg.bristle_c
    p[P_SIGMA2] = s * cfg.viscous
    p[P_RATE_MAX] = cfg.bristle_rate_max
    p[P_SPRING_K] = cfg.spring_k
    p[P_SPRING_GAP] = cfg.spring_gap
    p[P_ENCODER_RES] = cfg.encoder_res
    p[P_NOISE_P] = cfg.noise_p
    return p


def replace(cfg: PlantConfig, **changes: Any) -> PlantConfig:
    """``dataclasses.replace`` with the unknown-key message of :func:`load_plant_config`."""
    return dataclasses.replace(cfg, **_check_keys(changes, "replace"))
