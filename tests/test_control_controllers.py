"""Controllers on the plant: thesis FOPID / FTC stability, QFT hunting, PID tuning."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_sim.control.controllers import (
    FOPID_THESIS,
    FTC_THESIS,
    PREFILTER_QFT,
    PREFILTER_THESIS,
    QFT_ZPK,
    _crossover,
    _split_integrator,
    build_controller,
    build_prefilter,
    controller_freqresp,
    nominal_plant_freqresp,
    pid_gains_nominal,
)
from firmware_sim.control.discretize import sos_freqresp
from firmware_sim.engine import make_setup, simulate
from ground_station.metrics import detect_hunting
from shared.fractional import zpk_freqresp


def _discrete_response(real, w):
    """Float response of a realisation (um -> engineering units) at w rad/s."""
    h = np.zeros(np.size(w), dtype=np.complex128)
    for b, (i0, i1, _, _, _) in enumerate(real.br):
        sos = np.column_stack([real.sec_f[i0:i1, :3], np.ones(i1 - i0), -real.sec_f[i0:i1, 3:5]])
        h += sos_freqresp(sos, real.br_f[b], w) if i1 > i0 else real.br_f[b]
    return h


@pytest.mark.parametrize("mode", [0, 1, 2])
def test_discrete_controller_follows_continuous(mode):
    w = np.logspace(-1, 2, 100)
    hd = _discrete_response(build_controller(mode), w) * 1e6  # V/um -> V/m
    hc = controller_freqresp(mode, None, 2000 * np.tan(w / 2000))  # Tustin warp
    assert np.max(np.abs(hd / hc - 1)) < 1e-6


def test_qft_integrator_split_is_exact():
    k0, (rz, rp, rg) = _split_integrator(*QFT_ZPK)
    w = np.logspace(-2, 3, 100)
    total = k0 / (1j * w) + zpk_freqresp(rz, rp, rg, w)
    assert np.allclose(total, zpk_freqresp(*QFT_ZPK, w), rtol=1e-10)


def test_qft_margins_match_plant_params_sanity_check():
    # docs/plant.md reference values: about 38 rad/s crossover and 58 deg phase margin.
    def loop(w):
        return controller_freqresp(1, None, w) * nominal_plant_freqresp(w)

    wc = _crossover(loop)
    pm = 180 + np.degrees(np.angle(loop(wc)))
    assert 33 < wc < 43
    assert 52 < pm < 64


def test_pid_tuning_rule():
    kp, ki, kd, tau = pid_gains_nominal()
    wc_pid = _crossover(lambda w: controller_freqresp(2, None, w) * nominal_plant_freqresp(w))
    wc_fopid = _crossover(lambda w: controller_freqresp(0, FOPID_THESIS, w)
                          * nominal_plant_freqresp(w))
    assert wc_pid == pytest.approx(wc_fopid, rel=0.01)
    assert ki == pytest.approx(kp * wc_fopid / 5, rel=0.01)
    pm = 180 + np.degrees(np.angle(controller_freqresp(2, None, wc_pid)
                                   * nominal_plant_freqresp(wc_pid)))
    assert pm > 45


def test_prefilter_identity_and_checks():
    ident = build_prefilter(None)
    assert ident.br.shape[0] == 1 and ident.br[0, 1] == 0
    k, z, p = PREFILTER_THESIS
    pf = build_prefilter(k, z, p)
    assert abs(_discrete_response(pf, [1e-6])[0]) == pytest.approx(1.0, rel=1e-9)
    with pytest.raises(ValueError, match="Pi > 0"):
        build_prefilter(1.0, (), (-1.0,))
    with pytest.raises(ValueError, match="no more zeros"):
        build_prefilter(1.0, (1.0, 2.0), (3.0,))
    with pytest.raises(ValueError, match="mode"):
        build_controller(7)
    with pytest.raises(ValueError, match="5 finite gains"):
        build_controller(0, [1.0, np.nan, 1.0, 0.5, 0.5])


def _step(mode, gains=None, prefilter=PREFILTER_THESIS, duration=10.0, **kw):
    s = make_setup(profile=0, amplitude=0.005, duration=duration, mode=mode, gains=gains,
                   prefilter=prefilter, **kw)
    return simulate(s)


@pytest.mark.parametrize("gains", [FOPID_THESIS, FTC_THESIS], ids=["fopid_5_54", "ftc_6_8"])
def test_thesis_designs_stable_on_plant(gains):
    exp = _step(0, gains)
    assert not exp.aborted, exp.abort_reason
    c = exp.columns()
    last = slice(-3000, None)
    # settled: within one encoder count of the reference, valve near zero
    assert np.max(np.abs(c["y"][last] - 0.005)) <= 32e-6 + 1e-12
    assert np.max(np.abs(c["u"][last])) < 0.1
    assert np.max(c["y"]) < 0.005 * 1.10  # overshoot below 10 %


@pytest.mark.slow
def test_fopid_does_not_hunt_where_qft_hunts():
    """Thesis Fig. 5.7: QFT hunts under stick-slip, FOPID does not.

    Simulated (both with their thesis prefilters, 5 mm step, 10 s): QFT keeps a
    regular limit cycle of several counts; FOPID only flickers by one count.
    """
    qft = _step(1, prefilter=PREFILTER_QFT).columns()
    fop = _step(0, FOPID_THESIS).columns()
    hq = detect_hunting(qft["t"], qft["y"], qft["r_f"], window_s=5.0)
    hf = detect_hunting(fop["t"], fop["y"], fop["r_f"], window_s=5.0)
    print(f"QFT: hunting={hq.hunting} amplitude={hq.amplitude_m * 1e6:.0f} um "
          f"f={hq.frequency_hz:.2f} Hz; FOPID: hunting={hf.hunting} "
          f"p2p={hf.peak_to_peak_m * 1e6:.0f} um")
    assert hq.hunting
    assert not hf.hunting
    assert hf.peak_to_peak_m <= 32e-6 + 1e-12


@pytest.mark.parametrize("m_prime", [0, 1, 2, 3, 4])
def test_every_order_builds_stable_sections(m_prime):
    real = build_controller(0, FOPID_THESIS, m_prime=m_prime)
    assert real.n_sections == 2 * (2 * m_prime + 1)
    for *_, na1, na2 in real.sec_f:
        assert np.all(np.abs(np.roots([1.0, -na1, -na2])) < 1.0)


def test_prewarp_makes_the_controller_exact_there():
    wp = 200.0
    real = build_controller(0, FOPID_THESIS, prewarp=wp)
    hd = _discrete_response(real, [wp])[0] * 1e6
    assert hd == pytest.approx(controller_freqresp(0, FOPID_THESIS, [wp])[0], rel=1e-6)


def test_ftc_holds_position_under_leakage_better_than_base():
    """Thesis ch. 6 trend: with a seal leak the base FOPID's finite low-frequency
    gain (Oustaloup band from wb) leaves a steady miss; the FTC (larger Ki and
    lam) shrinks it. Simulated at K_i = 5e-8 (about 3 L/min here)."""
    miss = {}
    for name, gains in (("base", FOPID_THESIS), ("ftc", FTC_THESIS)):
        exp = _step(0, gains, leak_ki=5e-8)
        assert not exp.aborted, exp.abort_reason
        y = exp.columns()["y"]
        miss[name] = abs(0.005 - np.mean(y[-2000:]))
    print(f"steady miss at K_i 5e-8: base {miss['base'] * 1e6:.0f} um, "
          f"FTC {miss['ftc'] * 1e6:.0f} um")
    assert miss["ftc"] < miss["base"] / 5
