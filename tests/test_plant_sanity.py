"""Closed-loop sanity of the plant: the thesis QFT loop (eqs. 4.1, 4.2) in float64.

The controller and prefilter are discretised by scipy.signal (Tustin, 1 kHz) in
``firmware_sim.plant.checks``, independent of the fixed-point code. The loop
sees the encoder (0.032 mm) as the firmware does. Figures measured on this
model (docs/plant.md, beside the thesis's) and asserted with margins:
5 mm step against 160 kN/m settles into 2 % in 0.28 s with 1.1 % overshoot,
then hunts in a stick-slip limit cycle of ~4 counts (thesis ch. 5: the QFT
controller hunts); without the Stribeck dip it does not.
"""

from __future__ import annotations

import numpy as np
import pytest

from firmware_sim.plant import (
    config_array,
    initial_state,
    leak_flow_lpm,
    leak_schedule,
    load_plant_config,
)
from firmware_sim.plant.checks import closed_loop_compiled, loop_margins, step_figures

STEP = 5e-3


def run(ticks=10_000, **overrides):
    cfg = load_plant_config(spring_k=160e3, **overrides)
    p = config_array(cfg)
    t = np.arange(ticks) * 1e-3
    k_leak = leak_schedule(cfg, t)
    res = closed_loop_compiled(
        initial_state(cfg), p, cfg.n_sub, np.full(ticks, STEP), None, k_leak, quantise=True
    )
    q = np.array([leak_flow_lpm(res.x[k], k_leak[k], p) for k in range(ticks)])
    return cfg, res, q


def test_qft_step_160k_settles_and_hunts():
    cfg, res, _ = run()
    f = step_figures(res.x[:, 0], STEP)
    assert 0.2 <= f["settling_s"] <= 0.4  # measured 0.284 s
    assert 0.0 <= f["overshoot_pct"] <= 3.0  # measured 1.1 %
    assert 0.1 <= f["rise_s"] <= 0.2  # measured 0.158 s
    # prefilter DC gain 23*13/(7.5*40) = 0.99667 alone leaves 16.7 um
    assert abs(f["steady_error_m"]) <= 2 * cfg.encoder_res  # measured 20 um
    assert 2 * cfg.encoder_res <= f["hunting_pp_m"] <= 8 * cfg.encoder_res  # measured 130 um
    assert np.abs(res.u).max() < cfg.u_max  # a 5 mm step does not saturate (1.02 V)


def test_without_stribeck_dip_the_loop_does_not_hunt():
    # breakaway == Coulomb: no stick-slip, the integrator settles within a count
    cfg, res, _ = run(f_breakaway=78.0)
    f = step_figures(res.x[:, 0], STEP)
    assert f["hunting_pp_m"] <= cfg.encoder_res  # measured 18 um
    assert f["settling_s"] <= 0.4


def test_thirteen_litres_per_minute_within_the_ki_range():
    # K_i 2e-7 (top of the documented range) at this operating point (P1 - P2 ~ 1.3 MPa)
    cfg, res, q = run(leak_ki=2e-7)
    assert 12.0 <= q[5000:].mean() <= 15.0  # measured 13.6 L/min
    assert np.all(np.isfinite(res.x))
    # the healthy-tuned QFT loop degrades: it tracks, but slower and oscillating
    f = step_figures(res.x[:, 0], STEP)
    assert f["rise_s"] > 0.5
    assert abs(f["steady_error_m"]) < 0.1 * STEP


def test_leak_flow_grows_about_linearly_with_ki():
    # same operating point, so Q_leak ~ K_i sqrt(P1 - P2): roughly proportional
    q = [run(ticks=3000, leak_ki=ki)[2][2000:].mean() for ki in (1e-8, 1e-7)]
    assert 0.3 < q[0] < 1.5  # measured 0.67 L/min
    assert 8.0 < q[1] / q[0] < 12.0


@pytest.mark.parametrize("spring_k", [80e3, 160e3])
def test_linearised_qft_loop_margins_match_plant_params(spring_k):
    # docs/plant.md reference values: ~38 rad/s crossover, 58 deg phase margin, 11.6 dB gain margin.
    # Linearised at 5 mm against the spring with the friction reduced to viscous
    # (a stuck LuGre bristle linearises to a 1e8 N/m spring: no linear model has that).
    cfg = load_plant_config(
        spring_k=spring_k, f_coulomb=1e-6, f_breakaway=1e-6, bristle_k=1e-6, bristle_c=0.0
    )
    x = initial_state(cfg)
    x[0] = STEP
    dp = spring_k * STEP / cfg.area  # pressures that hold the spring
    x[2] += dp / 2
    x[3] -= dp / 2
    m = loop_margins(cfg, x)
    assert 33 <= m["crossover_rad_s"] <= 43  # measured 36-37
    assert 54 <= m["phase_margin_deg"] <= 64  # measured 59.5
    assert 10.5 <= m["gain_margin_db"] <= 14.0  # measured 12.2-12.6
    md = loop_margins(cfg, x, delay=1.5e-3)  # sampling + ZOH at 1 kHz
    assert md["phase_margin_deg"] < m["phase_margin_deg"] - 2
