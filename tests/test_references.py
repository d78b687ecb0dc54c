"""Reference generators (firmware_sim.references)."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_sim.references import (
    CHIRP_BAND,
    VARIABLE_STEP_LEVELS,
    alternating_step,
    chirp,
    random_step,
    reference,
    sine,
    step,
    variable_step,
)

T = np.arange(20_000) * 1e-3
A = 5e-3


def test_step():
    r = step(T, A, t0=1.0)
    assert np.all(r[T < 1.0] == 0) and np.all(r[T >= 1.0] == A)
    assert np.all(reference(0, T, A) == A)


def test_alternating_step_is_a_square_wave():
    r = alternating_step(T, A, period=4.0)
    assert np.all(r[(T % 4.0) < 2.0] == A) and np.all(r[(T % 4.0) >= 2.0] == -A)
    assert np.count_nonzero(np.diff(r)) == 9  # 20 s / 2 s half periods, minus one


def test_random_step_seeded_levels_held():
    a, b, c = random_step(T, A, seed=1), random_step(T, A, seed=1), random_step(T, A, seed=2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.all(np.abs(a) <= A)
    levels = a.reshape(20, 1000)  # hold 1 s
    assert np.all(levels == levels[:, :1])
    assert len(np.unique(levels[:, 0])) == 20
    assert np.array_equal(reference(2, T, A, seed=1), a)
    assert random_step(np.zeros(0), A).shape == (0,)


def test_sine():
    r = sine(T, A, freq=0.5)
    assert np.allclose(r, A * np.sin(np.pi * T))
    assert r.max() == pytest.approx(A, rel=1e-6)


def test_variable_step_levels_and_repeat():
    r = variable_step(T, A, hold=2.0)
    assert np.allclose(r[::2000], A * np.array(VARIABLE_STEP_LEVELS + VARIABLE_STEP_LEVELS[:2]))
    assert np.array_equal(reference(4, T, A), r)
    assert np.all(np.abs(r) <= A)


def test_chirp_sweeps_its_band_with_the_amplitude_rising_as_sqrt_w():
    t = np.arange(8000) * 1e-3
    r = chirp(t, 2.0, duration=8.0)
    assert np.array_equal(reference(6, t, 2.0), r)  # the profile spans its own record
    w0, w1 = CHIRP_BAND
    # instantaneous frequency from the zero crossings, against w0 (w1/w0)^(t/T)
    z = np.flatnonzero(np.diff(np.signbit(r)))
    tz = t[z] + 1e-3 * r[z] / (r[z] - r[z + 1])  # crossings, linearly interpolated
    w_meas = np.pi / np.diff(tz)  # half a period between crossings
    w_true = w0 * (w1 / w0) ** (0.5 * (tz[1:] + tz[:-1]) / 8.0)
    mid = (w_true > 5) & (w_true < 500)
    assert np.max(np.abs(w_meas[mid] / w_true[mid] - 1)) < 0.05
    # amplitude: the envelope follows 2 sqrt(w/w1), full at the top of the band
    last = r[-200:]
    assert np.max(np.abs(last)) == pytest.approx(2.0, rel=0.01)
    early = r[(t > 2.0) & (t < 2.5)]  # w ~ 6-9 rad/s: one slow half wave at least
    w_early = w0 * (w1 / w0) ** (2.5 / 8.0)
    assert np.max(np.abs(early)) <= 2.0 * np.sqrt(w_early / w1) * 1.001
    assert r[0] == 0.0


def test_reference_rejects_bad_input():
    with pytest.raises(ValueError, match="profile 5 .* built by the engine"):
        reference(5, T, A)
    with pytest.raises(ValueError, match="band"):
        chirp(T, A, band=(10.0, 1.0))
    with pytest.raises(ValueError, match=r"expected a profile id in \[0, 1, 2, 3, 4, 6\].*got 9"):
        reference(9, T, A)
    with pytest.raises(ValueError, match="1-D time array"):
        step(np.zeros((3, 3)), A)
    with pytest.raises(ValueError, match="finite amplitude"):
        sine(T, float("inf"))
    with pytest.raises(ValueError, match="period > 0"):
        alternating_step(T, A, period=0.0)
    with pytest.raises(ValueError, match="seed integer"):
        random_step(T, A, seed=-1)
