"""Prefilter design: truncated Fourier response, bounds, search, time-domain check."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from ground_station.design.prefilter_design import (
    Bounds,
    Prefilter,
    design_prefilter,
    step_specs,
    time_domain_check,
    truncated_fourier_response,
    truncated_fourier_transform,
)

W = np.logspace(np.log10(0.5), np.log10(60.0), 60)


def _step(wn=40.0, zeta=0.6, amp=0.01, dur=3.0):
    sys = signal.lti([wn**2], [1, 2 * zeta * wn, wn**2])
    t = np.arange(int(dur * 1000)) * 1e-3
    r = np.full(t.size, amp)  # the firmware's step is applied from the first tick
    _, y, _ = signal.lsim(sys, r, t)  # at rest before t[0], the step at t[0]
    return sys, t, r, y


def test_bounds_are_eqs_6_9_and_6_10_with_the_stated_specs():
    """T_U: 2 % settling 0.29 s, overshoot at most 2 %; T_L: 0.98 s, no overshoot (6.4)."""
    b = Bounds()
    w = np.logspace(-1, 3, 50)
    s = 1j * w
    tu = (s / 4.7 + 1) * (s / 40 + 1) / ((s / 6 + 1) * (s / 8 + 1) * (s / 30 + 1))
    tl = 1 / ((s / 5 + 1) * (s / 9 + 1) * (s / 37 + 1) * (s / 200 + 1) ** 2)
    up, lo = b.magnitude_db(w)
    assert np.allclose(up, 20 * np.log10(np.abs(tu)), atol=1e-9)
    assert np.allclose(lo, 20 * np.log10(np.abs(tl)), atol=1e-9)
    u, low = step_specs(b.upper()), step_specs(b.lower())
    assert u["settling_s"] == pytest.approx(0.29, abs=0.005) and 0 < u["overshoot_pct"] <= 2.0
    assert low["settling_s"] == pytest.approx(0.98, abs=0.005) and low["overshoot_pct"] == 0.0


def test_eq_6_17_literally_is_the_held_signals_transform():
    # a pulse of height 1 over [0, 5h): its transform is (1 - e^{-5jwh})/(jw)
    h, w = 1e-3, np.array([0.5, 3.0, 40.0])
    x = np.zeros(100)
    x[:5] = 1.0
    exact = (1 - np.exp(-5j * w * h)) / (1j * w)
    assert np.allclose(truncated_fourier_transform(x, h, w), exact, rtol=1e-9)
    with pytest.raises(ValueError, match="w > 0"):
        truncated_fourier_transform(x, h, np.array([0.0]))


def test_ratio_of_increments_is_right_where_the_ratio_of_step_transforms_is_not():
    """Y/R of a truncated step record divides two transforms that share the factor
    (1 - e^{-jwT}): at w T = 2 pi k it is 0/0. The increments' ratio is not affected."""
    sys, t, r, y = _step()
    T_rec = t.size * 1e-3
    w = np.array([2 * np.pi * 7 / T_rec, 2 * np.pi * 7.5 / T_rec])
    literal = (truncated_fourier_transform(y, 1e-3, w)
               / truncated_fourier_transform(r, 1e-3, w))
    exact = sys.freqresp(w)[1]
    ours = truncated_fourier_response(t, r, y, w)
    assert np.max(np.abs(ours - exact)) < 0.02
    assert np.abs(literal[0] - exact[0]) > 10 * np.abs(ours[0] - exact[0])


def test_truncated_fourier_response_matches_the_exact_closed_loop():
    sys, t, r, y = _step()
    T = truncated_fourier_response(t, r, y, W)
    exact = sys.freqresp(W)[1]
    # increments are dated at the end of their sample: a half-sample (0.5 ms) lag,
    # 0.02 rad at the 40 rad/s resonance, is the method's own error bound here
    assert np.max(np.abs(T - exact)) < 0.02


