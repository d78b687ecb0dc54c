"""The actuator model against exact formulas and the thesis's equations.

Independent references: thesis eqs. 3.1-3.9 written out here with plain square
roots (valid away from the laminar region), closed-form steady states, the
hydraulic natural frequency sqrt(2 beta A^2 / (m (V0 + Vpipe))) and the flow
figures of the reference table in docs/plant.md.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from firmware_sim.plant import (
    config_array,
    initial_state,
    leak_flow,
    leak_flow_lpm,
    load_plant_config,
    plant_run,
    plant_tick,
)
from firmware_sim.plant.checks import open_loop
from firmware_sim.plant.model import N_STATES, derivative, sroot

CFG = load_plant_config()
P = config_array(CFG)


def thesis_derivative(x, u, f_load, k_leak, cfg):
    """Eqs. 3.1-3.9 as printed (sqrt, sgn), friction and end stops left out."""
    xp, vp, p1, p2, xv, vv, _z = x
    a, ps, pr = cfg.area, cfg.ps, cfg.pr
    c = cfg.kv * cfg.w
    sg = math.copysign(1.0, xv)
    q1 = c * xv * math.sqrt((ps - pr) / 2 + sg * ((ps + pr) / 2 - p1))
    q2 = c * xv * math.sqrt((ps - pr) / 2 + sg * (p2 - (ps + pr) / 2))
    qi = k_leak * math.copysign(1.0, p1 - p2) * math.sqrt(abs(p1 - p2))
    vc = cfg.v0 + cfg.v_pipe
    dp1 = cfg.beta / (vc + a * xp) * (q1 - a * vp - qi)
    dp2 = cfg.beta / (vc - a * xp) * (-q2 + a * vp + qi)
    dvp = (a * (p1 - p2) - cfg.spring_k * xp - f_load) / cfg.total_mass
    wn = cfg.valve_wn
    dvv = -(wn**2) * xv - 2 * cfg.valve_zeta * wn * vv + cfg.valve_gain * wn**2 * u
    # Tolerance scale: the orifice terms carry the sqrt-vs-laminar difference.
    tol = np.array([0, 0, cfg.beta / (vc + a * xp), cfg.beta / (vc - a * xp), 0, 0])
    tol *= abs(q1) + abs(q2) + abs(qi)
    return np.array([vp, dvp, dp1, dp2, vv, dvv]), tol


def test_derivative_matches_thesis_equations_away_from_laminar_region():
    rng = np.random.default_rng(7)
    # friction off (tiny levels, no viscous) so eq. 3.2 has no friction term
    cfg = load_plant_config(
        f_coulomb=1e-9, f_breakaway=1e-9, viscous=0.0, bristle_c=0.0, mass_add=3.0
    )
    p = config_array(cfg)
    checked = 0
    for _ in range(400):
        xv = rng.uniform(-3.9e-4, 3.9e-4)
        x = np.array(
            [
                rng.uniform(-0.25, 0.25),
                rng.uniform(-0.3, 0.3),
                rng.uniform(3e6, 17e6),
                rng.uniform(3e6, 17e6),
                xv,
                rng.uniform(-1, 1),
                0.0,
            ]
        )
        # keep every orifice drop > 20 dp_laminar so sroot == sqrt within 0.1 %
        if abs(x[2] - x[3]) < 20 * cfg.dp_laminar:
            continue
        u, fl, kl = rng.uniform(-10, 10), rng.uniform(-5e3, 5e3), rng.uniform(0, 2e-7)
        got = derivative(x, u, fl, kl, p)[:6]
        want, flow_scale = thesis_derivative(x, u, fl, kl, cfg)
        # sroot is sqrt within 0.1 % here; the rest must agree to rounding
        assert np.all(np.abs(got - want) <= 1e-3 * flow_scale + 1e-12 * np.abs(want)), (got, want)
        checked += 1
    assert checked > 250


def test_laminar_root_is_odd_smooth_and_sqrt_beyond_the_region():
    d2 = CFG.dp_laminar**2
    dp = np.array([1e3, 1e4, 1e5, 1e6, 1e7])
    vals = np.array([sroot(v, d2) for v in dp])
    assert np.allclose([sroot(-v, d2) for v in dp], -vals, rtol=0, atol=0)
    # slope at zero is 1/sqrt(dp_laminar): finite, as a laminar orifice
    h = 1.0
    assert sroot(h, d2) / h == pytest.approx(1.0 / math.sqrt(CFG.dp_laminar), rel=1e-9)
    # > 20 dp_laminar: the turbulent sqrt within 0.1 %
    big = dp[dp >= 20 * CFG.dp_laminar]
    assert np.allclose([sroot(v, d2) for v in big], np.sqrt(big), rtol=1e-3)
    assert np.all(np.diff(vals) > 0)


def test_rated_flow_and_leak_figures_of_plant_params():
    # docs/plant.md reference values: Kv w k_v = 1.2e-8 gives 13.5 L/min at 10 V with 70 bar
    # over the valve
    # (35 bar per metering edge), and K_i 1e-7 leaks 13.4 L/min at a 5 MPa drop.
    assert CFG.kv * CFG.w * CFG.valve_gain == pytest.approx(1.2e-8, rel=1e-3)
    x = initial_state(CFG)
    x[2] = CFG.ps - 3.5e6
    x[4] = 10 * CFG.valve_gain
    # the flow into chamber 1 is beta/V1 * Q1 at rest with no leak
    d = derivative(x, 10.0, 0.0, 0.0, P)
    q1 = d[2] * (CFG.v0 + CFG.v_pipe) / CFG.beta
    assert q1 * 60e3 == pytest.approx(13.47, rel=2e-3)
    x = initial_state(CFG)
    x[2], x[3] = 12.0e6, 7.0e6
    assert leak_flow_lpm(x, 1e-7, P) == pytest.approx(13.42, rel=2e-3)
    # the laminar region costs (1 + (dp_lam/dp)^2)^(-1/4) - 1 = -1e-4 at 5 MPa
    assert leak_flow(x, 1e-7, P) == pytest.approx(1e-7 * math.sqrt(5e6), rel=1.1e-4)
    x[2], x[3] = 7.0e6, 12.0e6
    assert leak_flow_lpm(x, 1e-7, P) == pytest.approx(-13.42, rel=2e-3)


def test_open_loop_velocity_per_volt():
    # no spring, no load: v = Kv w k_v u sqrt((Ps - Pr)/2) / A (0.061 m/s per volt),
    # less the small pressure drop that friction takes (within 1 %).
    cfg = load_plant_config(spring_k=0.0)
    n = 300
    for u in (1.0, -2.0, 4.0):
        out = open_loop(cfg, np.full(n, u))
        v_exact = 1.2e-8 * u * math.sqrt((cfg.ps - cfg.pr) / 2) / cfg.area
        assert out[-1, 1] == pytest.approx(v_exact, rel=1e-2)


def test_spring_equilibrium_with_gap():
    # 8 V against the spring: steady state A (P1 - P2) = k (x - gap) + friction,
    # with P1 -> Ps and P2 -> Pr once the piston stops (no leak, valve open).
    for gap in (0.0, 0.02):
        cfg = load_plant_config(spring_gap=gap)
        p = config_array(cfg)
        x = initial_state(cfg)
        n = 3000
        out = np.empty((n, N_STATES))
        plant_run(x, np.full(n, 8.0), np.zeros(n), np.zeros(n), p, cfg.n_sub, out)
        f_hyd = cfg.area * (x[2] - x[3])
        f_fric = cfg.bristle_k * x[6]  # at rest only the bristles hold
        assert abs(x[1]) < 1e-9
        assert f_hyd == pytest.approx(cfg.spring_k * (x[0] - gap) + f_fric, rel=1e-9)
        assert x[2] == pytest.approx(cfg.ps, rel=1e-9)
        assert x[3] == pytest.approx(cfg.pr, rel=1e-6)
        # the bristles hold at most the breakaway force: x within 200 N / k of the exact one
        x_exact = gap + cfg.area * (cfg.ps - cfg.pr) / cfg.spring_k
        assert abs(x[0] - x_exact) <= cfg.f_breakaway / cfg.spring_k


def test_spring_force_only_beyond_the_gap():
    cfg = load_plant_config(spring_gap=0.01, f_coulomb=1e-9, f_breakaway=1e-9, viscous=0.0)
    p = config_array(cfg)
    for xp, f_spring in ((0.005, 0.0), (-0.009, 0.0), (0.015, 0.005 * 80e3), (-0.03, -0.02 * 80e3)):
        x = initial_state(cfg)
        x[0] = xp
        assert derivative(x, 0.0, 0.0, 0.0, p)[1] * cfg.total_mass == pytest.approx(
            -f_spring, abs=1e-6
        )


def test_hydraulic_natural_frequency():
    # valve shut, no spring, negligible friction: the oil columns are a spring
    # 2 beta A^2 / (V0 + Vpipe); the reference table (docs/plant.md) says ~435 rad/s.
    cfg = load_plant_config(spring_k=0.0, f_coulomb=1e-6, f_breakaway=1e-6, viscous=0.0)
    p = config_array(cfg)
    x = initial_state(cfg)
    x[1] = 1e-3
    n = 200
    out = np.empty((n, N_STATES))
    plant_run(x, np.zeros(n), np.zeros(n), np.zeros(n), p, 20, out)
    v = np.concatenate([[1e-3], out[:, 1]])
    # zero crossings of the velocity, interpolated
    idx = np.where(np.sign(v[:-1]) != np.sign(v[1:]))[0]
    tz = (idx + v[idx] / (v[idx] - v[idx + 1])) * 1e-3
    period = 2 * np.mean(np.diff(tz))
    wn = math.sqrt(2 * cfg.beta * cfg.area**2 / (cfg.total_mass * (cfg.v0 + cfg.v_pipe)))
    assert wn == pytest.approx(435, rel=0.01)
    assert 2 * math.pi / period == pytest.approx(wn, rel=2e-3)


@pytest.mark.parametrize("slaves,mass_add", [(0, 0.0), (2, 5.0)])
def test_steady_sliding_friction_is_stribeck_curve(slaves, mass_add):
    # At constant velocity with no spring, A (P1 - P2) equals the friction force
    # (g(v) + sigma2 v) (1 + slaves) whatever the bristle-rate cap.
    cfg = load_plant_config(spring_k=0.0, slaves=slaves, mass_add=mass_add)
    # from 1 V (0.06 m/s) up; below the Stribeck region the open loop stick-slips
    # (test_open_loop_stick_slip_below_stribeck_velocity)
    for u in (1.0, 3.0, 5.0):
        n = int(min(1500, 0.25 / (0.061 * u) * 1e3))  # stop short of the end stop
        out = open_loop(cfg, np.full(n, u))
        # means over the last 0.2 s: the oil spring still rings a little (< 0.5 %)
        v = out[-200:, 1].mean()
        assert np.ptp(out[-200:, 1]) < 5e-3 * abs(v)
        dip = math.exp(-((v / cfg.v_stribeck) ** 2))
        g = cfg.f_coulomb + (cfg.f_breakaway - cfg.f_coulomb) * dip
        want = (g + cfg.viscous * v) * (1 + slaves)
        f_hyd = cfg.area * (out[-200:, 2] - out[-200:, 3]).mean()
        assert f_hyd == pytest.approx(want, rel=2e-3)


def test_end_stop_holds_the_piston_near_the_stroke_end():
    cfg = load_plant_config(spring_k=0.0)
    n = 3000
    out = open_loop(cfg, np.full(n, 10.0))
    assert np.all(np.isfinite(out))
    half = cfg.stroke / 2
    # penetration: full hydraulic force over the contact stiffness (~0.13 mm)
    f_max = cfg.area * (cfg.ps - cfg.pr)
    assert out[-1, 0] == pytest.approx(half + f_max / cfg.k_stop, rel=0.05)
    assert out[:, 0].max() < half + 2 * f_max / cfg.k_stop
    assert abs(out[-1, 1]) < 1e-6


def test_spool_limit_clips_the_metering_opening():
    # a spool past its stop meters no more than at the stop
    x = initial_state(CFG)
    x[4] = 2 * CFG.spool_limit
    d_far = derivative(x, 0.0, 0.0, 0.0, P)
    x[4] = CFG.spool_limit
    d_stop = derivative(x, 0.0, 0.0, 0.0, P)
    assert d_far[2] == d_stop[2] and d_far[3] == d_stop[3]


def test_tick_saturates_the_command():
    a, b = initial_state(CFG), initial_state(CFG)
    plant_tick(a, 50.0, 0.0, 0.0, P, CFG.n_sub)
    plant_tick(b, CFG.u_max, 0.0, 0.0, P, CFG.n_sub)
    assert np.array_equal(a, b)
    c = initial_state(CFG)
    plant_tick(c, -50.0, 0.0, 0.0, P, CFG.n_sub)
    assert c[4] == pytest.approx(-b[4], rel=1e-12)


def test_open_loop_stick_slip_below_stribeck_velocity():
    # 0.05 V asks for 3 mm/s (< v_stribeck): the negative friction slope against the
    # oil spring gives stick-slip, the piston stopping dead between slips; with
    # breakaway == Coulomb (no Stribeck dip) it slides smoothly at that speed.
    for f_break, sticks in ((200.0, True), (78.0, False)):
        cfg = load_plant_config(spring_k=0.0, f_breakaway=f_break)
        n = 1500
        out = open_loop(cfg, np.full(n, 0.05))
        v = out[500:, 1]
        stuck = np.mean(np.abs(v) < 1e-4)
        mean_v = 1.2e-8 * 0.05 * math.sqrt((cfg.ps - cfg.pr) / 2) / cfg.area
        assert np.mean(v) == pytest.approx(mean_v, rel=0.05)  # same mean: the valve sets it
        if sticks:
            assert stuck > 0.05 and np.ptp(v) > 3 * mean_v
        else:
            assert stuck == 0.0 and np.ptp(v) < 0.05 * mean_v


def test_lugre_is_exact_below_the_rate_cap():
    # hand-written LuGre (no cap) for |v| below rate_max Fc / sigma0 = 4.7 mm/s
    rng = np.random.default_rng(11)
    c = CFG
    for _ in range(200):
        x = initial_state(c)
        x[1] = rng.uniform(-4.6e-3, 4.6e-3)
        g = c.f_coulomb + (c.f_breakaway - c.f_coulomb) * math.exp(-((x[1] / c.v_stribeck) ** 2))
        x[6] = rng.uniform(-1, 1) * g / c.bristle_k
        dz = x[1] - c.bristle_k * abs(x[1]) * x[6] / g
        assert derivative(x, 0.0, 0.0, 0.0, P)[6] == pytest.approx(dz, rel=1e-12, abs=1e-18)


def test_piston_sticks_below_breakaway_and_slides_above():
    # valve shut, a slow load ramp on the rod: below 200 N the bristles (1e8 N/m)
    # carry it and the rod barely moves; above, it slides until the oil columns
    # (2 beta A^2 / Vc = 2.27e6 N/m) take the load.
    oil = 2 * CFG.beta * CFG.area**2 / (CFG.v0 + CFG.v_pipe)
    cfg = load_plant_config(spring_k=0.0)
    p = config_array(cfg)
    for f_max, moves in ((150.0, False), (600.0, True)):
        x = initial_state(cfg)
        n = 600
        fl = np.minimum(np.arange(n) / 300, 1.0) * f_max
        out = np.empty((n, N_STATES))
        plant_run(x, np.zeros(n), fl, np.zeros(n), p, cfg.n_sub, out)
        if moves:
            # slid: the oil holds at least load - breakaway, at most load - Coulomb-ish
            assert (f_max - 200) / oil * 0.9 < -x[0] < (f_max - 50) / oil * 1.1
        else:
            # stuck: presliding. Monotone loading from rest, LuGre's bristle force is
            # Fs (1 - exp(-sigma0 d / Fs)) after a displacement d; with the oil in
            # parallel the rest position solves oil d + that = load.
            fs, s0 = cfg.f_breakaway, cfg.bristle_k

            def balance(d, fs=fs, s0=s0, load=f_max):
                return oil * d + fs * (1 - math.exp(-s0 * d / fs)) - load

            d = brentq(balance, 0, 1e-3)
            assert -x[0] == pytest.approx(d, rel=0.02)
            assert -x[0] < 3e-6  # a tenth of an encoder count
