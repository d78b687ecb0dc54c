"""The thesis's published controllers and prefilters: the one copy of their numbers.

Maddahi, "Fault-tolerant control of hydraulically powered actuators using
fractional-order PID schemes". FOPID gains are ``[Kp, Ki, Kd, lambda, mu]`` of
``Kp + Ki s^-lambda + Kd s^mu`` (eq. 5.39), in V/m, V/(m s^lambda), V s^mu/m.
Prefilters are ``(k, zeros, poles)`` of ``k prod(s + z) / prod(s + p)``, positive
numbers in rad/s as the PF_* parameters take them. Plain tuples, no imports: the
firmware's parameter table, its controllers and the ground station all read them.
"""

from __future__ import annotations

__all__ = [
    "FOPID_BASE",
    "FTC",
    "FTC_ESYN_65",
    "IFT_START",
    "PREFILTER_FTC",
    "PREFILTER_QFT",
    "QFT_CONTROLLER",
]

#: eq. 5.53 (and 6.7, every faulty mode): the IFT's starting point
IFT_START: tuple[float, float, float, float, float] = (35.0, 45.0, 55.0, 0.65, 0.25)
#: eq. 5.54 (= 6.3): the IFT base design, Table 5.2 iteration 2
FOPID_BASE: tuple[float, float, float, float, float] = (175.6, 106.6, 169.4, 0.651, 0.168)
#: eq. 6.8 (= A.1): the fault-tolerant controller, the maximum of each parameter of Table 6.3
FTC: tuple[float, float, float, float, float] = (175.6, 1161.4, 169.4, 0.859, 0.168)
#: eq. A.2: the controller designed for e_syn = 65 % alone (Table 6.3, last column)
FTC_ESYN_65: tuple[float, float, float, float, float] = (32.7, 1161.4, 50.3, 0.859, 0.142)
#: eq. 6.18: the FTC's prefilter 2.4 (s + 25) / ((s + 5)(s + 12))
PREFILTER_FTC: tuple[float, tuple[float, ...], tuple[float, ...]] = (2.4, (25.0,), (5.0, 12.0))
#: eq. 4.2: the QFT design's prefilter 23 (s + 13) / ((s + 7.5)(s + 40))
PREFILTER_QFT: tuple[float, tuple[float, ...], tuple[float, ...]] = (23.0, (13.0,), (7.5, 40.0))
#: eq. 4.1: the QFT controller 3.21e7 (s + 4.7)(s + 42) / (s (s + 29)(s^2 + 225 s + 250^2)),
#: as (gain, real zeros, real poles, (b, c) of each quadratic s^2 + b s + c)
QFT_CONTROLLER = (3.21e7, (4.7, 42.0), (0.0, 29.0), ((225.0, 250.0**2),))