def test_search_finds_a_filter_inside_the_bounds_and_checks_it_in_time():
    _, t, r, y = _step()
    T = truncated_fourier_response(t, r, y, W)
    des = design_prefilter(W, T)
    assert des.within
    pft = des.pft_db()
    assert np.all(pft <= des.upper_db + 0.5) and np.all(pft >= des.lower_db - 0.5)
    pf = des.prefilter
    # unit DC gain (firmware form k prod(s+z)/prod(s+p))
    assert abs(pf.freqresp(np.array([1e-6]))[0] - 1) < 1e-5
    assert time_domain_check(t, r, y, pf)["within"]


def test_a_fast_overshooting_loop_needs_a_filter_and_fails_without_one():
    _, t, r, y = _step(wn=60.0, zeta=0.3)
    assert not time_domain_check(t, r, y, None)["within"]
    des = design_prefilter(W, truncated_fourier_response(t, r, y, W), record=(t, r, y))
    assert des.within and des.time_within and len(des.prefilter.poles) >= 1
    # accepted only when PF[y] is between the bounds' step responses as well
    assert time_domain_check(t, r, y, des.prefilter)["within"]
    assert all("time_within" in o for o in des.tried)


def test_thesis_prefilter_is_inside_the_default_bounds_for_a_38_rad_s_loop():
    _, t, r, y = _step(wn=38.0, zeta=0.7)
    T = truncated_fourier_response(t, r, y, W)
    pf = Prefilter(2.4, (25.0,), (5.0, 12.0))
    up, lo = Bounds().magnitude_db(W)
    pft = 20 * np.log10(np.abs(pf.freqresp(W) * T))
    assert np.all(pft <= up + 0.5) and np.all(pft >= lo - 0.5)


def test_bad_input_is_rejected_with_a_reason():
    with pytest.raises(ValueError, match="equally long"):
        truncated_fourier_response(np.arange(5.0), np.ones(4), np.ones(5), W)
    with pytest.raises(ValueError, match="never changes"):
        truncated_fourier_response(np.arange(5.0), np.zeros(5), np.zeros(5), W)


def test_prefilter_prints_as_a_transfer_function():
    from ground_station.design.prefilter_design import THESIS_PREFILTER, format_tf

    assert str(Prefilter(2.8763091557277964, (), (2.8763091557277964,))) == "2.876 / (s + 2.876)"
    assert format_tf(*THESIS_PREFILTER) == "2.4 (s + 25) / ((s + 5) (s + 12))"
    assert format_tf(3.0, (-1.5,), ()) == "3 (s - 1.5)"


def test_time_domain_check_names_the_bound_that_fails_on_rising_and_falling_steps():
    # a 60 rad/s loop runs ahead of T_U (10 rad/s corner); a 0.5 rad/s one lags T_L
    _, t, r, y = _step(wn=60.0, zeta=0.7)
    fast = time_domain_check(t, r, y, None)
    assert fast["bounds_failed"] == ["upper"] and not fast["within"]
    assert fast["worst_upper_m"] > fast["allow_m"] >= fast["worst_lower_m"]
    # a falling step: T_U's response is now the envelope's lower edge, still "upper"
    falling = time_domain_check(t, -r, -y, None)
    assert falling["bounds_failed"] == ["upper"]
    assert falling["worst_upper_m"] == pytest.approx(fast["worst_upper_m"])
    _, t, r, y = _step(wn=0.5, zeta=1.0)
    slow = time_domain_check(t, r, y, None)
    assert slow["bounds_failed"] == ["lower"] and not slow["within"]
    _, t, r, y = _step()
    ok = time_domain_check(t, r, y, Prefilter.unit_dc((), (4.0,)))
    assert ok["within"] == (ok["bounds_failed"] == [])


def test_verification_cell_says_which_bound_failed():
    from ground_station.design.verification import bounds_cell

    assert bounds_cell({"within_bounds": True, "bounds_failed": []}) == "yes"
    assert bounds_cell({"within_bounds": False, "bounds_failed": ["upper"]}) == "no: T_U"
    assert bounds_cell({"within_bounds": False,
                        "bounds_failed": ["upper", "lower"]}) == "no: T_U+T_L"
    assert bounds_cell({"within_bounds": False, "bounds_failed": None,
                        "aborted": "timeout"}) == "no: aborted"
    assert bounds_cell({"within_bounds": False, "bounds_failed": ["upper", "lower"]},
                       short=True) == "no:UL"
