"""The on-board d4 monitor against PyWavelets, and its baseline/alarm logic.

Reference boundary handling (see firmware_sim/leak_monitor.py): the streaming bank
runs on across windows, so for a window ending at sample ``t`` the reference
is ``pywt.wavedec`` of the window *with its lead-in* (samples before the
window, at least the level-L filter support, starting on a multiple of 2**L so
the decimation phase agrees), keeping the detail coefficients whose last
input sample falls inside the window. Those coefficients do not depend on the
extension mode, so any pywt mode gives the same reference.
"""

from __future__ import annotations

import math
import warnings

import numba as nb
import numpy as np
import pytest
import pywt
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_sim.leak_monitor import (
    LeakMonitor,
    monitor_init,
    monitor_rms,
    monitor_run,
    monitor_step,
    monitor_window_count,
    window_rms,
)


def reference_window_rms(x: np.ndarray, t: int, level: int, window: int, mode: str) -> float:
    """pywt d_level RMS of the window ending at sample t, streaming boundary handling."""
    step = 2**level
    support = 15 * (step - 1) + 1  # samples one level-L db8 coefficient depends on
    start = max(0, ((t + 1 - window - support) // step) * step)
    seg = x[start : t + 1]
    if start == 0:
        mode = "zero"  # before the first sample the delay lines hold zeros
    # short segments make pywt warn that every coefficient feels the extension; the
    # ones kept below have their whole support inside the segment, so that is moot
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Level value of", UserWarning)
        coeffs = pywt.wavedec(seg, "db8", mode=mode, level=level)
    d = coeffs[1]
    o = np.arange(d.size)
    avail = start + step * o + step - 1  # sample at which the bank forms d[o]
    first_ok = start + support - 1 if start > 0 else 0  # lead-in long enough (zero start)
    sel = (avail > t - window) & (avail <= t) & (avail >= first_ok)
    assert sel.sum() >= window // step
    return float(np.sqrt(np.mean(d[sel] ** 2)))


def synthetic_error(n: int, seed: int, leak: float) -> np.ndarray:
    """A displacement-error-like signal: a decaying step error, a limit-cycle-ish
    oscillation whose level-4 band content shrinks with 'leak' (more damping), noise
    at the encoder's scale (0.032 mm)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 1000.0
    e = 5e-3 * np.exp(-t / 0.05)
    e += (1.0 - leak) * 4e-5 * np.sin(2 * np.pi * 40 * t + rng.uniform(0, 6))
    e += 3.2e-5 * np.round(rng.standard_normal(n))
    return e


@pytest.mark.parametrize("leak", [0.0, 0.3])
@pytest.mark.parametrize(
    "level,window,hop", [(4, 1000, 0), (4, 1000, 250), (3, 512, 0), (5, 777, 0)]
)
def test_window_rms_matches_pywt(leak: float, level: int, window: int, hop: int) -> None:
    x = synthetic_error(6000, seed=3, leak=leak)
    ticks, rms = window_rms(x, level, window, hop)
    hop_eff = hop or window
    assert list(ticks) == list(range(window - 1, x.size, hop_eff))
    for t, r in zip(ticks, rms, strict=True):
        for mode in ("zero", "symmetric"):
            ref = reference_window_rms(x, int(t), level, window, mode)
            # identical arithmetic up to summation order: far inside the 1 % asked
            assert r == pytest.approx(ref, rel=1e-9)


@settings(max_examples=25, deadline=None)
@given(
    level=st.integers(1, 6),
    window_extra=st.integers(0, 900),
    hop_frac=st.sampled_from([0.0, 0.1, 0.5, 1.0]),
    n_windows=st.floats(1.0, 3.5),
    seed=st.integers(0, 2**31 - 1),
    scale=st.floats(1e-6, 1e-2),
)
def test_property_bank_equals_pywt_for_any_level_window_hop(level, window_extra, hop_frac,
                                                            n_windows, seed, scale) -> None:
    window = 2**level + window_extra
    hop = int(hop_frac * window) if hop_frac > 0 else 0
    hop = max(hop, 1) if hop_frac > 0 else 0
    x = scale * np.random.default_rng(seed).standard_normal(int(n_windows * window) + 1)
    ticks, rms = window_rms(x, level, window, hop)
    assert ticks.size == (x.size - window) // (hop or window) + 1
    for t, r in list(zip(ticks, rms, strict=True))[:6]:
        assert r == pytest.approx(reference_window_rms(x, int(t), level, window, "symmetric"),
                                  rel=1e-9)


def test_first_window_is_pywt_zero_mode_of_the_stream() -> None:
    """From init the delay lines are zero: the stream equals pywt mode='zero'."""
    x = synthetic_error(1000, seed=5, leak=0.0)
    ticks, rms = window_rms(x, 4, 1000)
    d4 = pywt.wavedec(x, "db8", mode="zero", level=5)[2]
    o = np.arange(d4.size)
    produced = d4[16 * o + 15 <= 999]
    assert ticks.tolist() == [999]
    assert rms[0] == pytest.approx(np.sqrt(np.mean(produced**2)), rel=1e-12)
    assert produced.size == 62


def test_whole_window_transform_shares_only_its_interior_coefficients() -> None:
    """Against pywt.wavedec(window, 'db8') of the window alone (symmetric extension):
    for a window starting on the level-4 grid (a multiple of 16 samples) its 48 interior
    d4 coefficients are the bank's own, bit for bit up to rounding; the 14 at each edge
    are the extension's. Windows off the grid (W = 1000 is not a multiple of 16) see a
    shifted grid altogether, so the RMS differs by a few % even on white noise."""
    rng = np.random.default_rng(3)
    x = 3.2e-5 * rng.standard_normal(6000)
    stream = pywt.wavedec(x, "db8", mode="zero", level=4)[1]  # every coefficient the bank forms
    start = 2000  # on the grid: 2000 = 125 * 16
    win = pywt.wavedec(x[start : start + 1000], "db8", mode="symmetric", level=5)[2]
    assert win.size == 76
    inner = np.arange(14, 62)
    assert np.allclose(win[inner], stream[inner + start // 16], rtol=1e-10, atol=0)
    assert not np.isclose(win[13], stream[13 + start // 16], rtol=1e-10, atol=0)
    # the bank's window ending at 2999 holds stream coefficients 125..186 (62 of them)
    ticks, rms = window_rms(x, 4, 1000)
    assert rms[2] == pytest.approx(np.sqrt(np.mean(stream[125:187] ** 2)), rel=1e-12)
    # over many windows the whole-window figure is unbiased but scattered around the bank's
    x = 3.2e-5 * rng.standard_normal(40000)
    ticks, rms = window_rms(x, 4, 1000)
    ratios = [r / np.sqrt(np.mean(pywt.wavedec(x[t - 999 : t + 1], "db8", level=5)[2] ** 2)) - 1
              for t, r in zip(ticks[1:], rms[1:], strict=True)]
    assert abs(np.median(ratios)) < 0.05
    assert 0.01 < np.median(np.abs(ratios)) < 0.2


def test_kernel_callable_from_compiled_code() -> None:
    @nb.njit(cache=False)
    def loop(state, xs):
        acc = 0.0
        for i in range(xs.size):
            if monitor_step(state, xs[i]) == 1:
                acc += monitor_rms(state)
        return acc

    x = synthetic_error(3000, seed=2, leak=0.0)
    s = monitor_init(4, 1000, 0)
    total = loop(s, x)
    assert monitor_window_count(s) == 3
    assert total == pytest.approx(float(np.sum(window_rms(x, 4, 1000)[1])), rel=1e-12)


def test_state_carries_across_calls() -> None:
    """Feeding in chunks gives bit-identical results to one pass (the engine advances in chunks)."""
    x = synthetic_error(4321, seed=8, leak=0.2)
    s1 = monitor_init(4, 1000, 100)
    t1, r1 = monitor_run(s1, x)
    s2 = monitor_init(4, 1000, 100)
    parts = [monitor_run(s2, x[a:b]) for a, b in [(0, 17), (17, 1500), (1500, 1501), (1501, 4321)]]
    t2 = np.concatenate([p[0] for p in parts])
    r2 = np.concatenate([p[1] for p in parts])
    assert np.array_equal(t1, t2) and np.array_equal(r1, r2)
    assert np.array_equal(s1, s2)


def test_rms_is_zero_before_first_window_and_scales_linearly() -> None:
    x = synthetic_error(2000, seed=1, leak=0.0)
    s = monitor_init()
    for v in x[:999]:
        assert monitor_step(s, v) == 0
    assert monitor_rms(s) == 0.0
    assert monitor_step(s, x[999]) == 1
    _, r1 = window_rms(x)
    _, r3 = window_rms(3.0 * x)
    assert np.allclose(r3, 3.0 * r1, rtol=1e-12)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"level": 0}, "level must be in"),
        ({"level": 11}, "level must be in"),
        ({"level": 4, "window": 15}, "window must be at least"),
        ({"window": 100, "hop": 101}, "hop must be"),
        ({"hop": -1}, "hop must be"),
    ],
)
def test_init_rejects_bad_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        monitor_init(**kwargs)


def test_window_rms_rejects_bad_signal() -> None:
    with pytest.raises(ValueError, match="finite"):
        window_rms(np.array([0.0, np.nan] * 600))
    with pytest.raises(ValueError, match="one-dimensional"):
        window_rms(np.zeros((2, 600)))


# --- LeakMonitor ------------------------------------------------------------


def kinds(events) -> list[str]:
    return [e.kind for e in events]


def test_capture_baseline_is_mean_of_next_windows_and_delta_formula() -> None:
    m = LeakMonitor(threshold_pct=10.0, capture_windows=3)
    ev = m.feed(2e-5)
    assert math.isnan(ev[0].values["LEAK_DEL"]) and ev[0].values["LEAK_D4"] == 2e-5
    m.capture()
    assert m.capturing
    m.feed(1e-5)
    m.feed(2e-5)
    ev = m.feed(3e-5)
    assert not m.capturing
    assert m.baseline == pytest.approx(2e-5)
    assert "baseline" in kinds(ev) and any("baseline" in (e.text or "") for e in ev)
    # thesis eqs. 4.33 / 6.4: 100 (d4 - d4_healthy) / d4_healthy
    ev = m.feed(1.7e-5)
    assert ev[-1].values["LEAK_DEL"] == pytest.approx(-15.0)


def test_alarm_hysteresis_and_reset() -> None:
    m = LeakMonitor(threshold_pct=10.0, hysteresis_pct=4.0, baseline=1e-5)
    seq = [0.95, 0.89, 0.92, 0.935, 0.95, 1.12]  # deltas -5, -11, -8, -6.5, -5, +12
    out = [kinds(m.feed(v * 1e-5)) for v in seq]
    assert out[0] == ["value"]
    assert "alarm" in out[1]
    assert out[2] == ["value"] and out[3] == ["value"]  # -8, -6.5 % stay above the clear level 6 %
    assert "clear" in out[4]
    assert "alarm" in out[5]  # two-sided by default
    ev = m.reset()
    assert kinds(ev) == ["clear", "baseline"]
    assert not m.alarm and math.isnan(m.baseline)
    assert kinds(m.feed(0.5e-5)) == ["value"]


def test_direction_and_confirm() -> None:
    m = LeakMonitor(threshold_pct=10.0, baseline=1e-5, direction=-1, confirm=2)
    assert kinds(m.feed(1.5e-5)) == ["value"]  # a rise is ignored with direction -1
    assert kinds(m.feed(0.8e-5)) == ["value"]  # first drop beyond: not yet confirmed
    assert "alarm" in kinds(m.feed(0.8e-5))
    alarm = [e for e in m.feed(0.8e-5)]
    assert kinds(alarm) == ["value"]  # no repeated alarm while raised


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"threshold_pct": 0.0}, "threshold_pct"),
        ({"threshold_pct": math.nan}, "threshold_pct"),
        ({"threshold_pct": 5.0, "hysteresis_pct": 5.0}, "hysteresis_pct"),
        ({"baseline": -1.0}, "baseline"),
        ({"capture_windows": 0}, "capture_windows"),
        ({"direction": 2}, "direction"),
    ],
)
def test_leak_monitor_rejects_bad_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        LeakMonitor(**kwargs)


def test_feed_rejects_bad_rms() -> None:
    m = LeakMonitor()
    with pytest.raises(ValueError, match="window RMS"):
        m.feed(math.inf)


# --- on engine runs (realistic e_r) ---------------------------------------------


@pytest.mark.parametrize("leak_ki", [0.0, 3e-8])  # healthy and about 2 L/min at the hold
@pytest.mark.parametrize("profile", [0, 3])  # 5 mm step, 0.5 Hz sine
def test_engine_windows_match_pywt_on_healthy_and_leaking_runs(leak_ki: float,
                                                                profile: int) -> None:
    from firmware_sim.engine import make_setup, simulate

    exp = simulate(make_setup(profile=profile, amplitude=0.005, duration=6.0, seed=1,
                              plant={"spring_k": 160e3}, leak_ki=leak_ki))
    assert not exp.aborted
    cols = exp.columns()
    if leak_ki > 0:
        assert np.mean(np.abs(cols["Q_leak"][3000:])) > 0.3  # the seal really leaks
    ticks, d4 = exp.monitor_windows()
    assert list(ticks) == [999, 1999, 2999, 3999, 4999, 5999]
    for t, r in zip(ticks, d4, strict=True):
        ref = reference_window_rms(cols["e_r"], int(t), 4, 1000, "symmetric")
        assert r == pytest.approx(ref, rel=1e-9)  # the 1 % asked, with room to spare
    # and the replay of the kernel on the recorded e_r is the on-board result bit for bit
    _, replay = window_rms(cols["e_r"], 4, 1000)
    assert np.array_equal(replay, d4)


# --- firmware in the loop: the monitor's figures reach the ground station ----------


def _collect(link, run) -> tuple[list, object]:
    """Run ``run()`` while collecting NAMED_VALUE_FLOAT from sysid 1; return (msgs, result)."""
    import queue as _queue

    got: _queue.SimpleQueue = _queue.SimpleQueue()
    sub = link.subscribe(got.put, types=["NAMED_VALUE_FLOAT"], sysid=1)
    try:
        result = run()
        msgs = []
        while True:  # telemetry of the last window may trail the final ack a little
            try:
                msgs.append(got.get(timeout=0.5))
            except _queue.Empty:
                break
    finally:
        sub.close()
    return msgs, result


@pytest.mark.fil
def test_fil_fwsim_monitor_figures_and_alarm_reach_gcs(link) -> None:
    """A real fwsim: LEAK_D4 per window equals the record's on-board windows; with a
    healthy baseline loaded from LKM_BASE a leaking run sends LEAK_DEL and the alarm."""
    v = link.vehicle(1)
    v.param_set("SIM_KEXT", 160e3)
    v.param_set("LKM_THR", 10.0)
    msgs, rid_h = _collect(link, lambda: v.run_experiment(3, 0.005, 6.0, seed=1))
    rec_h = v.fetch_record(rid_h)
    d4_h = rec_h.meta["monitor"]["d4"]
    assert len(d4_h) == 6
    sent = [m.value for m in msgs if m.name == "LEAK_D4"]
    assert np.allclose(sent, np.float32(d4_h), rtol=1e-6)  # float32 on the wire
    assert not any(m.name == "LEAK_DEL" for m in msgs)  # no baseline yet: no change sent
    base = float(np.mean(d4_h[1:4]))
    v.param_set("LKM_BASE", base)
    msgs, rid_l = _collect(link, lambda: v.run_experiment(3, 0.005, 6.0, seed=2, leak_ki=3e-8))
    d4_l = np.array(v.fetch_record(rid_l).meta["monitor"]["d4"])
    base32 = float(np.float32(base))  # what the parameter store holds
    expect = 100 * (d4_l / base32 - 1)
    dl = [m.value for m in msgs if m.name == "LEAK_DEL"]
    assert np.allclose(dl, np.float32(expect), rtol=1e-4)
    assert np.all(expect[1:] < -10)  # about -30 % at 2 L/min on this sine
    texts = [t for _, _, t in link.statustexts(1)]
    assert any("LKM ALARM" in t for t in texts)


@pytest.mark.fil
def test_fil_capture_command_then_leak_raises_alarm(link) -> None:
    """MAV_CMD_USER_3 p1=1 before a healthy run: the baseline is captured over its windows
    (the capture survives the experiment start) and a leaking run after it raises the
    alarm; p1=0 then resets it."""
    v = link.vehicle(1)
    v.param_set("SIM_KEXT", 160e3)
    v.param_set("LKM_THR", 10.0)
    v.leak_monitor("capture")
    v.run_experiment(3, 0.005, 6.0, seed=1)
    v.run_experiment(3, 0.005, 6.0, seed=2, leak_ki=3e-8)
    texts = [t for _, _, t in link.statustexts(1)]
    assert any(t.startswith("LKM baseline") for t in texts)
    assert any("LKM ALARM" in t for t in texts)
    v.leak_monitor("reset")
    texts = [t for _, _, t in link.statustexts(1)]
    assert any("LKM alarm cleared: by reset" in t for t in texts)
    assert any("LKM reset" in t for t in texts)


def test_configure_keeps_capture_baseline_and_alarm() -> None:
    m = LeakMonitor(threshold_pct=10.0, capture_windows=2)
    m.capture()
    m.feed(1e-5)
    m.configure(threshold_pct=20.0)  # a new LKM_THR at an experiment start
    assert m.capturing and m.hysteresis_pct == pytest.approx(4.0)
    m.feed(1e-5)
    assert m.baseline == pytest.approx(1e-5)
    assert "alarm" in kinds(m.feed(0.75e-5))  # -25 % beyond 20 %
    m.configure(threshold_pct=30.0)
    assert m.alarm  # the raised alarm stays until the change falls below the clear level
    assert "clear" in kinds(m.feed(0.9e-5))
    m.configure(hysteresis_pct=2.0)
    assert m.threshold_pct == 30.0 and m.hysteresis_pct == 2.0
    m.configure(threshold_pct=5.0)
    assert m.hysteresis_pct == 2.0  # a band set on purpose is kept
    with pytest.raises(ValueError, match="hysteresis_pct"):
        m.configure(threshold_pct=1.5)
    with pytest.raises(ValueError, match="threshold_pct"):
        m.configure(threshold_pct=-1.0)


def test_bench_prints_its_figures(capsys) -> None:
    """bench/monitor.py: `bench: NAME = VALUE UNIT` lines and --json. The speed target
    (<= 1000 ns per sample; measured ~27 ns) is the bench's to report, not a timed test's."""
    import importlib.util
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "bench" / "monitor.py"
    spec = importlib.util.spec_from_file_location("bench_monitor", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.main(["--seconds", "5"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("bench: ")]
    assert [ln.split()[1] for ln in lines] == ["monitor_sample_ns", "monitor_pywt_sample_ns",
                                                "monitor_pywt_ratio"]
    assert [ln.split()[-1] for ln in lines] == ["ns", "ns", "x"]
    assert bench.main(["--seconds", "5", "--json"]) == 0
    figs = {k: v["value"] for k, v in json.loads(capsys.readouterr().out).items()}
    assert np.isfinite(figs["monitor_sample_ns"]) and figs["monitor_sample_ns"] > 0
    assert figs["monitor_pywt_ratio"] == pytest.approx(
        figs["monitor_pywt_sample_ns"] / figs["monitor_sample_ns"])
