"""Sensors and schedules of the plant."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_sim.plant import (
    encoder_count,
    encoder_position,
    leak_schedule,
    load_plant_config,
    load_schedule,
    pressure_noise_draws,
    pressure_reading,
)

RES = 3.2e-5


def test_encoder_rounds_to_the_nearest_count():
    x = np.random.default_rng(0).uniform(-0.3, 0.3, 5000)
    q = np.array([encoder_position(v, RES) for v in x])
    assert np.all(np.abs(q - x) <= RES / 2 + 1e-15)
    counts = q / RES
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    assert encoder_position(5e-3, RES) == pytest.approx(156 * RES)  # 156.25 counts
    assert encoder_count(-0.6 * RES, RES) == -1.0 and encoder_count(0.49 * RES, RES) == 0.0
    assert abs(np.mean(q - x)) < RES / 20  # no bias


def test_pressure_noise_draws_are_seeded_gaussian_pairs():
    a, b = pressure_noise_draws(1, 0, 20000), pressure_noise_draws(1, 0, 20000)
    assert a.shape == (20000, 2) and np.array_equal(a, b)
    assert not np.array_equal(a, pressure_noise_draws(2, 0, 20000))
    assert not np.array_equal(a, pressure_noise_draws(1, 7, 20000))  # SIM_SEED mixes in
    assert np.std(a) == pytest.approx(1.0, rel=0.02) and abs(np.mean(a)) < 0.02
    assert abs(np.corrcoef(a[:, 0], a[:, 1])[0, 1]) < 0.03  # P1 and P2 independent


def test_pressure_reading_adds_scaled_noise_and_nothing_without_it():
    assert pressure_reading(1e7, 5e3, 0.5) == 1e7 + 2.5e3
    assert pressure_reading(1e7, 0.0, 3.0) == 1e7


def test_the_engine_reads_these_sensors():
    # the noise does not act on the plant (the loop reads only the encoder), so a run
    # without noise gives the true pressures: the noisy run's P1/P2 are exactly the
    # readings of those with the engine's own draws, and y sits on the encoder's grid
    from firmware_sim.engine import make_setup, simulate

    def run(noise_p: float) -> dict:
        setup = make_setup(profile=0, amplitude=1.001e-3, duration=0.3, seed=3,
                           plant={"noise_p": noise_p})
        return setup, simulate(setup).columns()

    setup, noisy = run(1e4)
    _, clean = run(0.0)
    draws = pressure_noise_draws(3, setup.plant_seed, setup.n_ticks)
    assert np.array_equal(noisy["y"], clean["y"])
    assert np.array_equal(noisy["y"], [encoder_position(v, RES) for v in noisy["y"]])
    for j, col in enumerate(("P1", "P2")):
        want = [pressure_reading(pt, 1e4, z) for pt, z in zip(clean[col], draws[:, j],
                                                             strict=True)]
        assert np.array_equal(noisy[col], want)
        assert not np.array_equal(noisy[col], clean[col])


def test_load_schedule_step_and_sine():
    t = np.arange(3000) * 1e-3
    assert np.all(load_schedule(load_plant_config(load_mode=0), t) == 0)
    f = load_schedule(load_plant_config(load_mode=1, load_amp=6e3, load_t0=1.0), t)
    assert np.all(f[t < 1.0] == 0) and np.all(f[t >= 1.0] == 6e3)
    f = load_schedule(load_plant_config(load_mode=2, load_amp=2e3, load_freq=2.0, load_t0=0.5), t)
    assert np.all(f[t < 0.5] == 0)
    on = t >= 0.5
    assert np.allclose(f[on], 2e3 * np.sin(2 * np.pi * 2.0 * (t[on] - 0.5)))


def test_leak_schedule_step_ramp_and_override():
    t = np.arange(6000) * 1e-3
    k = leak_schedule(load_plant_config(leak_ki=1e-7), t)
    assert np.all(k == 1e-7)  # constant from 0 s
    k = leak_schedule(load_plant_config(leak_ki=1e-7, leak_t0=2.0), t)
    assert np.all(k[t < 2.0] == 0) and np.all(k[t >= 2.0] == 1e-7)
    k = leak_schedule(load_plant_config(leak_ki=1e-7, leak_t0=1.0, leak_ramp=2.0), t)
    assert k[t == 2.0][0] == pytest.approx(0.5e-7)
    assert np.all(k[t <= 1.0] == 0) and np.all(k[t >= 3.0] == 1e-7)
    assert np.all(np.diff(k) >= 0)
    k = leak_schedule(load_plant_config(leak_ki=1e-7), t, leak_ki=3e-8)
    assert np.all(k == 3e-8)


def test_schedules_reject_bad_input():
    cfg = load_plant_config()
    with pytest.raises(ValueError, match="1-D time array"):
        load_schedule(cfg, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="finite times"):
        leak_schedule(cfg, np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="K_i >= 0, got -1"):
        leak_schedule(cfg, np.zeros(3), leak_ki=-1.0)
