"""Plant speed: compiled RK4 kernel alone, and against solve_ivp in the same loop.

Figures (docs/contract.md, Benchmarks):

- ``plant_rt_factor``: simulated seconds per wall second of the plant alone on
  one core: ``plant_run`` over 10 s of ticks at the reference ``n_sub``, the
  valve driven by a precomputed 0.5 Hz, 5 V square-wave command (full-speed
  strokes against the 80 kN/m spring), best of ``--repeat`` runs.
- ``solve_ivp_ratio``: the thesis QFT closed loop (float64, 5 mm step, 160 kN/m)
  run for ``--ivp-seconds`` both ways side by side: compiled end to end with
  ``plant_tick`` vs. per-tick ``scipy.integrate.solve_ivp`` (LSODA, rtol
  1e-10); the ratio of their speeds. The position difference between the two
  runs is printed too (``rk4_vs_ivp_rms``).
- The sanity figures of that loop on the compiled run.

Usage: ``python bench/plant.py [--seconds S] [--ivp-seconds S] [--repeat N] [--json]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from firmware_sim.plant import config_array, initial_state, load_plant_config, plant_run
from firmware_sim.plant.checks import (
    QFT_CONTROLLER,
    QFT_PREFILTER,
    closed_loop_compiled,
    closed_loop_python,
    discretize_sos,
    solve_ivp_tick,
    step_figures,
)
from firmware_sim.plant.model import N_STATES

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _figures import best_seconds, report, with_units  # noqa: E402  (bench/ is not a package)

UNITS = {
    "plant_rt_factor": "x",
    "solve_ivp_ratio": "x",
    "rk4_vs_ivp_rms": "um",
    "qft_settling": "s",
    "qft_overshoot": "%",
    "qft_hunting_pp": "um",
}


def plant_rt_factor(seconds: float, repeat: int) -> float:
    cfg = load_plant_config()
    p = config_array(cfg)
    n = int(round(seconds * 1e3))
    t = np.arange(n) * 1e-3
    u = 5.0 * np.sign(np.sin(2 * np.pi * 0.5 * t))
    z = np.zeros(n)
    out = np.empty((n, N_STATES))
    plant_run(initial_state(cfg), u[:10], z[:10], z[:10], p, cfg.n_sub, out[:10])  # compile
    best = best_seconds(lambda x: plant_run(x, u, z, z, p, cfg.n_sub, out), repeat,
                        lambda: (initial_state(cfg),))
    return seconds / best


def solve_ivp_comparison(seconds: float) -> dict[str, float]:
    cfg = load_plant_config(spring_k=160e3)
    p = config_array(cfg)
    n = int(round(seconds * 1e3))
    r = np.full(n, 5e-3)
    sections = (discretize_sos(QFT_CONTROLLER), discretize_sos(QFT_PREFILTER))
    closed_loop_compiled(initial_state(cfg), p, cfg.n_sub, r[:10], sections=sections)  # compile
    t_fast = np.inf
    for _ in range(3):  # best of 3: the fast run is short enough to catch a hiccup
        t0 = time.perf_counter()
        fast = closed_loop_compiled(initial_state(cfg), p, cfg.n_sub, r, sections=sections)
        t_fast = min(t_fast, time.perf_counter() - t0)
    t0 = time.perf_counter()
    slow = closed_loop_python(
        initial_state(cfg), p, r, lambda x, u, f, k: solve_ivp_tick(x, u, f, k, p, "LSODA")
    )
    t_slow = time.perf_counter() - t0
    fig = step_figures(fast.x[:, 0], 5e-3)
    d = fast.x[:, 0] - slow.x[:, 0]
    return {
        "solve_ivp_ratio": t_slow / t_fast,
        "rk4_vs_ivp_rms": float(np.sqrt(np.mean(d**2))) * 1e6,
        "qft_settling": fig["settling_s"],
        "qft_overshoot": fig["overshoot_pct"],
        "qft_hunting_pp": fig["hunting_pp_m"] * 1e6,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated s per rt run")
    parser.add_argument("--ivp-seconds", type=float, default=2.0, help="simulated s, ivp loop")
    parser.add_argument("--repeat", type=int, default=7, help="rt runs, best taken")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    if args.seconds <= 0 or args.ivp_seconds <= 0 or args.repeat < 1:
        parser.error("expected --seconds > 0, --ivp-seconds > 0 and --repeat >= 1")
    figures = {"plant_rt_factor": plant_rt_factor(args.seconds, args.repeat)}
    figures.update(solve_ivp_comparison(args.ivp_seconds))
    report(with_units(figures, UNITS), args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
