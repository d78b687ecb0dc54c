"""Seeded test signals with known answers for the chapter-4 analysis (deterministic, no files).

Every generator is deterministic: maps iterate from fixed starts, noise comes from
``numpy.random.default_rng(seed)``, and the Lorenz system is integrated by
``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-10, atol 1e-10) on a fixed time grid.

Literature values used by the tests (``LITERATURE``):

- Henon map (a 1.4, b 0.3): D2 1.21-1.22 (Grassberger and Procaccia 1983),
  lambda1 0.419 per iteration;
- logistic map at r = 4: lambda1 ln 2 = 0.693 per iteration, D2 1;
- Lorenz (sigma 10, rho 28, beta 8/3): D2 2.05 (Grassberger and Procaccia 1983),
  lambda1 0.906 per unit time (Sprott 2003), a smooth trajectory so D_sigma 1;
- a sine: D2 1, lambda1 0, mutual-information minimum at a quarter period;
- Brownian motion: D_sigma 1.5 (H 0.5); white noise: D_sigma 2.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

LITERATURE = {
    "henon": {"D2": 1.22, "lambda1": 0.419},
    "logistic": {"D2": 1.0, "lambda1": float(np.log(2.0))},
    "lorenz": {"D2": 2.05, "lambda1": 0.906, "Dsigma": 1.0},
    "sine": {"D2": 1.0},
    "brownian": {"Dsigma": 1.5},
    "white": {"Dsigma": 2.0},
}


def henon(n: int, burn: int = 1000) -> np.ndarray:
    """x of the Henon map ``x' = 1 - 1.4 x^2 + y, y' = 0.3 x`` from (0.1, 0.1)."""
    x, y = 0.1, 0.1
    out = np.empty(n)
    for i in range(n + burn):
        x, y = 1.0 - 1.4 * x * x + y, 0.3 * x
        if i >= burn:
            out[i - burn] = x
    return out


def logistic(n: int, burn: int = 1000, v0: float = 0.3) -> np.ndarray:
    """The logistic map ``v' = 4 v (1 - v)`` from ``v0``."""
    v = v0
    out = np.empty(n)
    for i in range(n + burn):
        v = 4.0 * v * (1.0 - v)
        if i >= burn:
            out[i - burn] = v
    return out


def _lorenz_rhs(_t: float, s: np.ndarray) -> list[float]:
    x, y, z = s
    return [10.0 * (y - x), x * (28.0 - z) - y, x * y - 8.0 / 3.0 * z]


def lorenz_x(n: int, dt: float, burn_time: float = 20.0) -> np.ndarray:
    """x of the Lorenz system sampled every ``dt`` (tight-tolerance DOP853)."""
    t_end = burn_time + (n - 1) * dt
    t_eval = burn_time + dt * np.arange(n)
    sol = solve_ivp(_lorenz_rhs, (0.0, t_end), [1.0, 1.0, 20.0], method="DOP853",
                    t_eval=t_eval, rtol=1e-10, atol=1e-10)
    if not sol.success:  # pragma: no cover - the integrator does not fail on Lorenz
        raise RuntimeError(sol.message)
    return sol.y[0]


def noisy_sine(n: int, period: float, noise: float = 0.01, seed: int = 0) -> np.ndarray:
    """``sin(2 pi i / period)`` plus Gaussian noise of ``noise`` times the amplitude."""
    rng = np.random.default_rng(seed)
    return np.sin(2.0 * np.pi * np.arange(n) / period) + noise * rng.standard_normal(n)


def white(n: int, seed: int = 0) -> np.ndarray:
    """Gaussian white noise."""
    return np.random.default_rng(seed).standard_normal(n)


def brownian(n: int, seed: int = 0) -> np.ndarray:
    """Brownian motion: the running sum of Gaussian white noise."""
    return np.cumsum(np.random.default_rng(seed).standard_normal(n))
