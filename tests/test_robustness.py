"""Tests of the robustness study: matrix, analysis, verdicts, report.

The pure parts are checked on synthetic records (an exact first-order lag,
quantised to encoder counts); the runner and the CLI end to end through real
fwsim processes (the ``fil`` tests at the bottom).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from contract_doc import missing_json_keys
from scipy import signal

from ground_station.errors import GcsError
from ground_station.metrics import settling_time
from ground_station.studies.robustness import (
    CASES,
    CONTROLLERS,
    QUICK_CASES,
    THESIS_GAINS,
    Case,
    RunResult,
    RunSpec,
    analyse_run,
    build_matrix,
    build_report,
    parse_gains,
    summarise,
    verdicts,
)

RES = 32e-6
DT = 1e-3


def quantise(x):
    return np.round(np.asarray(x) / RES) * RES


def lag(r: np.ndarray, tau: float) -> np.ndarray:
    """Exact discrete first-order lag of r (the 'plant' of the synthetic records)."""
    y = np.empty_like(r)
    a = 1 - math.exp(-DT / tau)
    s = 0.0
    for k, rk in enumerate(r):
        s += (rk - s) * a
        y[k] = s
    return y


def record(case: Case, tau: float = 0.05, wobble_counts: float = 0.0, wobble_hz: float = 4.0,
           load_dev: float = 0.0) -> dict[str, np.ndarray]:
    t = np.arange(0.0, case.duration_s, DT)
    from firmware_sim.references import reference

    r = reference(case.profile, t, case.amplitude_m, seed=0)
    y = lag(r, tau)
    if wobble_counts:
        y = y + wobble_counts * RES * np.sin(2 * np.pi * wobble_hz * t) * (t > 0.5)
    if load_dev:
        s = np.clip(t - case.load_t0_s, 0, None)
        y = y - load_dev * (s > 0) * np.exp(-s / 0.1)
    y = quantise(y)
    u = np.clip(200.0 * (r - y), -10.0, 10.0)
    return {"t": t, "r": r, "y": y, "u": u}


def spec_for(name: str, controller: str = "fopid", pool=CASES) -> RunSpec:
    case = {c.name: c for c in pool}[name]
    return RunSpec(0, case, controller, THESIS_GAINS)


# ------------------------------------------------------------------------ matrix


def test_full_matrix_covers_the_chapter_5_cases():
    specs = build_matrix()
    assert len(specs) == len(CASES) * len(CONTROLLERS)
    assert [s.index for s in specs] == list(range(len(specs)))
    springs = {s.case.spring_kn_m for s in specs}
    assert {45.0, 80.0, 160.0} <= springs
    assert {s.case.profile for s in specs} == {0, 1, 2, 3}
    assert any(s.case.mass_add_kg > 0 for s in specs)
    assert any(s.case.slaves > 0 for s in specs)
    contact = spec_for("contact").case
    assert (contact.amplitude_m, contact.gap_m) == (30e-3, 0.02)
    load = {s.case.load_mode: s.case.load_amp_n for s in specs if s.case.load_mode}
    assert load == {1: 6000.0, 2: 6000.0}
    for case in CASES:
        assert {s.controller for s in specs if s.case == case} == set(CONTROLLERS)


def test_quick_matrix_and_subsets():
    specs = build_matrix(quick=True, controllers=["qft", "fopid"], cases=["contact"])
    assert [(s.case.name, s.controller) for s in specs] == [("contact", "qft"),
                                                            ("contact", "fopid")]
    assert len(build_matrix(quick=True)) == len(QUICK_CASES) * 3
    with pytest.raises(GcsError, match="unknown controller 'lqr'.*fopid"):
        build_matrix(controllers=["lqr"])
    with pytest.raises(GcsError, match="unknown case 'moon'"):
        build_matrix(cases=["moon"])


def test_spec_params_select_controller_plant_and_prefilter():
    qft = spec_for("contact", "qft").params()
    assert qft["CTL_MODE"] == 1.0 and qft["PF_ENABLE"] == 1.0
    assert (qft["PF_K"], qft["PF_NZ"], qft["PF_Z1"], qft["PF_NP"], qft["PF_P1"],
            qft["PF_P2"]) == (23.0, 1.0, 13.0, 2.0, 7.5, 40.0)
    assert qft["SIM_GAP"] == 0.02 and qft["SIM_KEXT"] == 80e3
    assert "FOPID_KP" not in qft
    fop = spec_for("spring_160", "fopid").params()
    assert fop["CTL_MODE"] == 0.0 and fop["PF_ENABLE"] == 0.0
    assert [fop[k] for k in ("FOPID_KP", "FOPID_KI", "FOPID_KD", "FOPID_LAM", "FOPID_MU")] \
        == list(THESIS_GAINS)
    assert fop["SIM_KEXT"] == 160e3 and fop["SIM_LEAK_KI"] == 0.0
    keep = RunSpec(0, spec_for("spring_80").case, "fopid", None).params()
    assert "FOPID_KP" not in keep
    load = spec_for("load_sine", "pid").params()
    assert (load["CTL_MODE"], load["SIM_LOAD_MODE"], load["SIM_LOAD_AMP"]) == (2.0, 2.0, 6000.0)


def test_parse_gains():
    assert parse_gains(None) == THESIS_GAINS
    assert parse_gains("thesis") == THESIS_GAINS
    assert parse_gains("current") is None
    assert parse_gains("1, 2,3,0.5,0.25") == (1.0, 2.0, 3.0, 0.5, 0.25)
    for bad in ("1,2,3", "a,b,c,d,e", "1,2,3,4,nan", "1,2,3,4,-1"):
        with pytest.raises(GcsError, match="five finite numbers"):
            parse_gains(bad)


def test_case_rejects_bad_values():
    with pytest.raises(ValueError, match="kind"):
        Case("x", "ramp", "")
    with pytest.raises(ValueError, match="load_t0_s"):
        Case("x", "load_step", "", duration_s=2.0, load_mode=1, load_t0_s=3.0)


# ---------------------------------------------------------------------- analysis


def test_analyse_step_matches_metrics_and_finds_no_hunting():
    spec = spec_for("spring_80")
    cols = record(spec.case, tau=0.05)
    res = analyse_run(spec, cols, sysid=3, record_id=7)
    assert res.ok and res.settled and not res.hunting
    tol = max(0.02 * 5e-3, RES)
    assert res.settling_s == pytest.approx(settling_time(cols["t"], cols["y"], 5e-3, tol))
    assert res.settling_s == pytest.approx(0.05 * math.log(5e-3 / tol), abs=0.01)
    assert res.hunting_um == 0.0 and res.hunting_hz is None
    d = res.as_dict()
    for key in ("controller", "spring_kn_m", "mass_add_kg", "slaves", "profile", "settling_s",
                "overshoot_pct", "iae", "hunting_um", "u_rms"):
        assert key in d
    assert (d["sysid"], d["record_id"], d["profile"]) == (3, 7, "step")
    json.dumps(d, allow_nan=False)


def test_analyse_step_with_limit_cycle_reports_hunting():
    spec = spec_for("spring_80", "qft")
    res = analyse_run(spec, record(spec.case, wobble_counts=4.0, wobble_hz=3.0))
    assert res.hunting
    assert res.hunting_hz == pytest.approx(3.0, rel=0.03)
    assert abs(res.hunting_um - 4.0 * RES * 1e6) <= RES * 1e6
    # A 4-count wobble is wider than the 2 % band of 5 mm: it leaves the band
    # every cycle, so the band never holds for the last 20 % of the run.
    assert res.settled is False and res.settling_s is None


def test_analyse_multistep_and_sine():
    alt = analyse_run(spec_for("alternating"), record(spec_for("alternating").case))
    assert alt.settled_fraction == 1.0 and alt.settled
    # every swing (5 mm first, 10 mm after) of a first-order lag settles into its
    # 2 % band in tau ln 50
    assert alt.settling_s == pytest.approx(0.05 * math.log(50.0), abs=0.005)
    sine = analyse_run(spec_for("sine"), record(spec_for("sine").case))
    assert sine.settling_s is None and sine.hunting is None
    assert sine.rms_error_m > 0 and sine.iae > 0
    # lag of a 0.5 Hz sine through tau = 50 ms: |1 - 1/(1 + j w tau)| A
    w = 2 * np.pi * 0.5
    amp = 5e-3 * abs(1 - 1 / (1 + 1j * w * 0.05))
    assert sine.max_error_m == pytest.approx(amp, rel=0.05)


def test_analyse_load_step_separates_step_and_rejection():
    spec = spec_for("load_step")
    res = analyse_run(spec, record(spec.case, load_dev=1e-3))
    assert res.settled  # the step before the load
    assert res.load_peak_dev_m == pytest.approx(1e-3, abs=2 * RES)
    # recovery: 1 mm exp(-s/0.1) falls inside the 0.1 mm band after 0.1 ln 10 s
    assert res.load_recovery_s == pytest.approx(0.1 * math.log(10.0), abs=0.02)
    assert res.hunting is False


def test_analyse_rejects_short_or_incomplete_records():
    spec = spec_for("spring_80")
    with pytest.raises(GcsError, match="lacks column"):
        analyse_run(spec, {"t": np.zeros(3)})
    with pytest.raises(GcsError, match="at least 100"):
        analyse_run(spec, {k: np.zeros(10) for k in "tryu"})


# ---------------------------------------------------------- summary and verdicts


def _results(fop_tau: float, qft_tau: float, qft_hunts: bool) -> list[RunResult]:
    out = []
    for name in ("spring_45", "spring_80", "spring_160"):
        for ctl, tau, wob in (("fopid", fop_tau, 0.0), ("qft", qft_tau, 4.0 * qft_hunts)):
            spec = spec_for(name, ctl)
            out.append(analyse_run(spec, record(spec.case, tau=tau, wobble_counts=wob)))
    return out


def test_verdicts_follow_the_data_both_ways():
    good = _results(0.04, 0.08, qft_hunts=True)
    s = summarise(good)
    assert s["fopid"]["runs"] == 3 and s["fopid"]["hunting_runs"] == 0
    assert s["qft"]["hunting_runs"] == 3 and s["qft"]["hunting_max_um"] > 100
    v = {d["claim"]: d["holds"] for d in verdicts(good, s)}
    assert list(v.values()) == [True, True, True, True, True]

    bad = _results(0.08, 0.04, qft_hunts=False)
    s = summarise(bad)
    v = [d["holds"] for d in verdicts(bad, s)]
    assert v[0] is False  # FOPID slower
    assert v[1] is True   # still no FOPID hunting
    assert v[2] is False  # QFT did not hunt
    assert v[3] is False  # FOPID's worst settling is worse than QFT's
    assert v[4] is False  # so it is not the more robust one either
    json.dumps({"summary": s, "verdicts": verdicts(bad, s)}, allow_nan=False)


def test_verdicts_without_runs_say_not_measured():
    only_pid = [analyse_run(spec_for("spring_80", "pid"), record(spec_for("spring_80").case))]
    v = verdicts(only_pid, summarise(only_pid))
    assert all(d["holds"] is None for d in v)


def test_report_has_tables_and_one_png_per_case(tmp_path):
    res = _results(0.04, 0.08, qft_hunts=True)
    s = summarise(res)
    path = build_report(res, s, verdicts(res, s), tmp_path)
    text = path.read_text()
    assert "## Verdicts" in text and "## Summary per controller" in text
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert pngs == ["case_spring_160.png", "case_spring_45.png", "case_spring_80.png",
                    "summary.png"]
    assert all((tmp_path / p).stat().st_size > 5000 for p in pngs)


# ------------------------------------------- firmware in the loop (real fwsim processes)


def _twin(spec: RunSpec) -> RunResult:
    """Analysis of the same run made in-process with the firmware's own setup builder.

    The firmware builds its experiment with ``node.setup_kwargs(params, args)`` and
    ``engine.make_setup``; lockstep runs are reproducible bit for bit, so the metrics
    of a record fetched over the link must equal those of this twin exactly.
    """
    return analyse_run(spec, _twin_columns(spec))


def _twin_columns(spec: RunSpec) -> dict[str, np.ndarray]:
    from firmware_sim import engine, node
    from firmware_sim.params import TABLE

    params = {p.name: p.default for p in TABLE}
    params.update(spec.params())
    # MAVLink parameters are float32 on the wire and in the firmware's table
    params = {k: float(np.float32(v)) for k, v in params.items()}
    c = spec.case
    # COMMAND_LONG carries its params as float32: the firmware sees these values
    f32 = [float(np.float32(x)) for x in (c.profile, c.amplitude_m, c.duration_s, 0.0,
                                          spec.seed, 0, float("nan"))]
    args = node.run_args(tuple(f32))
    exp = engine.simulate(engine.make_setup(**node.setup_kwargs(params, args)))
    return exp.columns()


METRIC_KEYS = ("settling_s", "overshoot_pct", "steady_error_m", "iae", "hunting_um",
               "hunting_hz", "u_rms", "saturation_s", "load_peak_dev_m", "load_recovery_s")


@pytest.mark.fil
@pytest.mark.slow
def test_fil_gcs_embedded_robustness_quick_json(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "report"
    proc = subprocess.run(
        [sys.executable, "-m", "ground_station.cli", "--embedded", "robustness", "--quick",
         "--json", "--out", str(out)],
        capture_output=True, text=True, timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    data = json.loads(proc.stdout)  # one strict JSON document on stdout
    assert missing_json_keys(data, "robustness") == []
    runs = data["runs"]
    assert len(runs) == len(QUICK_CASES) * len(CONTROLLERS)
    assert {r["controller"] for r in runs} == set(CONTROLLERS)
    assert set(data["summary"]) == set(CONTROLLERS)
    for r in runs:
        assert r["ok"], r["error"]
        for key in ("controller", "spring_kn_m", "mass_add_kg", "slaves", "profile",
                    "settling_s", "overshoot_pct", "iae", "hunting_um", "u_rms"):
            assert key in r
        # every quick case is a step: these metrics always exist and are finite
        for key in ("overshoot_pct", "iae", "hunting_um", "u_rms", "steady_error_m"):
            assert isinstance(r[key], float) and math.isfinite(r[key]), (r["case"], key)
        assert r["overshoot_pct"] >= 0 and r["iae"] > 0 and 0 < r["u_rms"] <= 10
        assert r["hunting_um"] == 0.0 or r["hunting_um"] >= 1.45 * RES * 1e6  # >= 3 counts p-p
        # settling is finite exactly when the run settled (null in JSON otherwise)
        if r["settled"]:
            assert 0 < r["settling_s"] < r["duration_s"]
        else:
            assert r["settling_s"] is None
        assert r["sysid"] == 1 and r["record_id"] >= 1
    assert [v["holds"] in (True, False) for v in data["verdicts"]] == [True] * 5
    # the link path changes nothing: the metrics equal the in-process twin's exactly
    specs = build_matrix(quick=True)
    for spec, r in zip(specs, runs, strict=True):
        assert (spec.case.name, spec.controller) == (r["case"], r["controller"])
        twin = _twin(spec).as_dict()
        assert {k: r[k] for k in METRIC_KEYS} == {k: twin[k] for k in METRIC_KEYS}
    assert (out / "report.md").exists()
    assert sorted(p.name for p in out.glob("*.png")) == sorted(
        [f"case_{c.name}.png" for c in QUICK_CASES] + ["summary.png"])


@pytest.mark.fil
def test_fil_refused_parameter_and_safety_abort_become_failed_runs(fwsim):
    from ground_station.link import connect
    from ground_station.studies.robustness import run_matrix

    with connect(connect=[fwsim.endpoint]) as lk:
        v = lk.vehicle(1)
        # a plant setting outside the firmware's range is refused before any run
        bad = RunSpec(0, Case("slaves_9", "step", "", duration_s=1.0, slaves=9), "fopid",
                      THESIS_GAINS)
        (refused,) = run_matrix([v], [bad])
        v.param_set("SUP_ERR_MAX", 1e-3)  # a 5 mm step leaves a 1 mm error envelope
        specs = build_matrix(quick=True, cases=["spring_80"], controllers=["fopid"])
        (res,) = run_matrix([v], specs)
    assert not refused.ok and "SIM_SLAVES" in refused.error
    assert not res.ok and res.sysid == 1
    assert res.error and "envelope" in res.error
    s = summarise([res])
    assert s["fopid"]["failed"] == 1 and s["fopid"]["failures"]
    d = res.as_dict()
    assert d["settling_s"] is None and d["ok"] is False
    json.dumps(d, allow_nan=False)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["robustness", "--cases", "moon"], "unknown case 'moon'"),
        (["robustness", "--controllers", "lqr"], "unknown controller 'lqr'"),
        (["robustness", "--gains", "1,2"], "five finite numbers"),
    ],
)
def test_cli_bad_options_exit_2_before_touching_the_link(argv, message, capsys):
    from ground_station.cli import main

    assert main(argv) == 2
    assert message in capsys.readouterr().err


@pytest.mark.fil
@pytest.mark.slow
def test_fil_cli_spreads_runs_over_every_firmware_and_restores_params(fwsim_factory, tmp_path):
    import subprocess
    import sys

    from ground_station.link import connect

    h1, h2 = fwsim_factory(sysid=4), fwsim_factory(sysid=5)
    eps = [h1.endpoint, h2.endpoint]
    with connect(connect=eps) as lk:
        lk.wait_vehicles(2, timeout=20.0)
        lk.vehicle(5).param_set("SIM_KEXT", 123e3)  # a non-default the runner must restore
        before = [(lk.vehicle(s).param_get("SIM_KEXT"), lk.vehicle(s).param_get("CTL_MODE"))
                  for s in (4, 5)]
    proc = subprocess.run(
        [sys.executable, "-m", "ground_station.cli", "--connect", eps[0], "--connect", eps[1],
         "robustness", "--quick", "--cases", "spring_80,contact", "--json", "--out",
         str(tmp_path)],
        capture_output=True, text=True, timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    data = json.loads(proc.stdout)
    assert data["vehicles"] == [4, 5]
    assert {r["sysid"] for r in data["runs"]} == {4, 5}  # one thread per firmware
    specs = build_matrix(quick=True, cases=["spring_80", "contact"])
    assert len(data["runs"]) == len(specs)
    for spec, r in zip(specs, data["runs"], strict=True):
        assert r["ok"] and (r["case"], r["controller"]) == (spec.case.name, spec.controller)
        twin = _twin(spec).as_dict()  # the same numbers whichever firmware ran it
        assert {k: r[k] for k in METRIC_KEYS} == {k: twin[k] for k in METRIC_KEYS}
    with connect(connect=eps) as lk:
        lk.wait_vehicles(2, timeout=20.0)
        after = [(lk.vehicle(s).param_get("SIM_KEXT"), lk.vehicle(s).param_get("CTL_MODE"))
                 for s in (4, 5)]
    assert after == before == [(80e3, 0), (123e3, 0)]


@pytest.mark.fil
@pytest.mark.slow
def test_fil_a_firmware_that_dies_is_dropped_and_its_runs_go_to_the_other(fwsim_factory):
    import threading

    from ground_station.link import connect
    from ground_station.studies.robustness import run_matrix

    h1, h2 = fwsim_factory(sysid=1), fwsim_factory(sysid=2)
    killed: list[int] = []

    def on_progress(spec: RunSpec, fraction: float) -> None:
        # SIGKILL firmware 2 in the middle of its first run (callbacks run in the
        # worker thread of their firmware): that run must be made by firmware 1.
        if threading.current_thread().name == "fleet-sysid 2" and not killed:
            killed.append(spec.index)
            h2.kill()

    with connect(connect=[h1.endpoint, h2.endpoint]) as lk:
        lk.idle_timeout = 3.0  # the killed firmware is given up after 3 s of silence
        lk.wait_vehicles(2, timeout=20.0)
        vehicles = [lk.vehicle(1), lk.vehicle(2)]
        specs = build_matrix(quick=True, cases=["spring_80", "contact"])
        notes: list[str] = []
        results = run_matrix(vehicles, specs, on_progress=on_progress, notes=notes)
    assert [r.ok for r in results] == [True] * len(specs)
    by_sysid = [r.sysid for r in results]
    assert len(killed) == 1 and by_sysid[killed[0]] == 1
    assert by_sysid.count(2) == 0 and by_sysid.count(1) == len(specs)
    assert any(n.startswith("firmware 2 dropped") for n in notes), (notes, by_sysid)
    assert not h2.alive()


def test_public_functions_document_their_parameters():
    from docstring_checks import public_functions, undocumented

    from ground_station.studies import robustness

    for obj in public_functions(robustness):
        assert undocumented(obj) == [], obj.__name__


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_hunting_on_the_simulated_plant_agrees_with_the_spectrum(controller):
    # Independent check on real closed-loop records (in-process engine, nominal
    # plant): when the detector calls hunting, its frequency is the periodogram's
    # peak and its amplitude half the window's quantised swing; when it does not,
    # the swing is flicker (at most 2 counts).
    spec = spec_for("spring_80", controller)
    cols = _twin_columns(spec)
    res = analyse_run(spec, cols)
    t, e = cols["t"], cols["y"] - cols["r"]
    x = e[t >= 2.5]  # the detector's window: the second half of the run
    if res.hunting:
        f, p = signal.periodogram(x - x.mean(), fs=1000.0, window="hann", nfft=1 << 16)
        assert res.hunting_hz == pytest.approx(f[1:][np.argmax(p[1:])], rel=0.05)
        assert res.hunting_um == pytest.approx(0.5 * np.ptp(x) * 1e6, abs=RES * 1e6)
    else:
        assert np.ptp(x) <= 2 * RES + 1e-12


def test_cli_default_report_folder_is_the_readmes(capsys):
    # --help said robustness-report while the README writes to out/robustness
    from ground_station.cli import build_parser

    args = build_parser().parse_args(["robustness"])
    assert args.out == "out/robustness"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["robustness", "--help"])
    assert "(default out/robustness)" in " ".join(capsys.readouterr().out.split())


@pytest.mark.fil
def test_fil_ctrl_c_aborts_the_runs_on_every_firmware_and_restores_params(fwsim_factory,
                                                                          tmp_path):
    from interrupting import interrupt_gcs_mid_run

    from ground_station.link import connect

    fws = [fwsim_factory(sysid=s, clock="realtime") for s in (6, 7)]
    eps = [a for fw in fws for a in ("--connect", fw.endpoint)]
    with connect(connect=[fw.endpoint for fw in fws]) as lk:
        lk.wait_vehicles(2, timeout=20.0)
        vs = [lk.vehicle(s) for s in (6, 7)]
        for v in vs:  # values the quick runs (spring_80 first, thesis gains) change
            v.param_set("SIM_KEXT", 45e3)
            v.param_set("FOPID_KP", 100.0)
        rc, err = interrupt_gcs_mid_run(
            ["robustness", "--quick", "--out", str(tmp_path / "report"), *eps], lk, need=2)
        assert rc == 130, err
        for v in vs:
            entries = v.log_entries()
            # the run going on was aborted (it once ran to its end), none started after it
            assert v.fetch_record(entries[-1]["id"]).meta["aborted"] is True
            assert v.param_get("SIM_KEXT") == 45e3
            assert v.param_get("FOPID_KP") == pytest.approx(100.0)


def _stick_slip(case: Case, high_counts: int) -> dict[str, np.ndarray]:
    """A load_step record whose loaded interval holds the limit cycle of the FOPID
    load_step run (gcs --embedded robustness --quick): 144 ms cycles, 58 ms stuck
    ``high_counts`` above the count under r, 86 ms at that count, the last 30 ms of
    it one count lower (quantisation flicker riding on the cycle)."""
    rec = record(case)
    t, r = rec["t"], rec["r"]
    c = np.floor(r[-1] / RES)  # r = 5 mm is 156.25 counts: y - r sits at -0.25, 2.75
    ph = np.mod(t - case.load_t0_s, 0.144)
    counts = np.where(ph < 0.058, c + high_counts, np.where(ph < 0.114, c, c - 1))
    rec["y"] = np.where(t >= case.load_t0_s + 0.1, counts * RES, rec["y"])
    return rec


def test_hunting_um_is_the_amplitude_and_hunting_pp_um_the_swing_on_a_quantised_record():
    # the acceptance pass read hunting_um = 64 um (2 counts) as a swing below the
    # documented 3 counts peak to peak: it is the amplitude of a 4-count swing
    spec = spec_for("load_step", pool=QUICK_CASES)
    res = analyse_run(spec, _stick_slip(spec.case, 3))
    assert res.hunting and not res.unstable
    assert res.hunting_um == pytest.approx(2 * RES * 1e6, abs=1e-6)  # amplitude, 64 um
    assert res.hunting_pp_um == pytest.approx(4 * RES * 1e6, abs=1e-6)  # swing, 128 um
    assert res.as_dict()["hunting_pp_um"] == res.hunting_pp_um
    assert res.hunting_hz == pytest.approx(1 / 0.144, rel=0.03)
    # two counts high: a 3-count swing, the smallest that counts
    assert analyse_run(spec, _stick_slip(spec.case, 2)).hunting_pp_um == pytest.approx(
        3 * RES * 1e6, abs=1e-6)
    # the same cycle one count high: +-1 count about the count under r, a 2-count swing
    flicker = analyse_run(spec, _stick_slip(spec.case, 1))
    assert flicker.hunting is False and flicker.hunting_um == flicker.hunting_pp_um == 0.0
